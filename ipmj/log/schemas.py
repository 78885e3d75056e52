"""What a run log holds: topics, field names, the protobuf and JSON schemas, the payload layout.

The per-tick channels are protobuf messages made only of ``double`` fields numbered 1, 2, ...
Their schemas are ``FileDescriptorSet``s built with Google's ``descriptor_pb2`` and named by
the message's fully qualified name (``ipmj.State``), as Foxglove expects. Since every field
is written (tag, then 8 bytes little-endian), a message has a fixed layout
(``payload_dtype``): the writer fills whole chunks of ticks as one numpy record array and the
reader decodes them the same way.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2

from ipmj.loop.simulation import STATE_NAMES, STATE_UNITS

__all__ = [
    "TOPIC_STATE",
    "TOPIC_CONTROL",
    "TOPIC_INTERNALS",
    "TOPIC_STATUS",
    "TOPIC_MEASURED_STATE",
    "CONTROL_NAMES",
    "STATE_FIELDS",
    "FORMAT",
    "FORMAT_VERSION",
    "STATUS_START",
    "STATUS_INCOMPLETE",
    "PROTO_PACKAGE",
    "STATUS_SCHEMA",
    "field_names",
    "field_tag",
    "proto_schema",
    "payload_dtype",
    "json_number",
    "from_json_number",
    "ipmj_version",
]

@functools.cache
def ipmj_version() -> str:
    """The installed ipmj's version (its package metadata), written into every log's header."""
    import importlib.metadata

    return importlib.metadata.version("ipmj")


TOPIC_STATE = "/state"
TOPIC_CONTROL = "/control"
TOPIC_INTERNALS = "/controller/internals"
TOPIC_STATUS = "/status"
#: What the controller saw (``Run.measured``, ``ipmj.plant.sensors``): the ``State`` message of
#: ``/state``; written only for a run with a sensor model.
TOPIC_MEASURED_STATE = "/measured_state"
#: Fields of ``/control``, in order (units: the reference's, then N).
CONTROL_NAMES = ("reference", "force_commanded", "force_applied", "disturbance")
#: Fields of ``/state``, in order: simulated time (s), then the state.
STATE_FIELDS = ("t",) + STATE_NAMES
#: Identifies the layout of ``ipmj.log`` in its ``ipmj.log`` metadata record.
FORMAT = "ipmj-run-log"
FORMAT_VERSION = "1"
#: ``/status`` of the start event.
STATUS_START = "running"
#: ``Run.status`` of a run read back from a log that ends early.
STATUS_INCOMPLETE = "incomplete"
#: The protobuf package of every message: schema names are ``ipmj.<Message>``.
PROTO_PACKAGE = "ipmj"

_FIELD_OK = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")


def field_names(names: Sequence[str]) -> tuple[str, ...]:
    """ROS 2 field names (lowercase, digits, single underscores) for arbitrary signal names,
    made unique by a suffix ``_2``, ``_3``..."""
    out: list[str] = []
    for name in names:
        f = name if _FIELD_OK.match(name) else re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")
        if not f or not f[0].isalpha():
            f = "s_" + f if f else "signal"
        base, i = f, 1
        while f in out:
            i += 1
            f = f"{base}_{i}"
        out.append(f)
    return tuple(out)


def field_tag(number: int) -> bytes:
    """The protobuf tag of ``double`` field ``number`` (wire type 1, 64-bit), as a varint."""
    n = (number << 3) | 1
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


@functools.lru_cache(maxsize=64)
def proto_schema(message: str, fields: tuple[str, ...]) -> bytes:
    """A serialised ``FileDescriptorSet`` defining ``ipmj.<message>`` (proto3) with ``double``
    fields numbered 1.. in the order of ``fields``."""
    FieldProto = descriptor_pb2.FieldDescriptorProto
    descriptors = descriptor_pb2.FileDescriptorSet()
    file = descriptors.file.add(name=f"{PROTO_PACKAGE}/{message.lower()}.proto", package=PROTO_PACKAGE,
                                syntax="proto3")
    proto = file.message_type.add(name=message)
    for i, name in enumerate(fields):
        proto.field.add(name=name, number=i + 1, label=FieldProto.LABEL_OPTIONAL, type=FieldProto.TYPE_DOUBLE)
    return descriptors.SerializeToString(deterministic=True)


@functools.lru_cache(maxsize=None)
def payload_dtype(width: int) -> tuple[np.dtype, bytes]:
    """The fixed layout of a message of ``width`` doubles (field i: ``g{i}``, its tag bytes,
    then ``v{i}``, the value little-endian), and the bytes of its tags in order (to write and
    to check)."""
    fields, tags = [], []
    for i in range(1, width + 1):
        tag = field_tag(i)
        fields += [(f"g{i}", "u1", (len(tag),)), (f"v{i}", "<f8")]
        tags.append(tag)
    return np.dtype(fields), b"".join(tags)


STATUS_SCHEMA = json.dumps({
    "title": "ipmj.Status",
    "description": "Start and end of a closed-loop run. Non-finite numbers: null is NaN, "
                   "the strings 'Infinity'/'-Infinity' are infinities.",
    "type": "object",
    "properties": {
        "event": {"type": "string", "enum": ["start", "end"]},
        "status": {"type": "string", "description": "running, completed, fell, diverged or error"},
        "reason": {"type": "string", "description": "why the run ended (empty if completed)"},
        "time": {"type": "number", "description": "simulated time of the event, s"},
        "samples": {"type": "integer", "description": "ticks logged (end event)"},
        "final_state": {
            "type": "object", "description": "state at the end of the run",
            "properties": {n: {"type": "number", "description": u} for n, u in zip(STATE_NAMES, STATE_UNITS)},
        },
    },
    "required": ["event", "status", "time"],
}).encode()


def json_number(x: float) -> float | str | None:
    """A float for JSON: itself (repr round-trips float64), None for NaN, a string for inf."""
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def from_json_number(v: Any) -> float:
    """The float written by ``json_number``."""
    if v is None:
        return math.nan
    return float(v)  # float("Infinity"), float("-Infinity") and float("NaN") all parse

"""Run logs in MCAP: write a ``Run`` to one file, read it back bit for bit.

Layout of a log (all timestamps are SIMULATED time: ``log_time = publish_time = t`` in ns):

====================== ======================= ======== ===========================================
topic                  schema                  encoding one message ...
====================== ======================= ======== ===========================================
``/state``             ``ipmj.State``          protobuf per tick: ``t`` (s), ``theta`` (rad),
                                                        ``theta_dot`` (rad/s), ``x`` (m), ``x_dot`` (m/s)
``/control``           ``ipmj.Control``        protobuf per tick: ``reference`` (m or m/s),
                                                        ``force_commanded``, ``force_applied``,
                                                        ``disturbance`` (N)
``/controller/         ``ipmj.Controller       protobuf per tick, one double per internal signal
internals``            Internals``                      (only registered if the controller has any)
``/status``            ``ipmj.Status``         json     at the start (``running``) and at the end:
                                                        status, reason, time, samples, final_state
====================== ======================= ======== ===========================================

The per-tick channels are protobuf messages (schema encoding ``protobuf``: a serialised
``FileDescriptorSet``; message encoding ``protobuf``) made only of ``double`` fields numbered
1, 2, ...: Foxglove decodes and plots them (``/state.theta``...), NaN and infinities travel as
themselves, and since every field is written (tag, then 8 bytes), each message has a fixed
layout: a whole chunk of ticks is one vectorised numpy record array, so writing costs well
under 1 us per tick, mostly zstd (JSON text of a tick's 9 floats costs ~4.5 us of float
formatting alone: see ``benchmarks/bench_logging.py``). The descriptors are encoded here by
hand; ``tests/test_log.py`` decodes the messages with Google's protobuf runtime. ``/status`` is JSON with a JSON
schema; its non-finite numbers are ``null`` (NaN) or the strings ``"Infinity"``/``"-Infinity"``.

Metadata records: ``ipmj.run`` (the run's metadata; strings as they are, other values as JSON
text), ``ipmj.log`` (format version, signal names, sample count), ``versions`` (ipmj, mujoco,
numpy, mcap, Python, platform). Attachment ``model.xml`` (``application/xml``): the MJCF that
was simulated. Messages are in zstd-compressed chunks with CRCs, a data-section CRC, and the
usual summary (chunk, message, metadata and attachment indexes, statistics).

Records are serialised with the ``mcap`` package's record classes, but chunks are assembled
here: ``mcap.writer.Writer.add_message`` costs ~4 us per message in Python (12 us per tick for
three channels), over the 5 us per tick budget. ``mcap``'s own readers read these files
(``tests/test_log.py`` checks it, CRCs included).

Reading scans the file record by record and stops at the first record that the file does not
hold entirely, so a truncated log (a killed writer) gives back every complete chunk; it is then
reported, never returned silently: ``read`` raises ``IncompleteLogError`` (carrying the partial
run) unless ``allow_incomplete=True``, and the partial run's status is ``"incomplete"``. A
damaged chunk (CRC mismatch, undecodable data) raises ``LogCorruptError``.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import math
import os
import platform
import re
import struct
import tempfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

import ipmj
from ipmj.sim import STATE_NAMES, STATE_UNITS, Run

__all__ = [
    "write",
    "read",
    "info",
    "check_writable",
    "versions",
    "RunLogger",
    "LogInfo",
    "ChannelInfo",
    "LogError",
    "LogFormatError",
    "LogCorruptError",
    "IncompleteLogError",
    "TOPIC_STATE",
    "TOPIC_CONTROL",
    "TOPIC_INTERNALS",
    "TOPIC_STATUS",
    "CONTROL_NAMES",
    "DEFAULT_CHUNK_TICKS",
    "FORMAT",
]

TOPIC_STATE = "/state"
TOPIC_CONTROL = "/control"
TOPIC_INTERNALS = "/controller/internals"
TOPIC_STATUS = "/status"
#: Fields of ``/control``, in order (units: the reference's, then N).
CONTROL_NAMES = ("reference", "force_commanded", "force_applied", "disturbance")
#: Identifies the layout above in the ``ipmj.log`` metadata record.
FORMAT = "ipmj-run-log"
FORMAT_VERSION = "1"
#: Ticks per chunk: 1 s at 1 kHz, ~140 KB before compression. A killed writer loses at most
#: the chunk in progress.
DEFAULT_CHUNK_TICKS = 1000
#: zstd level 1: float64 payloads barely compress (87 vs 88 B/tick at level 3) and it is
#: 2.4x faster than level 3 (0.6 vs 1.4 us per tick for the whole write).
DEFAULT_COMPRESSION_LEVEL = 1

MAGIC = b"\x89MCAP0\r\n"
_MSG_HEADER = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time
_STATUS_START = "running"
_INCOMPLETE = "incomplete"


# --- errors ----------------------------------------------------------------------------------


class LogError(ValueError):
    """A log that cannot be read as a complete ipmj run log."""


class LogFormatError(LogError):
    """Not an MCAP file, or not an ipmj run log."""


class LogCorruptError(LogError):
    """A complete record whose content is wrong: CRC mismatch, undecodable chunk, bad layout."""


class IncompleteLogError(LogError):
    """The log ends early (its writer was killed, or closed before the run ended).

    Attributes:
        partial_run: the complete ticks read from it (status ``"incomplete"``), or None if it
            holds no complete tick.
        detail: where and why it ends.
    """

    def __init__(self, message: str, *, partial_run: Run | None, detail: str) -> None:
        super().__init__(message)
        self.partial_run = partial_run
        self.detail = detail


# --- small helpers ---------------------------------------------------------------------------


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _json_number(x: float) -> float | str | None:
    """A float for JSON: itself (repr round-trips float64), None for NaN, a string for inf."""
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def _from_json_number(v: Any) -> float:
    if v is None:
        return math.nan
    return float(v)  # float("Infinity"), float("-Infinity") and float("NaN") all parse


_FIELD_OK = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")


def _field_names(names: Sequence[str]) -> tuple[str, ...]:
    """ROS 2 field names (lowercase, digits, single underscores) for arbitrary signal names."""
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


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _pb_field(number: int, value: bytes | int) -> bytes:
    """One protobuf field: a varint (wire type 0) for an int, length-delimited (2) for bytes."""
    if isinstance(value, int):
        return _varint(number << 3) + _varint(value)
    return _varint((number << 3) | 2) + _varint(len(value)) + value


def _proto_schema(message: str, fields: Sequence[str]) -> bytes:
    """A serialised ``FileDescriptorSet`` defining ``ipmj.<message>`` with ``double`` fields
    numbered 1.. in the order of ``fields`` (proto3)."""
    field_protos = b"".join(
        _pb_field(2, _pb_field(1, name.encode()) + _pb_field(3, i + 1) + _pb_field(4, 1)  # LABEL_OPTIONAL
                  + _pb_field(5, 1))  # TYPE_DOUBLE
        for i, name in enumerate(fields))
    descriptor = _pb_field(1, message.encode()) + field_protos
    file = (_pb_field(1, f"ipmj/{message.lower()}.proto".encode()) + _pb_field(2, b"ipmj")
            + _pb_field(4, descriptor) + _pb_field(12, b"proto3"))
    return _pb_field(1, file)


@functools.lru_cache(maxsize=None)
def _payload_dtype(width: int) -> tuple[np.dtype, bytes]:
    """The fixed layout of a message of ``width`` doubles (field i: its tag, then 8 bytes
    little-endian), and the bytes of its tags in order (to write and to check)."""
    fields, tags = [], []
    for i in range(1, width + 1):
        tag = _varint((i << 3) | 1)  # wire type 1: 64-bit
        fields += [(f"g{i}", "u1", (len(tag),)), (f"v{i}", "<f8")]
        tags.append(tag)
    return np.dtype(fields), b"".join(tags)


_STATUS_SCHEMA = json.dumps({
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


@functools.cache
def _versions() -> tuple[tuple[str, str], ...]:
    import mujoco
    from importlib.metadata import PackageNotFoundError, version

    try:
        mcap_version = version("mcap")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        mcap_version = "unknown"
    return (("ipmj", ipmj.__version__), ("mujoco", mujoco.__version__), ("numpy", np.__version__),
            ("mcap", mcap_version), ("python", platform.python_version()), ("platform", platform.platform()))


def versions() -> dict[str, str]:
    """Versions recorded in every log: ipmj, mujoco, numpy, mcap, Python, platform (cached:
    looking them up costs ~3 ms)."""
    return dict(_versions())


def _encode_metadata(metadata: Mapping[str, Any]) -> tuple[dict[str, str], list[str]]:
    """``{key: text}``: strings as they are, anything else as JSON; and the JSON keys."""
    out: dict[str, str] = {}
    json_keys: list[str] = []
    for key, value in metadata.items():
        if not isinstance(key, str):
            raise TypeError(f"run metadata keys must be strings, got {key!r}")
        if isinstance(value, str):
            out[key] = value
        else:
            try:
                out[key] = json.dumps(value)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"run metadata {key!r} is not JSON-serialisable: {exc}") from None
            json_keys.append(key)
    return out, json_keys


def check_writable(path: str | os.PathLike) -> Path:
    """Check, before a run starts, that a file can be written at ``path``.

    Nothing is created or truncated (a probe file is created and removed in the directory).
    Returns ``path`` as a ``Path``; raises ``ValueError`` saying why it cannot be written:
    the path is empty or a directory, its directory does not exist or is not writable.
    """
    if str(path) == "":
        raise ValueError("output path is empty")
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"cannot write {p}: it is a directory")
    parent = p.parent
    if not parent.exists():
        raise ValueError(f"cannot write {p}: directory {parent} does not exist")
    if not parent.is_dir():
        raise ValueError(f"cannot write {p}: {parent} is not a directory")
    try:
        if p.exists():
            with open(p, "ab"):  # append mode: opening proves we may write, truncates nothing
                pass
        else:
            fd, probe = tempfile.mkstemp(dir=parent, prefix=".ipmj-probe-")
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"cannot write {p}: {exc.strerror or exc}") from exc
    return p


# --- the MCAP framing --------------------------------------------------------------------------


class _McapWriter:
    """A minimal MCAP writer: header, schemas, channels, metadata and attachments outside
    chunks at the start, then pre-assembled chunks of messages, then the summary.

    Keeps the data-section CRC, the statistics and every index for the summary.
    """

    def __init__(self, stream: IO[bytes], *, compression_level: int) -> None:
        self._f = stream
        self._pos = 0
        self._crc = 0
        self._zstd = zstandard.ZstdCompressor(level=compression_level)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._messages = 0
        self._t_start: int | None = None
        self._t_end = 0
        self._n_attachments = 0
        self._n_metadata = 0

    def _emit(self, data: bytes) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def start(self) -> None:
        self._emit(MAGIC)
        self._emit(_record_bytes(Header(profile="", library=f"ipmj {ipmj.__version__}")))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._emit(_record_bytes(schema))
        return schema.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=metadata)
        self._channels.append(channel)
        self._counts[channel.id] = 0
        self._emit(_record_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        record = _record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(record), name=name))
        self._n_metadata += 1
        self._emit(record)

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        # Times 0: simulated time has no meaning for it, and wall-clock time would make two
        # logs of the same run differ.
        att = Attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data)
        record = _record_bytes(att)
        self._attachment_indexes.append(AttachmentIndex(
            offset=self._pos, length=len(record), log_time=0, create_time=0, data_size=len(data),
            name=name, media_type=media_type))
        self._n_attachments += 1
        self._emit(record)

    def add_chunk(self, records: bytes, index: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
        """Write one chunk of message records and its message indexes.

        Args:
            records: the chunk's uncompressed content (message records only).
            index: channel id -> (log times (m,) int64 ns, offsets (m,) int64 of each message
                record inside ``records``), in increasing log time.
        """
        t0 = min(int(t[0]) for t, _ in index.values())
        t1 = max(int(t[-1]) for t, _ in index.values())
        compressed = self._zstd.compress(records)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=t0, message_end_time=t1,
                      uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records))
        chunk_bytes = _record_bytes(chunk)
        chunk_start = self._pos
        self._emit(chunk_bytes)
        offsets: dict[int, int] = {}
        index_start = self._pos
        for channel_id, (times, where) in index.items():
            m = len(times)
            pairs = np.empty((m, 2), dtype="<u8")
            pairs[:, 0] = times
            pairs[:, 1] = where
            offsets[channel_id] = self._pos
            self._emit(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + 16 * m, channel_id, 16 * m))
            self._emit(pairs.tobytes())
            self._counts[channel_id] += m
            self._messages += m
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=chunk_start,
            chunk_length=len(chunk_bytes), message_index_offsets=offsets,
            message_index_length=self._pos - index_start, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(records)))
        self._t_start = t0 if self._t_start is None else min(self._t_start, t0)
        self._t_end = max(self._t_end, t1)

    def flush(self) -> None:
        self._f.flush()

    def finish(self) -> None:
        """Data end (with the data section's CRC), summary, footer, closing magic."""
        self._emit(_record_bytes(DataEnd(data_section_crc=self._crc)))
        summary_start = self._pos
        builder = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: int, records: Sequence[McapRecord]) -> None:
            begin = builder.count
            for r in records:
                r.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                        group_length=builder.count - begin))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._messages, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=self._n_attachments,
            metadata_count=self._n_metadata, chunk_count=len(self._chunk_indexes),
            message_start_time=self._t_start or 0, message_end_time=self._t_end,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + builder.count
        for g in groups:
            g.write(builder)
        summary = builder.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start)
        summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._f.write(summary)
        self._f.write(footer_head + struct.pack("<I", summary_crc) + MAGIC)
        self._f.flush()


# --- writing a run -----------------------------------------------------------------------------


def _tick_dtype(widths: Sequence[int]) -> np.dtype:
    """One packed record per tick: for each per-tick channel, an MCAP message record
    (opcode, length, channel, sequence, log time, publish time) followed by its protobuf
    payload (``_payload_dtype``)."""
    fields: list[tuple] = []
    for c, k in enumerate(widths):
        fields += [(f"op{c}", "u1"), (f"len{c}", "<u8"), (f"ch{c}", "<u2"), (f"seq{c}", "<u4"),
                   (f"lt{c}", "<u8"), (f"pt{c}", "<u8"), (f"p{c}", _payload_dtype(k)[0])]
    return np.dtype(fields)  # packed: numpy does not align unless asked


def _json_message(channel_id: int, sequence: int, log_time: int, payload: dict) -> bytes:
    data = json.dumps(payload, allow_nan=False).encode()
    return _record_bytes(Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                                 publish_time=log_time, data=data))


class RunLogger:
    """Writes a run log incrementally: ``append`` batches of ticks, ``end``, ``close``.

    The file is opened (after ``check_writable``) and its header, schemas, channels,
    metadata and model attachment are written at once; ticks are buffered and written as a
    chunk every ``chunk_ticks`` ticks. ``close`` (also on leaving a ``with`` block, exceptions
    included) writes the ticks still buffered, the summary and the footer. A log closed before
    ``end`` was called reads back as incomplete.

    Args:
        path: output file (overwritten).
        internal_names: the controller's signal names (``Run.internal_names``), K of them.
        metadata: ``Run.metadata`` (JSON-friendly; keys are strings).
        model_xml: the MJCF simulated (``Run.model_xml``), attached as ``model.xml``; or None.
        expected_samples: number of ticks the run will have, if known (a cross-check).
        chunk_ticks: ticks per chunk.
        compression_level: zstd level.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        internal_names: Sequence[str] = (),
        metadata: Mapping[str, Any] | None = None,
        model_xml: str | None = None,
        expected_samples: int | None = None,
        chunk_ticks: int = DEFAULT_CHUNK_TICKS,
        compression_level: int = DEFAULT_COMPRESSION_LEVEL,
    ) -> None:
        if not (isinstance(chunk_ticks, int) and chunk_ticks >= 1):
            raise ValueError(f"chunk_ticks must be a positive integer, got {chunk_ticks!r}")
        names = tuple(str(n) for n in internal_names)
        run_md, json_keys = _encode_metadata(metadata or {})  # fails before the file exists
        self.path = check_writable(path)
        self.internal_names = names
        self.chunk_ticks = chunk_ticks
        self._widths = (1 + len(STATE_NAMES), len(CONTROL_NAMES)) + ((len(names),) if names else ())
        self._dtype = _tick_dtype(self._widths)
        self._pending: list[tuple[np.ndarray, ...]] = []
        self._n_pending = 0
        self._written = 0  # ticks written into chunks
        self._last_time = -math.inf
        self._extra_first: list[tuple[int, bytes]] = []  # (log time, record) to open the next chunk
        self._extra_last: list[tuple[int, bytes]] = []  # ... to close it
        self._status_seq = 0
        self._ended = False
        self._closed = False
        self._file = open(self.path, "wb")
        try:
            self._mcap = _McapWriter(self._file, compression_level=compression_level)
            self._start(run_md, json_keys, model_xml, expected_samples)
        except BaseException:
            self._file.close()
            raise

    def _start(self, run_md: dict[str, str], json_keys: list[str], model_xml: str | None,
               expected_samples: int | None) -> None:
        w = self._mcap
        w.start()
        fields = _field_names(self.internal_names)
        state_fields = ("t",) + STATE_NAMES
        # Units travel in the channels' metadata (a descriptor has no place for them).
        s = w.add_schema("ipmj.State", "protobuf", _proto_schema("State", state_fields))
        c = w.add_schema("ipmj.Control", "protobuf", _proto_schema("Control", CONTROL_NAMES))
        self._ch_state = w.add_channel(TOPIC_STATE, "protobuf", s, {
            "fields": ",".join(state_fields), "units": ",".join(("s",) + STATE_UNITS)})
        self._ch_control = w.add_channel(TOPIC_CONTROL, "protobuf", c, {
            "fields": ",".join(CONTROL_NAMES), "units": "m or m/s,N,N,N",
            "force_applied": "commanded + disturbance, saturated"})
        self._channels = [self._ch_state, self._ch_control]
        if self.internal_names:
            i = w.add_schema("ipmj.ControllerInternals", "protobuf", _proto_schema("ControllerInternals", fields))
            self._channels.append(w.add_channel(TOPIC_INTERNALS, "protobuf", i, {
                "fields": ",".join(fields), "names": json.dumps(list(self.internal_names))}))
        st = w.add_schema("ipmj.Status", "jsonschema", _STATUS_SCHEMA)
        self._ch_status = w.add_channel(TOPIC_STATUS, "json", st, {})
        w.add_metadata("ipmj.log", {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "state_names": json.dumps(list(STATE_NAMES)),
            "control_names": json.dumps(list(CONTROL_NAMES)),
            "internal_names": json.dumps(list(self.internal_names)),
            "internal_fields": json.dumps(list(fields)),
            "run_json_keys": json.dumps(json_keys),
            "samples": "" if expected_samples is None else str(int(expected_samples)),
            "chunk_ticks": str(self.chunk_ticks),
            "time": "log_time = publish_time = simulated time, ns",
        })
        w.add_metadata("ipmj.run", run_md)
        w.add_metadata("versions", versions())
        if model_xml is not None:
            w.add_attachment("model.xml", "application/xml", model_xml.encode())
        self._extra_first.append((0, self._status_record({"event": "start", "status": _STATUS_START,
                                                          "reason": "", "time": 0.0}, 0)))
        w.flush()

    def _status_record(self, payload: dict, log_time: int) -> bytes:
        rec = _json_message(self._ch_status, self._status_seq, log_time, payload)
        self._status_seq += 1
        return rec

    # -- ticks --

    def append(
        self,
        time: np.ndarray,
        state: np.ndarray,
        reference: np.ndarray,
        force_commanded: np.ndarray,
        force_applied: np.ndarray,
        disturbance: np.ndarray,
        internals: np.ndarray | None = None,
    ) -> None:
        """Buffer m ticks (m >= 1; scalars for one tick) and write every full chunk.

        Each call costs ~10 us of numpy overhead, so a caller inside a control loop appends
        batches (say every 100 ticks) rather than single ticks.

        Args:
            time: (m,) s, increasing, after every tick appended before.
            state: (m, 4) ``[theta, theta_dot, x, x_dot]``.
            reference, force_commanded, force_applied, disturbance: (m,).
            internals: (m, K) in the order of ``internal_names`` (None if K = 0).
        """
        self._check_open()
        if self._ended:
            raise ValueError("ticks appended after end()")
        t = np.atleast_1d(np.asarray(time, dtype=float))
        m = len(t)
        cols = [np.asarray(a, dtype=float).reshape(m) if np.ndim(a) else np.full(m, float(a))
                for a in (reference, force_commanded, force_applied, disturbance)]
        st = np.asarray(state, dtype=float).reshape(m, len(STATE_NAMES))
        k = len(self.internal_names)
        if k:
            if internals is None:
                raise ValueError(f"internals are required: the controller has {k} signals")
            inter = np.asarray(internals, dtype=float).reshape(m, k)
        elif internals is not None and np.size(internals):
            raise ValueError("internals given for a controller with no internal signals")
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("tick times must be finite and >= 0 s")
        if m and (t[0] <= self._last_time or np.any(np.diff(t) <= 0)):
            raise ValueError("tick times must increase")
        if m == 0:
            return
        self._last_time = float(t[-1])
        values = [np.column_stack([t, st]), np.column_stack(cols)] + ([inter] if k else [])
        self._pending.append(tuple(values))
        self._n_pending += m
        while self._n_pending > self.chunk_ticks:  # keep the last full chunk for the end status
            self._write_chunk(self.chunk_ticks)

    def _take(self, n: int) -> list[np.ndarray]:
        """The first n buffered ticks, one (n, width) array per channel."""
        joined = [np.concatenate(parts) for parts in zip(*self._pending)] if len(self._pending) > 1 \
            else list(self._pending[0])
        rest = joined[0].shape[0] - n
        self._pending = [tuple(a[n:] for a in joined)] if rest else []
        self._n_pending = rest
        return [a[:n] for a in joined]

    def _write_chunk(self, n: int) -> None:
        """One chunk: the extra records that open it, n ticks, the extra records that close it."""
        values = self._take(n) if n else []
        first = b"".join(r for _, r in self._extra_first)
        last = b"".join(r for _, r in self._extra_last)
        index: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        status_times: list[int] = []
        status_offsets: list[int] = []
        pos = 0
        for lt, r in self._extra_first:
            status_times.append(lt)
            status_offsets.append(pos)
            pos += len(r)
        body = b""
        if n:
            ticks = np.empty(n, dtype=self._dtype)
            ns = np.rint(values[0][:, 0] * 1e9).astype(np.int64)
            seq = (np.arange(self._written, self._written + n, dtype=np.int64) & 0xFFFFFFFF)
            offset_in_tick = 0
            for c, (channel_id, width, v) in enumerate(zip(self._channels, self._widths, values)):
                payload_dtype, tags = _payload_dtype(width)
                ticks[f"op{c}"] = Opcode.MESSAGE
                ticks[f"len{c}"] = _MSG_HEADER + payload_dtype.itemsize
                ticks[f"ch{c}"] = channel_id
                ticks[f"seq{c}"] = seq
                ticks[f"lt{c}"] = ns
                ticks[f"pt{c}"] = ns
                payload = ticks[f"p{c}"]
                template = np.zeros(1, dtype=payload_dtype)
                for i in range(1, width + 1):
                    template[f"g{i}"] = np.frombuffer(_varint((i << 3) | 1), dtype=np.uint8)
                payload[...] = template[0]
                for i in range(width):
                    payload[f"v{i + 1}"] = v[:, i]
                where = pos + offset_in_tick + np.arange(n, dtype=np.int64) * self._dtype.itemsize
                index[channel_id] = (ns, where)
                offset_in_tick += 9 + _MSG_HEADER + payload_dtype.itemsize
            body = ticks.tobytes()
            pos += len(body)
        for lt, r in self._extra_last:
            status_times.append(lt)
            status_offsets.append(pos)
            pos += len(r)
        if status_times:
            index[self._ch_status] = (np.array(status_times, dtype=np.int64),
                                      np.array(status_offsets, dtype=np.int64))
        if not index:
            return
        self._mcap.add_chunk(first + body + last, index)
        self._written += n
        self._extra_first.clear()
        self._extra_last.clear()

    def flush(self) -> None:
        """Write the buffered ticks as a chunk now and flush the file (to the OS, no fsync)."""
        self._check_open()
        if self._n_pending:
            self._write_chunk(self._n_pending)
        self._mcap.flush()

    def end(self, *, status: str, reason: str, end_time: float, final_state: np.ndarray) -> None:
        """Record how the run ended (``Run.status``, ``reason``, ``end_time`` s, ``final_state`` (4,))."""
        self._check_open()
        if self._ended:
            raise ValueError("end() was already called")
        fs = np.asarray(final_state, dtype=float).reshape(len(STATE_NAMES))
        t = float(end_time)
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"end_time must be finite and >= 0 s, got {end_time!r}")
        payload = {"event": "end", "status": str(status), "reason": str(reason), "time": t,
                   "samples": self._written + self._n_pending,
                   "final_state": {n: _json_number(v) for n, v in zip(STATE_NAMES, fs)}}
        self._extra_last.append((int(round(t * 1e9)), self._status_record(payload, int(round(t * 1e9)))))
        self._ended = True

    def close(self) -> None:
        """Write what is buffered, the summary and the footer, and close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._n_pending or self._extra_first or self._extra_last:
                self._write_chunk(self._n_pending)
            self._mcap.finish()
        finally:
            self._file.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"the log {self.path} is closed")

    def __enter__(self) -> "RunLogger":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write(
    run: Run,
    path: str | os.PathLike,
    *,
    chunk_ticks: int = DEFAULT_CHUNK_TICKS,
    compression_level: int = DEFAULT_COMPRESSION_LEVEL,
) -> Path:
    """Write ``run`` to the MCAP file ``path`` (overwritten); returns the path.

    Raises ``ValueError`` before creating anything if ``path`` cannot be written or the
    metadata is not JSON-serialisable (``TypeError``). The file is finished (summary, footer)
    on every exit path; if writing fails part-way it reads back as incomplete.
    """
    with RunLogger(path, internal_names=run.internal_names, metadata=run.metadata,
                   model_xml=run.model_xml, expected_samples=len(run), chunk_ticks=chunk_ticks,
                   compression_level=compression_level) as logger:
        if len(run):
            logger.append(run.time, run.state, run.reference, run.force_commanded,
                          run.force_applied, run.disturbance,
                          run.internals if run.internal_names else None)
        logger.end(status=run.status, reason=run.reason, end_time=run.end_time,
                   final_state=run.final_state)
    return logger.path


# --- reading -----------------------------------------------------------------------------------


@dataclasses.dataclass
class _Scan:
    """What a pass over the file found."""

    size: int
    complete: bool = False  # the file ends with a footer and the closing magic
    detail: str = ""
    chunks: int = 0
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    attachments: list[Attachment] = dataclasses.field(default_factory=list)
    # channel id -> lists of sequence numbers, log times (ns), payloads
    messages: dict[int, tuple[list[int], list[int], list[memoryview]]] = dataclasses.field(default_factory=dict)


_NAMES = {int(op): op.name for op in Opcode}


def _parse(cls, body: memoryview):
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def _add_message(scan: _Scan, data: memoryview, start: int, end: int) -> None:
    channel_id, seq, log_time, _ = struct.unpack_from("<HIQQ", data, start)
    entry = scan.messages.setdefault(channel_id, ([], [], []))
    entry[0].append(seq)
    entry[1].append(log_time)
    entry[2].append(data[start + _MSG_HEADER:end])


def _scan_chunk(scan: _Scan, body: memoryview, where: int, check_crcs: bool) -> None:
    chunk = _parse(Chunk, body)
    if chunk.compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        except zstandard.ZstdError as exc:
            raise LogCorruptError(f"chunk at byte {where}: cannot decompress it ({exc})") from None
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise LogFormatError(f"chunk at byte {where}: unsupported compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise LogCorruptError(f"chunk at byte {where}: {len(data)} bytes after decompression, "
                              f"{chunk.uncompressed_size} expected")
    if check_crcs and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogCorruptError(f"chunk at byte {where}: CRC mismatch (expected {chunk.uncompressed_crc:#010x}, "
                              f"computed {zlib.crc32(data):#010x}): the file is damaged")
    view = memoryview(data)
    pos, size = 0, len(data)
    while pos < size:
        if pos + 9 > size:
            raise LogCorruptError(f"chunk at byte {where}: a record overruns the chunk")
        op, length = struct.unpack_from("<BQ", view, pos)
        start, end = pos + 9, pos + 9 + length
        if end > size:
            raise LogCorruptError(f"chunk at byte {where}: a record overruns the chunk")
        if op == Opcode.MESSAGE:
            if length < _MSG_HEADER:
                raise LogCorruptError(f"chunk at byte {where}: a message record is too short")
            _add_message(scan, view, start, end)
        elif op == Opcode.SCHEMA:
            s = _parse(Schema, view[start:end])
            scan.schemas.setdefault(s.id, s)
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, view[start:end])
            scan.channels.setdefault(c.id, c)
        pos = end
    scan.chunks += 1


def _scan(buf: bytes, check_crcs: bool) -> _Scan:
    """One pass over the records; stops at the first one that the file does not hold entirely."""
    size = len(buf)
    scan = _Scan(size=size)
    if size < 8 and MAGIC.startswith(buf):
        scan.detail = f"the file ends inside the opening magic ({size} bytes)"
        return scan
    if buf[:8] != MAGIC:
        raise LogFormatError("not an MCAP file (it does not start with the MCAP magic)")
    view = memoryview(buf)
    pos = 8
    while True:
        if pos == size:
            scan.detail = f"the file ends after {size} bytes, at a record boundary, before the footer"
            break
        if pos + 9 > size:
            scan.detail = f"the file ends inside a record header at byte {pos} of {size}"
            break
        op, length = struct.unpack_from("<BQ", view, pos)
        start, end = pos + 9, pos + 9 + length
        if end > size:
            name = _NAMES.get(op, f"opcode {op:#04x}")
            scan.detail = f"the file ends inside a {name} record (bytes {pos}..{end}) after {size} bytes"
            break
        body = view[start:end]
        if op == Opcode.CHUNK:
            _scan_chunk(scan, body, pos, check_crcs)
        elif op == Opcode.MESSAGE:
            _add_message(scan, view, start, end)
        elif op == Opcode.SCHEMA:
            s = _parse(Schema, body)
            scan.schemas.setdefault(s.id, s)  # the summary repeats them
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, body)
            scan.channels.setdefault(c.id, c)
        elif op == Opcode.METADATA:
            m = _parse(Metadata, body)
            scan.metadata[m.name] = m.metadata
        elif op == Opcode.ATTACHMENT:
            if check_crcs:
                (crc,) = struct.unpack_from("<I", body, length - 4)
                if crc != 0 and crc != zlib.crc32(body[:-4]):
                    raise LogCorruptError(f"attachment at byte {pos}: CRC mismatch: the file is damaged")
            scan.attachments.append(_parse(Attachment, body))
        elif op == Opcode.DATA_END:
            (crc,) = struct.unpack_from("<I", body, 0)
            if check_crcs and crc != 0 and crc != zlib.crc32(view[:pos]):
                raise LogCorruptError(f"data section CRC mismatch (expected {crc:#010x}): the file is damaged")
        elif op == Opcode.FOOTER:
            footer = _parse(Footer, body)
            if check_crcs and footer.summary_crc != 0:
                head = footer.summary_start or pos
                if zlib.crc32(view[head:end - 4]) != footer.summary_crc:
                    raise LogCorruptError("summary CRC mismatch: the file is damaged")
            if buf[end:] == MAGIC:
                scan.complete = True
            elif MAGIC.startswith(buf[end:]):
                scan.detail = "the file ends inside the closing magic"
            else:
                raise LogCorruptError(f"{size - end} unexpected bytes after the footer")
            break
        pos = end
    if not scan.complete:
        # A writer that was killed never wrote a footer; a file that has one but whose records
        # do not chain up to it is damaged, not truncated.
        if size >= 8 + 37 and buf[-8:] == MAGIC and buf[-37] == Opcode.FOOTER \
                and buf[-36:-28] == struct.pack("<Q", 20):
            raise LogCorruptError(f"records do not chain up to the footer ({scan.detail}): the file is damaged")
    return scan


def _read_file(path: str | os.PathLike) -> bytes:
    p = Path(path)
    if p.is_dir():
        raise LogFormatError(f"{p} is a directory, not a log")
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise LogFormatError(f"no such log: {p}") from None


def _channel_by_topic(scan: _Scan, topic: str) -> int | None:
    for cid, ch in scan.channels.items():
        if ch.topic == topic:
            return cid
    return None


def _decode_floats(scan: _Scan, topic: str, width: int) -> np.ndarray:
    """The (n, width) float64 values of a per-tick channel, checked to be ticks 0..n-1."""
    cid = _channel_by_topic(scan, topic)
    if cid is None:
        return np.empty((0, width))
    seqs, _, payloads = scan.messages.get(cid, ([], [], []))
    n = len(payloads)
    if n and not np.array_equal(np.asarray(seqs, dtype=np.int64),
                                np.arange(n, dtype=np.int64) & 0xFFFFFFFF):
        raise LogCorruptError(f"{topic}: messages are not ticks 0..{n - 1} in order")
    raw = b"".join(payloads)
    payload_dtype, tags = _payload_dtype(width)
    if len(raw) != n * payload_dtype.itemsize:
        raise LogCorruptError(f"{topic}: payloads are not {payload_dtype.itemsize}-byte messages of "
                              f"{width} doubles")
    rec = np.frombuffer(raw, dtype=payload_dtype)
    if n:
        tag_view = np.concatenate([rec[f"g{i}"].reshape(n, -1) for i in range(1, width + 1)], axis=1)
        if np.any(tag_view != np.frombuffer(tags, dtype=np.uint8)):
            raise LogCorruptError(f"{topic}: a payload is not ipmj's fixed protobuf layout")
    out = np.empty((n, width))
    for i in range(width):
        out[:, i] = rec[f"v{i + 1}"]
    return out


def _status_events(scan: _Scan) -> list[dict]:
    cid = _channel_by_topic(scan, TOPIC_STATUS)
    if cid is None:
        return []
    try:
        return [json.loads(bytes(p)) for p in scan.messages.get(cid, ([], [], []))[2]]
    except ValueError as exc:
        raise LogCorruptError(f"{TOPIC_STATUS}: a message is not JSON ({exc})") from None


def _end_event(scan: _Scan) -> dict | None:
    ends = [e for e in _status_events(scan) if e.get("event") == "end"]
    return ends[-1] if ends else None


def _incomplete_detail(scan: _Scan, end: dict | None) -> str:
    if not scan.complete:
        return scan.detail
    if end is None:
        return "the log was closed before the run ended (no end status)"
    return ""


#: The Run field that holds the MJCF (``model_xml_source`` behind the lazy ``Run.model_xml``).
_MODEL_FIELD = next((f.name for f in dataclasses.fields(Run) if f.name in ("model_xml_source", "model_xml")),
                    "model_xml")


def _build_run(scan: _Scan, where: str) -> tuple[Run | None, str]:
    """The run in ``scan`` and, if the log is incomplete, why ("" if complete)."""
    log_md = scan.metadata.get("ipmj.log")
    end = _end_event(scan)
    detail = _incomplete_detail(scan, end)
    if log_md is None:
        if detail:
            return None, detail + "; not even the log's description was written"
        raise LogFormatError(f"{where} is an MCAP file but not an ipmj run log (no 'ipmj.log' metadata)")
    if log_md.get("format") != FORMAT or log_md.get("format_version") != FORMAT_VERSION:
        raise LogFormatError(f"{where}: unsupported log format {log_md.get('format')!r} "
                             f"version {log_md.get('format_version')!r}")
    names = tuple(json.loads(log_md["internal_names"]))
    json_keys = set(json.loads(log_md["run_json_keys"]))
    run_md = scan.metadata.get("ipmj.run")
    if run_md is None:
        if detail:
            return None, detail + "; the run's metadata was not written"
        raise LogCorruptError(f"{where}: no 'ipmj.run' metadata record")
    metadata = {k: (json.loads(v) if k in json_keys else v) for k, v in run_md.items()}
    state = _decode_floats(scan, TOPIC_STATE, 1 + len(STATE_NAMES))
    control = _decode_floats(scan, TOPIC_CONTROL, len(CONTROL_NAMES))
    internals = _decode_floats(scan, TOPIC_INTERNALS, len(names)) if names else None
    counts = [len(state), len(control)] + ([len(internals)] if names else [])
    n = min(counts)
    if not detail:
        try:
            expected = {int(end["samples"])} | ({int(log_md["samples"])} if log_md.get("samples") else set())
        except (KeyError, TypeError, ValueError) as exc:
            raise LogCorruptError(f"{where}: malformed sample count ({exc!r})") from None
        if len(set(counts) | expected) != 1:
            raise LogCorruptError(f"{where}: sample counts disagree (channels {counts}, expected {sorted(expected)})")
    elif n == 0:
        return None, detail
    model = next((a for a in scan.attachments if a.name == "model.xml"), None)
    run = Run(
        time=state[:n, 0].copy(),
        state=state[:n, 1:].copy(),
        reference=control[:n, 0].copy(),
        force_commanded=control[:n, 1].copy(),
        force_applied=control[:n, 2].copy(),
        disturbance=control[:n, 3].copy(),
        internals=internals[:n].copy() if names else np.full((n, 0), np.nan),
        internal_names=names,
        status=_INCOMPLETE,
        reason=f"incomplete log: {detail}",
        end_time=float(state[n - 1, 0]) if n else 0.0,
        final_state=np.full(len(STATE_NAMES), np.nan),  # unknown: never invented
        metadata=metadata,
        **{_MODEL_FIELD: bytes(model.data).decode() if model is not None else None},
    )
    if not detail:
        try:
            run.status = str(end["status"])
            run.reason = str(end.get("reason", ""))
            run.end_time = float(end["time"])
            run.final_state = np.array([_from_json_number(end["final_state"][k]) for k in STATE_NAMES])
        except (KeyError, TypeError, ValueError) as exc:
            raise LogCorruptError(f"{where}: malformed end status ({exc!r})") from None
    return run, detail


def read(path: str | os.PathLike, *, check_crcs: bool = True, allow_incomplete: bool = False) -> Run:
    """The ``Run`` logged in ``path``, equal (``Run.equals``) to the one written.

    Args:
        path: an ipmj run log.
        check_crcs: verify the chunk, attachment, data-section and summary CRCs.
        allow_incomplete: return the complete ticks of an incomplete log (status
            ``"incomplete"``, ``reason`` says why, ``final_state`` NaN, ``end_time`` the last
            tick's time) instead of raising.

    Raises:
        IncompleteLogError: the log ends early (``.partial_run`` holds its complete ticks),
            or with ``allow_incomplete`` when it holds no complete tick at all.
        LogCorruptError: damaged content (CRC mismatch, undecodable chunk, bad layout).
        LogFormatError: missing file, not an MCAP file, not an ipmj log.
    """
    scan = _scan(_read_file(path), check_crcs)
    run, detail = _build_run(scan, str(path))
    if not detail:
        return run
    if run is not None and allow_incomplete:
        return run
    samples = f"{len(run)} complete ticks (0 .. {run.end_time:.6g} s)" if run is not None else "no complete tick"
    hint = "; read(..., allow_incomplete=True) returns them" if run is not None else ""
    raise IncompleteLogError(f"{path}: incomplete log: {detail}; {samples}{hint}",
                             partial_run=run, detail=detail)


@dataclasses.dataclass(frozen=True)
class ChannelInfo:
    """A channel of a log: topic, schema name, message encoding, number of messages read."""

    topic: str
    schema: str
    encoding: str
    messages: int


@dataclasses.dataclass(frozen=True)
class LogInfo:
    """What ``ipmj log`` prints.

    Attributes:
        path, size_bytes: the file.
        complete: the file is finished and the run's end is recorded.
        detail: why not, if not.
        chunks: complete chunks read.
        channels: every channel, with the messages read from complete chunks.
        first_time, last_time: log times of the first and last message, s (None if none).
        metadata: metadata records, name -> {key: text}.
        attachments: (name, media type, bytes) of each attachment.
        status, reason, end_time: the run's end (None/""/None if not recorded).
        samples: complete ticks.
    """

    path: Path
    size_bytes: int
    complete: bool
    detail: str
    chunks: int
    channels: tuple[ChannelInfo, ...]
    first_time: float | None
    last_time: float | None
    metadata: dict[str, dict[str, str]]
    attachments: tuple[tuple[str, str, int], ...]
    status: str | None
    reason: str
    end_time: float | None
    samples: int


def info(path: str | os.PathLike, *, check_crcs: bool = True) -> LogInfo:
    """Summary of the log at ``path``; a truncated log is described (``complete`` False),
    not refused. Raises ``LogCorruptError``/``LogFormatError`` like ``read``."""
    scan = _scan(_read_file(path), check_crcs)
    end = _end_event(scan)
    channels = []
    times: list[int] = []
    for cid, ch in sorted(scan.channels.items()):
        _, lts, _ = scan.messages.get(cid, ([], [], []))
        if lts:
            times += [min(lts), max(lts)]
        schema = scan.schemas.get(ch.schema_id)
        channels.append(ChannelInfo(ch.topic, schema.name if schema else "", ch.message_encoding, len(lts)))
    sid = _channel_by_topic(scan, TOPIC_STATE)
    samples = len(scan.messages.get(sid, ([], [], []))[0]) if sid is not None else 0
    detail = _incomplete_detail(scan, end)
    return LogInfo(
        path=Path(path), size_bytes=scan.size, complete=not detail, detail=detail, chunks=scan.chunks,
        channels=tuple(channels),
        first_time=min(times) / 1e9 if times else None, last_time=max(times) / 1e9 if times else None,
        metadata=scan.metadata,
        attachments=tuple((a.name, a.media_type, len(a.data)) for a in scan.attachments),
        status=str(end["status"]) if end else None, reason=str(end.get("reason", "")) if end else "",
        end_time=float(end["time"]) if end else None, samples=samples,
    )

"""Reading a run log back: ``read``, equal (``Run.equals``) to the run written, bit for bit.

The file is read by ``ipmj.log.scanner``; a log that ends early is reported, never returned
silently: ``read`` raises ``IncompleteLogError`` (carrying the partial run, status
``"incomplete"``) unless ``allow_incomplete=True``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from ipmj.log.errors import IncompleteLogError, LogCorruptError, LogFormatError
from ipmj.log.model_guard import check_model_xml
from ipmj.log.scanner import Scan, scan
from ipmj.log.schemas import (
    CONTROL_NAMES,
    FORMAT,
    FORMAT_VERSION,
    STATUS_INCOMPLETE,
    TOPIC_CONTROL,
    TOPIC_INTERNALS,
    TOPIC_MEASURED_STATE,
    TOPIC_STATE,
    TOPIC_STATUS,
    from_json_number,
    payload_dtype,
)
from ipmj.loop.simulation import STATE_NAMES, Run

__all__ = ["read", "read_log_bytes", "channel_by_topic", "end_event", "incomplete_detail"]


def read_log_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of the log at ``path``; ``LogFormatError`` if there is no such file."""
    p = Path(path)
    if p.is_dir():
        raise LogFormatError(f"{p} is a directory, not a log")
    if p.exists() and not p.is_file():  # a device or a pipe may never end
        raise LogFormatError(f"{p} is not a regular file, not a log")
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise LogFormatError(f"no such log: {p}") from None


def channel_by_topic(found: Scan, topic: str) -> int | None:
    """The id of the channel of ``topic``, or None."""
    for cid, ch in found.channels.items():
        if ch.topic == topic:
            return cid
    return None


def _decode_floats(found: Scan, topic: str, width: int) -> np.ndarray:
    """The (n, width) float64 values of a per-tick channel, checked to be ticks 0..n-1."""
    cid = channel_by_topic(found, topic)
    if cid is None:
        return np.empty((0, width))
    seqs, _, payloads = found.messages.get(cid, ([], [], []))
    n = len(payloads)
    if n and width * 9 > len(payloads[0]):  # each field takes >= 9 bytes: check before building its layout
        raise LogCorruptError(f"{topic}: {width} signals claimed, a message of {len(payloads[0])} bytes")
    if n and not np.array_equal(np.asarray(seqs, dtype=np.int64),
                                np.arange(n, dtype=np.int64) & 0xFFFFFFFF):
        raise LogCorruptError(f"{topic}: messages are not ticks 0..{n - 1} in order")
    raw = b"".join(payloads)
    layout, tags = payload_dtype(width)
    if len(raw) != n * layout.itemsize:
        raise LogCorruptError(f"{topic}: payloads are not {layout.itemsize}-byte messages of "
                              f"{width} doubles")
    rec = np.frombuffer(raw, dtype=layout)
    if n:
        tag_view = np.concatenate([rec[f"g{i}"].reshape(n, -1) for i in range(1, width + 1)], axis=1)
        if np.any(tag_view != np.frombuffer(tags, dtype=np.uint8)):
            raise LogCorruptError(f"{topic}: a payload is not ipmj's fixed protobuf layout")
    out = np.empty((n, width))
    for i in range(width):
        out[:, i] = rec[f"v{i + 1}"]
    return out


def _status_events(found: Scan) -> list[dict]:
    cid = channel_by_topic(found, TOPIC_STATUS)
    if cid is None:
        return []
    try:
        events = [json.loads(bytes(p)) for p in found.messages.get(cid, ([], [], []))[2]]
    except (ValueError, RecursionError) as exc:
        raise LogCorruptError(f"{TOPIC_STATUS}: a message is not JSON ({exc})") from None
    if not all(isinstance(e, dict) for e in events):
        raise LogCorruptError(f"{TOPIC_STATUS}: a message is not a JSON object")
    return events


def end_event(found: Scan) -> dict | None:
    """The last ``/status`` end event, or None if the run's end was not recorded."""
    ends = [e for e in _status_events(found) if e.get("event") == "end"]
    return ends[-1] if ends else None


def incomplete_detail(found: Scan, end: dict | None) -> str:
    """Why the log is incomplete; "" if it is complete (finished file, end recorded)."""
    if not found.complete:
        return found.detail
    if end is None:
        return "the log was closed before the run ended (no end status)"
    return ""


#: The Run field that holds the MJCF (``model_xml_source`` behind the lazy ``Run.model_xml``).
_MODEL_FIELD = next((f.name for f in dataclasses.fields(Run) if f.name in ("model_xml_source", "model_xml")),
                    "model_xml")


def _build_run(found: Scan, where: str) -> tuple[Run | None, str]:
    """The run in ``found`` and, if the log is incomplete, why ("" if complete)."""
    log_md = found.metadata.get("ipmj.log")
    end = end_event(found)
    detail = incomplete_detail(found, end)
    if log_md is None:
        if detail:
            return None, detail + "; not even the log's description was written"
        raise LogFormatError(f"{where} is an MCAP file but not an ipmj run log (no 'ipmj.log' metadata)")
    if log_md.get("format") != FORMAT or log_md.get("format_version") != FORMAT_VERSION:
        raise LogFormatError(f"{where}: unsupported log format {log_md.get('format')!r} "
                             f"version {log_md.get('format_version')!r}")
    try:
        names = tuple(json.loads(log_md["internal_names"]))
        json_keys = set(json.loads(log_md["run_json_keys"]))
    except (KeyError, TypeError, ValueError, RecursionError) as exc:
        raise LogCorruptError(f"{where}: malformed 'ipmj.log' metadata ({exc!r})") from None
    if not all(isinstance(n, str) for n in names):
        raise LogCorruptError(f"{where}: malformed 'ipmj.log' metadata (internal names are not strings)")
    run_md = found.metadata.get("ipmj.loop.record")
    if run_md is None:
        if detail:
            return None, detail + "; the run's metadata was not written"
        raise LogCorruptError(f"{where}: no 'ipmj.loop.record' metadata record")
    try:
        metadata = {k: (json.loads(v) if k in json_keys else v) for k, v in run_md.items()}
    except (ValueError, RecursionError) as exc:
        raise LogCorruptError(f"{where}: malformed 'ipmj.loop.record' metadata ({exc!r})") from None
    state = _decode_floats(found, TOPIC_STATE, 1 + len(STATE_NAMES))
    control = _decode_floats(found, TOPIC_CONTROL, len(CONTROL_NAMES))
    internals = _decode_floats(found, TOPIC_INTERNALS, len(names)) if names else None
    # A log without the channel (no sensor model, or older than it): the controller saw the state.
    has_measured = channel_by_topic(found, TOPIC_MEASURED_STATE) is not None
    measured = _decode_floats(found, TOPIC_MEASURED_STATE, 1 + len(STATE_NAMES)) if has_measured else None
    counts = [len(state), len(control)] + ([len(internals)] if names else []) \
        + ([len(measured)] if has_measured else [])
    n = min(counts)
    if not detail:
        try:
            expected = {int(end["samples"])} | ({int(log_md["samples"])} if log_md.get("samples") else set())
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise LogCorruptError(f"{where}: malformed sample count ({exc!r})") from None
        if len(set(counts) | expected) != 1:
            raise LogCorruptError(f"{where}: sample counts disagree (channels {counts}, expected {sorted(expected)})")
    elif n == 0:
        return None, detail
    model = next((a for a in found.attachments if a.name == "model.xml"), None)
    try:
        model_xml = bytes(model.data).decode() if model is not None else None
    except UnicodeDecodeError as exc:
        raise LogCorruptError(f"{where}: the model.xml attachment is not UTF-8 ({exc})") from None
    if model_xml is not None:  # what replay and video compile: untrusted input
        check_model_xml(model_xml, source=f"{where}: model.xml")
    run = Run(
        time=state[:n, 0].copy(),
        state=state[:n, 1:].copy(),
        reference=control[:n, 0].copy(),
        force_commanded=control[:n, 1].copy(),
        force_applied=control[:n, 2].copy(),
        disturbance=control[:n, 3].copy(),
        internals=internals[:n].copy() if names else np.full((n, 0), np.nan),
        internal_names=names,
        status=STATUS_INCOMPLETE,
        reason=f"incomplete log: {detail}",
        end_time=float(state[n - 1, 0]) if n else 0.0,
        final_state=np.full(len(STATE_NAMES), np.nan),  # unknown: never invented
        metadata=metadata,
        measured=measured[:n, 1:].copy() if has_measured else None,
        **{_MODEL_FIELD: model_xml},
    )
    if not detail:
        try:
            run.status = str(end["status"])
            run.reason = str(end.get("reason", ""))
            run.end_time = float(end["time"])
            run.final_state = np.array([from_json_number(end["final_state"][k]) for k in STATE_NAMES])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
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
        UnsafeModelError: (a LogFormatError) the ``model.xml`` attachment reaches outside
            itself (``ipmj.log.model_guard.check_model_xml``): it is never handed on.
    """
    found = scan(read_log_bytes(path), check_crcs)
    run, detail = _build_run(found, str(path))
    if not detail:
        return run
    if run is not None and allow_incomplete:
        return run
    samples = f"{len(run)} complete ticks (0 .. {run.end_time:.6g} s)" if run is not None else "no complete tick"
    hint = "; read(..., allow_incomplete=True) returns them" if run is not None else ""
    raise IncompleteLogError(f"{path}: incomplete log: {detail}; {samples}{hint}",
                             partial_run=run, detail=detail)

"""Writing a run log: ``write`` a finished ``Run``, or ``RunLogger`` to write one as it runs.

Layout (``ipmj.log``): header; the schemas and channels; metadata ``ipmj.log``, ``ipmj.loop.record``,
``versions``; attachment ``model.xml``; then chunks of ticks (``DEFAULT_CHUNK_TICKS`` each,
with the start status in the first and the end status in the last); then the summary.

Written whole (``ipmj.files``): the log is written to a temporary ``.NAME.HOST-PID-TAG.partial``
beside ``path`` and renamed onto ``path`` only once it is finished, so ``path`` holds either
its old content or a finished log. A writer that fails (an exception, a full disk) removes its
temporary; a killed one leaves it, and reading that temporary gives every complete chunk
(``IncompleteLogError``); ``ipmj.files.remove_partials`` sweeps it.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import json
import math
import os
import platform
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipmj.log.schemas import ipmj_version
from ipmj.files import atomic_path
from ipmj.log.mcap_writer import McapWriter, message_record, tick_records
from ipmj.log.scene import (
    DEFAULT_SCENE_RATE,
    TOPIC_LOG,
    TOPIC_SCENE,
    SceneDrawer,
    end_level,
    frame_ticks,
    log_line,
    log_schema,
    scene_schema,
)
from ipmj.log.schemas import (
    CONTROL_NAMES,
    FORMAT,
    FORMAT_VERSION,
    PROTO_PACKAGE,
    STATE_FIELDS,
    STATUS_SCHEMA,
    STATUS_START,
    TOPIC_CONTROL,
    TOPIC_INTERNALS,
    TOPIC_STATE,
    TOPIC_STATUS,
    TOPIC_MEASURED_STATE,
    field_names,
    json_number,
    proto_schema,
)
from ipmj.loop.simulation import STATE_NAMES, STATE_UNITS, Run

__all__ = ["write", "RunLogger", "check_writable", "versions", "DEFAULT_CHUNK_TICKS", "DEFAULT_COMPRESSION_LEVEL",
           "DEFAULT_SCENE_RATE"]

#: Ticks per chunk: 1 s at 1 kHz, ~140 KB before compression. A killed writer loses at most
#: the chunk in progress.
DEFAULT_CHUNK_TICKS = 1000
#: zstd level 1: float64 payloads barely compress, no better at level 3, and level 1 writes
#: faster.
DEFAULT_COMPRESSION_LEVEL = 1


@functools.cache
def _version_pairs() -> tuple[tuple[str, str], ...]:
    import mujoco
    from importlib.metadata import PackageNotFoundError, version

    try:
        mcap_version = version("mcap")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        mcap_version = "unknown"
    return (("ipmj", ipmj_version()), ("mujoco", mujoco.__version__), ("numpy", np.__version__),
            ("mcap", mcap_version), ("python", platform.python_version()), ("platform", platform.platform()))


def versions() -> dict[str, str]:
    """Versions recorded in every log: ipmj, mujoco, numpy, mcap, Python, platform (cached:
    the look-up is slow, and every log would repeat it)."""
    return dict(_version_pairs())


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


def _run_title(metadata: Mapping[str, Any]) -> str:
    """``controller (gains), task, condition, configuration``: what a run is, in one line."""
    sc = metadata.get("scenario")
    if isinstance(sc, Mapping):
        parts = [f"{sc.get('controller')} ({sc.get('gains')} gains)", f"task {sc.get('task')}",
                 str(sc.get("condition")), str(sc.get("configuration"))]
        return ", ".join(parts)
    ctrl = metadata.get("controller")
    name = ctrl.get("name") if isinstance(ctrl, Mapping) else ctrl
    return f"{name or 'a controller'}, {metadata.get('configuration') or 'upright'}"


def _check_scene_rate(rate: float) -> float:
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate >= 0):
        raise ValueError(f"scene_rate must be a finite number of frames per second >= 0 (0: no /scene), got {rate!r}")
    return float(rate)


class RunLogger:
    """Writes a run log incrementally: ``append`` batches of ticks, ``end``, ``close``.

    A temporary file beside ``path`` (``partial_path``) is opened (after ``check_writable``)
    and its header, schemas, channels, metadata and model attachment are written at once; ticks
    are buffered and written as a chunk every ``chunk_ticks`` ticks. ``close`` (also on leaving
    a ``with`` block normally) writes the ticks still buffered, the summary and the footer,
    syncs the file and renames it onto ``path``. A log closed before ``end`` was called reads
    back as incomplete. If writing fails (``OSError``...), or the ``with`` block raises, the
    temporary is removed and ``path`` keeps what it held (``abort``).

    Args:
        path: output file (replaced by the finished log).
        internal_names: the controller's signal names (``Run.internal_names``), K of them.
        metadata: ``Run.metadata`` (JSON-friendly; keys are strings).
        model_xml: the MJCF simulated (``Run.model_xml``), attached as ``model.xml``; or None.
        expected_samples: number of ticks the run will have, if known (a cross-check).
        chunk_ticks: ticks per chunk.
        compression_level: zstd level.
        measured: the run has a sensor model: ``/measured_state`` is written.
        scene_rate: frames per simulated second on ``/scene`` (``ipmj.log.scene``); 0: none.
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
        measured: bool = False,
        scene_rate: float = DEFAULT_SCENE_RATE,
    ) -> None:
        if not (isinstance(chunk_ticks, int) and chunk_ticks >= 1):
            raise ValueError(f"chunk_ticks must be a positive integer, got {chunk_ticks!r}")
        self.scene_rate = _check_scene_rate(scene_rate)
        names = tuple(str(n) for n in internal_names)
        run_md, json_keys = _encode_metadata(metadata or {})  # fails before the file exists
        self.path = check_writable(path)
        self.internal_names = names
        self.measured = bool(measured)
        self.chunk_ticks = chunk_ticks
        self._pending: list[tuple[np.ndarray, ...]] = []
        self._n_pending = 0
        self._written = 0  # ticks written into chunks
        self._last_time = -math.inf
        self._extra_first: list[tuple[int, int, bytes]] = []  # (channel, log time, record) to open the next chunk
        self._extra_last: list[tuple[int, int, bytes]] = []  # ... to close it
        self._sequence: collections.Counter = collections.Counter()  # per channel, of the records built here
        self._scene: SceneDrawer | None = None
        self._last_frame = -1
        self._ended = False
        self._closed = False
        self._target = atomic_path(self.path)  # renamed into place when it exits normally
        self.partial_path: Path = self._target.__enter__()
        try:
            self._file = open(self.partial_path, "wb")
        except BaseException as exc:
            self._closed = True
            self._target.__exit__(type(exc), exc, exc.__traceback__)
            raise
        with self._failing():
            self._mcap = McapWriter(self._file, compression_level=compression_level)
            self._start(run_md, json_keys, model_xml, expected_samples, metadata or {})

    @contextlib.contextmanager
    def _failing(self):
        """Any exception inside: the log is abandoned (temporary removed), then re-raised."""
        try:
            yield
        except BaseException as exc:
            self._discard(exc)
            raise

    def _start(self, run_md: dict[str, str], json_keys: list[str], model_xml: str | None,
               expected_samples: int | None, metadata: Mapping[str, Any]) -> None:
        w = self._mcap
        w.start()
        fields = field_names(self.internal_names)
        # Units travel in the channels' metadata (a descriptor has no place for them).
        s = self._add_protobuf_schema("State", STATE_FIELDS)
        c = self._add_protobuf_schema("Control", CONTROL_NAMES)
        self._ch_state = w.add_channel(TOPIC_STATE, "protobuf", s, {
            "fields": ",".join(STATE_FIELDS), "units": ",".join(("s",) + STATE_UNITS)})
        self._ch_control = w.add_channel(TOPIC_CONTROL, "protobuf", c, {
            "fields": ",".join(CONTROL_NAMES), "units": "m or m/s,N,N,N",
            "force_applied": "commanded + disturbance, saturated"})
        self._channels = [self._ch_state, self._ch_control]
        if self.internal_names:
            i = self._add_protobuf_schema("ControllerInternals", fields)
            self._channels.append(w.add_channel(TOPIC_INTERNALS, "protobuf", i, {
                "fields": ",".join(fields), "names": json.dumps(list(self.internal_names))}))
        if self.measured:
            self._channels.append(w.add_channel(TOPIC_MEASURED_STATE, "protobuf", s, {
                "fields": ",".join(STATE_FIELDS), "units": ",".join(("s",) + STATE_UNITS),
                "measured": "what the controller saw (sensor noise, quantisation, delay)"}))
        st = w.add_schema("ipmj.Status", "jsonschema", STATUS_SCHEMA)
        self._ch_status = w.add_channel(TOPIC_STATUS, "json", st, {})
        name, fds = log_schema()
        self._ch_log = w.add_channel(TOPIC_LOG, "protobuf", w.add_schema(name, "protobuf", fds), {})
        self._ch_scene = None
        if self.scene_rate:
            self._scene = SceneDrawer(model_xml, metadata)
            name, fds = scene_schema()
            self._ch_scene = w.add_channel(TOPIC_SCENE, "protobuf", w.add_schema(name, "protobuf", fds), {
                "rate_hz": f"{self.scene_rate:g}", "frame": "world", "geometry": self._scene.source})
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
        w.add_metadata("ipmj.loop.record", run_md)
        w.add_metadata("versions", versions())
        if model_xml is not None:
            w.add_attachment("model.xml", "application/xml", model_xml.encode())
        self._extra_first.append(self._status_record({"event": "start", "status": STATUS_START,
                                                      "reason": "", "time": 0.0}, 0))
        self._extra_first.append(self._record(self._ch_log, 0, log_line(0, "INFO", f"run started: {_run_title(metadata)}")))
        w.flush()

    def _add_protobuf_schema(self, message: str, fields: Sequence[str]) -> int:
        # Named by the message's fully qualified name: how Foxglove finds it in the descriptors.
        return self._mcap.add_schema(f"{PROTO_PACKAGE}.{message}", "protobuf", proto_schema(message, tuple(fields)))

    def _record(self, channel: int, log_time: int, data: bytes) -> tuple[int, int, bytes]:
        """``(channel, log_time, record)``: a message record of ``channel``, numbered in turn."""
        rec = message_record(channel, self._sequence[channel], log_time, data)
        self._sequence[channel] += 1
        return channel, log_time, rec

    def _status_record(self, payload: dict, log_time: int) -> tuple[int, int, bytes]:
        return self._record(self._ch_status, log_time, json.dumps(payload, allow_nan=False).encode())

    def _scene_records(self, ticks: np.ndarray, reference: np.ndarray) -> list[tuple[int, int, bytes]]:
        """The ``/scene`` frames among ``ticks`` ((n, 5): t and the state) of this chunk."""
        picks, self._last_frame = frame_ticks(ticks[:, 0], self.scene_rate, self._last_frame)
        times = np.round(ticks[picks, 0] * 1e9).astype(np.int64).tolist()
        return [self._record(self._ch_scene, lt, self._scene.frame(lt, ticks[i, 1:], reference[i]))
                for lt, i in zip(times, picks.tolist())]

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
        measured_state: np.ndarray | None = None,
    ) -> None:
        """Buffer m ticks (m >= 1; scalars for one tick) and write every full chunk.

        Each call has a fixed numpy overhead, so a caller inside a control loop appends
        batches (say every 100 ticks) rather than single ticks.

        Args:
            time: (m,) s, increasing, after every tick appended before.
            state: (m, 4) ``[theta, theta_dot, x, x_dot]``.
            reference, force_commanded, force_applied, disturbance: (m,).
            internals: (m, K) in the order of ``internal_names`` (None if K = 0).
            measured_state: (m, 4) what the controller saw; required with ``measured=True``.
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
        if self.measured != (measured_state is not None):
            raise ValueError("measured_state is required with measured=True and refused without")
        seen = [np.asarray(measured_state, dtype=float).reshape(m, len(STATE_NAMES))] if self.measured else []
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("tick times must be finite and >= 0 s")
        if m and (t[0] <= self._last_time or np.any(np.diff(t) <= 0)):
            raise ValueError("tick times must increase")
        if m == 0:
            return
        self._last_time = float(t[-1])
        values = [np.column_stack([t, st]), np.column_stack(cols)] + ([inter] if k else []) \
            + [np.column_stack([t, s]) for s in seen]
        self._pending.append(tuple(values))
        self._n_pending += m
        with self._failing():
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
        """One chunk: the extra records that open it, n ticks, their scene frames, the extra
        records that close it."""
        values = self._take(n) if n else []
        scene = self._scene_records(values[0], values[1][:, 0]) if n and self._scene is not None else []
        index: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        others: dict[int, tuple[list[int], list[int]]] = collections.defaultdict(lambda: ([], []))
        parts: list[bytes] = []
        pos = 0

        def add(records: list[tuple[int, int, bytes]]) -> None:
            nonlocal pos
            for channel, lt, r in records:
                others[channel][0].append(lt)
                others[channel][1].append(pos)
                parts.append(r)
                pos += len(r)

        add(self._extra_first)
        if n:
            body, index = tick_records(self._channels, values, self._written, pos)
            parts.append(body)
            pos += len(body)
        add(scene)
        add(self._extra_last)
        for channel, (times, offsets) in others.items():
            index[channel] = (np.array(times, dtype=np.int64), np.array(offsets, dtype=np.int64))
        if not index:
            return
        self._mcap.add_chunk(b"".join(parts), index)
        self._written += n
        self._extra_first.clear()
        self._extra_last.clear()

    def flush(self) -> None:
        """Write the buffered ticks as a chunk now and flush the file (to the OS, no fsync)."""
        self._check_open()
        with self._failing():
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
                   "final_state": {n: json_number(v) for n, v in zip(STATE_NAMES, fs)}}
        lt = int(round(t * 1e9))
        line = f"run {status} at t = {t:.6g} s" + (f": {reason}" if reason else "")
        self._extra_last.append(self._status_record(payload, lt))
        self._extra_last.append(self._record(self._ch_log, lt, log_line(lt, end_level(str(status)), line)))
        self._ended = True

    def close(self) -> None:
        """Write what is buffered, the summary and the footer, sync the file and rename it onto
        ``path``. Idempotent. If that fails, the temporary is removed and ``path`` untouched."""
        if self._closed:
            return
        with self._failing():
            if self._n_pending or self._extra_first or self._extra_last:
                self._write_chunk(self._n_pending)
            self._mcap.finish()
            os.fsync(self._file.fileno())
            self._file.close()
            self._closed = True
            self._target.__exit__(None, None, None)

    def abort(self) -> None:
        """Abandon the log: close and remove the temporary; ``path`` keeps what it held. Idempotent."""
        self._discard(None)

    def _discard(self, exc: BaseException | None) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError):
            self._file.close()
        # atomic_path removes the temporary when told of an exception; it re-raises none here.
        error = exc if exc is not None else RuntimeError("log abandoned")
        with contextlib.suppress(Exception):
            self._target.__exit__(type(error), error, error.__traceback__)

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"the log {self.path} is closed")

    def __enter__(self) -> "RunLogger":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:  # the run did not finish: nothing replaces path
            self.abort()


def write(
    run: Run,
    path: str | os.PathLike,
    *,
    chunk_ticks: int = DEFAULT_CHUNK_TICKS,
    compression_level: int = DEFAULT_COMPRESSION_LEVEL,
    scene_rate: float = DEFAULT_SCENE_RATE,
) -> Path:
    """Write ``run`` to the MCAP file ``path`` (overwritten); returns the path.

    Raises ``ValueError`` before creating anything if ``path`` cannot be written or the
    metadata is not JSON-serialisable (``TypeError``). Written whole: if writing fails part-way
    (``OSError``: a full disk...), the exception propagates, no temporary is left and ``path``
    keeps what it held. ``scene_rate``: frames per simulated second on ``/scene`` (0: none).
    """
    with RunLogger(path, internal_names=run.internal_names, metadata=run.metadata,
                   model_xml=run.model_xml, expected_samples=len(run), chunk_ticks=chunk_ticks,
                   compression_level=compression_level, measured=run.measured is not None,
                   scene_rate=scene_rate) as logger:
        if len(run):
            logger.append(run.time, run.state, run.reference, run.force_commanded,
                          run.force_applied, run.disturbance,
                          run.internals if run.internal_names else None, measured_state=run.measured)
        logger.end(status=run.status, reason=run.reason, end_time=run.end_time,
                   final_state=run.final_state)
    return logger.path

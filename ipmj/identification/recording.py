"""A rig's recording: time, cart position, pendulum angle and force, from a CSV or an ipmj log.

A CSV has a header row; its columns are ``t`` (s), ``x`` (m), ``theta`` (rad, ipmj's state
convention for the configuration) and ``force`` (N) unless mapped (``columns``: ours -> the
file's, ``{"t": "time", "force": "u"}``); ``degrees`` reads the angle in degrees. An ipmj log
(MCAP) gives its measured state (what the sensors saw) and the force applied. Bad data is
refused in one line (``ValueError``): missing columns, values that are not numbers or not
finite, time that does not increase evenly, too few samples.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np

__all__ = ["Recording", "COLUMNS", "MIN_SAMPLES", "read_recording", "parse_columns"]

#: The CSV's columns, in ipmj's names.
COLUMNS = ("t", "x", "theta", "force")
#: Fewest samples a recording may have.
MIN_SAMPLES = 2000


@dataclasses.dataclass(frozen=True)
class Recording:
    """Attributes: t (n,) s, evenly spaced; x (n,) m; theta (n,) rad; force (n,) N;
    configuration; source (the file); sha256 (of its bytes)."""

    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    force: np.ndarray
    configuration: str
    source: str
    sha256: str

    @property
    def period(self) -> float:
        return float((self.t[-1] - self.t[0]) / (len(self.t) - 1))


def parse_columns(text: str | None) -> dict[str, str]:
    """``t=time,x=cart,...`` as ours -> the file's; ``ValueError`` naming a bad entry."""
    if not text:
        return {}
    out = {}
    for item in text.split(","):
        ours, sep, theirs = item.partition("=")
        ours, theirs = ours.strip(), theirs.strip()
        if not sep or ours not in COLUMNS or not theirs:
            raise ValueError(f"--columns entries must be NAME=COLUMN with NAME one of {', '.join(COLUMNS)}; got {item!r}")
        out[ours] = theirs
    return out


def _check(rec: dict[str, np.ndarray], source: str) -> None:
    n = len(rec["t"])
    if n < MIN_SAMPLES:
        raise ValueError(f"{source}: {n} samples, too few: identification needs at least {MIN_SAMPLES}")
    for name, v in rec.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(f"{source}: {name} is not finite at sample {int(bad[0])} ({v[bad[0]]!r})")
    dt = np.diff(rec["t"])
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise ValueError(f"{source}: time does not increase at sample {k + 1} ({rec['t'][k]!r} then {rec['t'][k + 1]!r})")
    if np.max(np.abs(dt - dt.mean())) > 1e-3 * dt.mean() + 1e-9:
        raise ValueError(f"{source}: time is not evenly spaced (steps from {dt.min():.6g} to {dt.max():.6g} s); "
                         "resample the recording to one period")


def read_recording(path: str | Path, *, configuration: str, columns: dict[str, str] | None = None,
                   degrees: bool = False) -> Recording:
    """The recording in ``path``: an ipmj log (``.mcap``) or a CSV (module docstring)."""
    from ipmj.plant.parameters import check_configuration

    check_configuration(configuration)
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    digest = hashlib.sha256(data).hexdigest()
    if path.suffix.lower() == ".mcap":
        from ipmj.log.reader import read

        try:
            run = read(path)
        except Exception as exc:  # the log's own one-line errors
            raise ValueError(f"{path}: {exc}") from None
        logged = run.metadata.get("configuration") or run.metadata.get("plant", {}).get("configuration")
        if logged and logged != configuration:
            raise ValueError(f"{path} is a run of the {logged} cart, not {configuration}")
        s = run.measured_state
        rec = {"t": run.time, "x": s[:, 2], "theta": s[:, 0], "force": run.force_applied}
    else:
        rec = _read_csv(path, data, columns or {}, degrees)
    rec = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    _check(rec, str(path))
    return Recording(t=rec["t"], x=rec["x"], theta=rec["theta"], force=rec["force"], configuration=configuration,
                     source=str(path), sha256=digest)


def _read_csv(path: Path, data: bytes, columns: dict[str, str], degrees: bool) -> dict[str, np.ndarray]:
    names = {c: columns.get(c, c) for c in COLUMNS}
    try:
        reader = csv.reader(data.decode("utf-8-sig").splitlines())
        header = [h.strip() for h in next(reader)]
    except (UnicodeDecodeError, StopIteration):
        raise ValueError(f"{path}: not a CSV with a header row") from None
    missing = [f"{ours} (column {theirs!r})" for ours, theirs in names.items() if theirs not in header]
    if missing:
        raise ValueError(f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                         f"the header has {', '.join(header)} (map others with --columns)")
    index = {ours: header.index(theirs) for ours, theirs in names.items()}
    cols: dict[str, list[float]] = {c: [] for c in COLUMNS}
    for line, row in enumerate(reader, start=2):
        if not row:
            continue
        for c, i in index.items():
            try:
                cols[c].append(float(row[i]))
            except (IndexError, ValueError):
                shown = row[i] if i < len(row) else "nothing"
                raise ValueError(f"{path}: line {line}: {c} is not a number ({shown!r})") from None
    out = {c: np.array(v) for c, v in cols.items()}
    if degrees:
        out["theta"] = np.radians(out["theta"])
    return out

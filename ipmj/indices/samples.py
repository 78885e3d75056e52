"""Validation of sampled signals and the small sample conventions shared by the index modules.

``ipmj.indices.metrics`` (step, regulation and integral indices) and ``ipmj.indices.settling`` (the noise band
of a regulated signal) take a time vector ``t`` (N,) in s, finite and strictly increasing, and
signals (N,) in their own units; these functions check them and raise ``ValueError`` naming
the argument and the problem.
"""

from __future__ import annotations

import math
from typing import Union

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Reference", "as_signal", "as_time", "as_pair", "as_reference", "as_band", "as_finite", "start_index",
           "step_ends", "trapezoid", "settle_index"]

Reference = Union[float, ArrayLike]



def as_signal(x: ArrayLike, name: str) -> np.ndarray:
    """Return ``x`` as a finite, non-empty 1-D float array or raise ValueError."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(x).__name__}") from exc
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} must not be empty")
    bad = np.count_nonzero(~np.isfinite(a))
    if bad:
        raise ValueError(f"{name} must contain only finite values, found {bad} non-finite")
    return a


def as_time(t: ArrayLike) -> np.ndarray:
    a = as_signal(t, "t")
    dt = np.diff(a)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise ValueError(
            f"t must be strictly increasing, but t[{i}]={a[i]!r} >= t[{i + 1}]={a[i + 1]!r}"
        )
    return a


def as_pair(t: ArrayLike, y: ArrayLike, name: str = "y") -> tuple[np.ndarray, np.ndarray]:
    ta = as_time(t)
    ya = as_signal(y, name)
    if ta.size != ya.size:
        raise ValueError(f"t and {name} must have the same length, got {ta.size} and {ya.size}")
    return ta, ya


def as_reference(reference: Reference, n: int) -> np.ndarray:
    """Broadcast a scalar or (N,) reference to shape (N,)."""
    try:
        r = np.asarray(reference, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"reference must be a scalar or a numeric array, got {type(reference).__name__}"
        ) from exc
    if r.ndim == 0:
        r = np.full(n, float(r))
    elif r.shape != (n,):
        raise ValueError(
            f"reference must be a scalar or have the same length as t ({n}), got shape {r.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise ValueError("reference must contain only finite values")
    return r


def as_band(band: float) -> float:
    b = float(band)
    if not (0.0 < b < 1.0):
        raise ValueError(f"band must be in the open interval (0, 1), got {band!r}")
    return b


def as_finite(x: float, name: str) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return v


def start_index(t: np.ndarray, start: float | None, name: str) -> tuple[float, int]:
    """Time origin and index of the first sample at or after ``start``.

    ``start=None`` means ``t[0]``.  Samples before ``start`` are ignored by
    the caller; reported times are measured from ``start``.
    """
    if start is None:
        return float(t[0]), 0
    s = as_finite(start, name)
    if s > t[-1]:
        raise ValueError(f"{name} must not be after the last sample t[-1]={t[-1]!r}, got {s!r}")
    return s, int(np.searchsorted(t, s, side="left"))


def step_ends(
    y: np.ndarray, final_value: float | None, initial_value: float | None
) -> tuple[float, float, float]:
    """Initial value, final value and step size ``final - initial``."""
    y0 = float(y[0]) if initial_value is None else as_finite(initial_value, "initial_value")
    yf = float(y[-1]) if final_value is None else as_finite(final_value, "final_value")
    step = yf - y0
    if step == 0.0:
        raise ValueError(
            f"step size final_value - initial_value is zero ({yf!r} - {y0!r}); "
            "step indices are undefined, use the regulation_* functions"
        )
    return y0, yf, step


def trapezoid(t: np.ndarray, f: np.ndarray) -> float:
    # Written out rather than np.trapezoid/np.trapz, whose name differs across numpy versions.
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def settle_index(outside: np.ndarray) -> int:
    """Index of the first sample after the last one outside the band (0 if none)."""
    idx = np.flatnonzero(outside)
    return 0 if idx.size == 0 else int(idx[-1]) + 1

"""Settling of a noisy signal regulated to 0: a band that the noise cannot keep it out of.

The 2% band of ``ipmj.indices.metrics.regulation_settling_time`` is relative to the largest excursion
``M``. Under a random disturbance the signal never comes back to 0 but to a fluctuation of its
own (the pendulum angle under input noise wanders by about 1e-3 rad after a 0.1 rad
excursion): a 2% band of a small excursion lies inside that fluctuation, and the "settling
time" is then the last time the noise happened to touch the band, anywhere in the record.

Definition (docs/design.md, "Indices"), with ``t0`` the first sample considered:

- ``M = max |y|`` over the record, the largest excursion;
- ``sigma``: the noise level, the RMS of ``y`` about 0 over the final window (the last
  ``NOISE_WINDOW`` = 20% of the record), the fluctuation left once the response has settled;
- the band's half-width ``h = max(band * M, NOISE_MULTIPLE * sigma)``, ``NOISE_MULTIPLE = 5``:
  a Gaussian sample leaves ``+-5 sigma`` with probability 5.7e-7, about once in 30 minutes of
  white noise at 1 kHz, so the noise alone cannot keep a settled response out of the band
  (measured on the reproduction's angles: with 3 sigma the noise still decides the settling
  time in most seeds, with 5 sigma in none);
- the settling time is ``t[k* + 1] - t0``, ``k*`` the last sample with ``|y| >= h`` (the
  convention of ``ipmj.indices.metrics.settling_time``), 0 if there is none;
- not settled (``math.inf``) where the last sample is outside the band, or where the final
  window is not small against the largest excursion, ``NOISE_MULTIPLE * sigma > M / 2``: then
  the final window is not a noise floor after a transient but the response itself (a
  sustained or growing oscillation, a drift away from 0), or the record is noise throughout
  with no transient above it (pure noise), which has nothing that settles.

``ipmj.indices.evaluation`` uses this band for the pendulum angle of a run with a random disturbance
only; a noise-free record keeps the 2% band (its final window holds the transient's own tail,
not noise).

A noisy step (the tracked cart position or velocity under input noise) gets the same rule
about its final value (``noisy_step_band``): the band's half-width is the larger of 2% of the
step and ``NOISE_MULTIPLE`` times the RMS of the final window about the final value, and the
response is not settled where that noise term exceeds half the step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ipmj.indices.samples import as_band, as_pair, settle_index, start_index
from ipmj.settings import SETTLING_BAND

__all__ = ["NOISE_WINDOW", "NOISE_MULTIPLE", "noise_level", "fluctuation_level", "noise_band", "noisy_regulation_settling_time",
           "noisy_step_band"]

#: Fraction of the record at its end over which the noise level is measured.
NOISE_WINDOW = 0.2
#: Half-width of the noise band in noise levels (RMS of the final window).
NOISE_MULTIPLE = 5.0


def _window(window: float) -> float:
    w = float(window)
    if not (0.0 < w <= 1.0):
        raise ValueError(f"window must be in (0, 1], got {window!r}")
    return w


def noise_level(t: ArrayLike, y: ArrayLike, *, window: float = NOISE_WINDOW) -> float:
    """RMS of ``y`` about 0 over the last ``window`` of the record (units of ``y``).

    The window holds the samples with ``t >= t[-1] - window * (t[-1] - t[0])`` (the last
    sample always). Args: ``t`` (N,) s, strictly increasing; ``y`` (N,).
    """
    ta, ya = as_pair(t, y)
    w = _window(window)
    edge = ta[-1] - w * (ta[-1] - ta[0]) - 1e-9 * max(ta[-1] - ta[0], 1.0)
    tail = ya[ta >= edge]
    return float(np.sqrt(np.mean(tail * tail)))


def fluctuation_level(t: ArrayLike, y: ArrayLike, *, window: float = NOISE_WINDOW) -> float:
    """RMS of ``y`` about its own mean over the last ``window`` of the record (units of ``y``):
    the noise alone, without the offset a signal may keep (``noise_level`` counts that too)."""
    ta, ya = as_pair(t, y)
    w = _window(window)
    edge = ta[-1] - w * (ta[-1] - ta[0]) - 1e-9 * max(ta[-1] - ta[0], 1.0)
    tail = ya[ta >= edge]
    return float(np.sqrt(np.mean(np.square(tail - tail.mean()))))


def noise_band(
    t: ArrayLike, y: ArrayLike, *, band: float = SETTLING_BAND, window: float = NOISE_WINDOW,
    multiple: float = NOISE_MULTIPLE,
) -> float:
    """Half-width of the settling band of a noisy regulated signal (module docstring):
    ``max(band * max|y|, multiple * noise_level(t, y, window))``, in the units of ``y``."""
    ta, ya = as_pair(t, y)
    b = as_band(band)
    c = float(multiple)
    if not (math.isfinite(c) and c > 0):
        raise ValueError(f"multiple must be a positive number, got {multiple!r}")
    return max(b * float(np.max(np.abs(ya))), c * noise_level(ta, ya, window=window))


def noisy_regulation_settling_time(
    t: ArrayLike,
    y: ArrayLike,
    *,
    band: float = SETTLING_BAND,
    window: float = NOISE_WINDOW,
    multiple: float = NOISE_MULTIPLE,
    disturbance_start: float | None = None,
) -> float:
    """Settling time of a noisy signal regulated to 0, in s from ``t0`` (module docstring).

    Args:
        t: (N,) time in s, strictly increasing.
        y: (N,) signal (e.g. the pendulum angle, rad).
        band: relative band of the largest excursion, in (0, 1).
        window: fraction of the record at its end that measures the noise, in (0, 1].
        multiple: half-width of the noise band, in noise levels (> 0).
        disturbance_start: time of the kick, s; earlier samples are ignored and the result
            is measured from it. Default ``t[0]``.

    Returns:
        Seconds from ``t0``; 0.0 if ``y`` is identically 0; ``math.inf`` if not settled (the
        last sample outside the band, or ``multiple * noise level > max|y| / 2``).
    """
    ta, ya = as_pair(t, y)
    t0, k0 = start_index(ta, disturbance_start, "disturbance_start")
    ta, ya = ta[k0:], ya[k0:]
    m = float(np.max(np.abs(ya)))
    if m == 0.0:
        return float(ta[0] - t0)
    floor = float(multiple) * noise_level(ta, ya, window=window)
    if floor > 0.5 * m:
        return math.inf
    h = noise_band(ta, ya, band=band, window=window, multiple=multiple)
    k = settle_index(np.abs(ya) >= h)
    return math.inf if k >= ta.size else float(ta[k] - t0)


def noisy_step_band(
    t: ArrayLike, y: ArrayLike, *, step: float, final_value: float, band: float = SETTLING_BAND,
    window: float = NOISE_WINDOW, multiple: float = NOISE_MULTIPLE,
) -> float:
    """Relative settling band of a noisy step response (module docstring), as a fraction of
    ``|step|`` (what ``ipmj.indices.metrics.settling_time``'s ``band`` takes):
    ``max(band, multiple * noise / |step|)`` with ``noise`` the RMS of ``y - final_value`` over
    the last ``window`` of the record; ``math.inf`` where ``multiple * noise > |step| / 2`` (no
    settled response: the final window is the response itself, not a noise floor).

    Args: ``t`` (N,) s, strictly increasing; ``y`` (N,); ``step`` the step's size (final
    reference minus initial value, units of ``y``, nonzero); ``final_value`` units of ``y``.
    """
    ta, ya = as_pair(t, y)
    b = as_band(band)
    c = float(multiple)
    if not (math.isfinite(c) and c > 0):
        raise ValueError(f"multiple must be a positive number, got {multiple!r}")
    size = abs(float(step))
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"step must be a nonzero finite number, got {step!r}")
    noise = noise_level(ta, ya - float(final_value), window=window)
    if c * noise > size / 2:
        return math.inf
    return max(b, c * noise / size)

"""Performance indices of sampled responses, as pure functions of numpy arrays.

Every function takes a time vector ``t`` of shape ``(N,)`` in seconds
(finite, strictly increasing) and a signal of shape ``(N,)`` in the signal's
own units (m for the cart position, rad for the pendulum angle, N for the
force).  A reference is either a scalar or an array of shape ``(N,)``.

Step-response indices follow ``control.step_info`` (python-control 0.10.2)
sample for sample when the response starts at 0 and ``t[0] == 0``; the
generalisation to a non-zero initial value replaces "relative to the final
value" by "relative to the step size ``final - initial``".  Where
``step_info`` returns NaN for a response that has not settled, these
functions return ``math.inf`` (see each docstring).

Regulation indices (for a signal that starts at 0, is kicked and must return
to 0, like the pendulum angle) use the largest excursion as the scale,
because a band relative to a final value of 0 is meaningless; under a
random disturbance the band is widened to one the noise cannot keep the
signal out of (``ipmj.indices.settling``).  These are a documented choice of this
project, not a standard.  The input checks live in ``ipmj.indices.samples``.

Invalid input (empty, non-1-D, mismatched lengths, non-finite values,
non-increasing time, band outside (0, 1), zero step size) raises
``ValueError`` naming the argument and the problem.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from ipmj.indices.settling import noisy_regulation_settling_time
from ipmj.settings import SETTLING_BAND
from ipmj.indices.samples import (  # the shared checks, under this module's own short names
    Reference, as_band as _band, as_finite as _scalar, as_pair as _pair, as_reference as _reference,
    as_signal as _signal, settle_index as _settle_index, start_index as _from, step_ends as _step_ends,
    trapezoid as _trapz,
)

__all__ = [
    "RegulationIndices",
    "StepIndices",
    "control_effort",
    "iae",
    "ise",
    "itae",
    "overshoot",
    "peak",
    "peak_force",
    "peak_time",
    "regulation_info",
    "regulation_overshoot",
    "regulation_settling_time",
    "rise_time",
    "settling_time",
    "steady_state_error",
    "step_info",
    "swingup_time",
]

# --------------------------------------------------------------------------
# Step-response indices (python-control step_info conventions)
# --------------------------------------------------------------------------

def settling_time(
    t: ArrayLike,
    y: ArrayLike,
    *,
    final_value: float | None = None,
    initial_value: float | None = None,
    band: float = SETTLING_BAND,
    reference_start: float | None = None,
) -> float:
    """Settling time of a step response, in s.

    Definition (``control.step_info``'s ``SettlingTime`` with
    ``SettlingTimeThreshold=band``): a sample ``k`` is *outside* the band when
    ``|y[k] - final| >= band * |final - initial|``; the settling time is
    ``t[k* + 1] - t0`` where ``k*`` is the last outside sample, or
    ``t[first] - t0`` if no sample is outside.

    Args:
        t: (N,) time in s, strictly increasing.
        y: (N,) response.
        final_value: steady-state value; default ``y[-1]`` (as step_info for data).
        initial_value: value before the step; default the first considered sample.
        band: relative half-width of the band, in (0, 1); 0.02 is the 2 % band.
        reference_start: time of the step in s; samples before it are ignored
            and the result is measured from it.  Default ``t[0]``.

    Returns:
        Seconds from ``t0`` (``reference_start`` or ``t[0]``).  ``math.inf``
        if the last sample is outside the band (not settled within the record;
        step_info returns NaN there).
    """
    ta, ya = _pair(t, y)
    b = _band(band)
    t0, k0 = _from(ta, reference_start, "reference_start")
    ta, ya = ta[k0:], ya[k0:]
    _, yf, step = _step_ends(ya, final_value, initial_value)
    k = _settle_index(np.abs(ya - yf) >= b * abs(step))
    return math.inf if k >= ta.size else float(ta[k] - t0)


def overshoot(
    t: ArrayLike,
    y: ArrayLike,
    *,
    final_value: float | None = None,
    initial_value: float | None = None,
    reference_start: float | None = None,
) -> float:
    """Percent overshoot of a step response.

    Definition (step_info's ``Overshoot``, generalised to a non-zero initial
    value): ``100 * max_k(sign(step) * (y[k] - final)) / |step|`` with
    ``step = final - initial``, or 0 if the response never passes the final
    value.  Arguments as in `settling_time`; ``t`` is only validated.
    """
    ta, ya = _pair(t, y)
    _, k0 = _from(ta, reference_start, "reference_start")
    ya = ya[k0:]
    _, yf, step = _step_ends(ya, final_value, initial_value)
    excess = float(np.max(math.copysign(1.0, step) * (ya - yf)))
    return 100.0 * excess / abs(step) if excess > 0 else 0.0


def rise_time(
    t: ArrayLike,
    y: ArrayLike,
    *,
    final_value: float | None = None,
    initial_value: float | None = None,
    limits: tuple[float, float] = (0.1, 0.9),
    reference_start: float | None = None,
) -> float:
    """Rise time of a step response, in s.

    Definition (step_info's ``RiseTime`` with ``RiseTimeLimits=limits``):
    ``t[k_hi] - t[k_lo]`` where ``k_x`` is the first sample with
    ``sign(step) * (y[k] - initial - x * step) >= 0``.  ``math.inf`` if the
    upper limit is never reached (step_info raises IndexError there).
    Other arguments as in `settling_time`.
    """
    ta, ya = _pair(t, y)
    lo, hi = (float(v) for v in limits)
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(f"limits must satisfy 0 <= lower < upper <= 1, got {limits!r}")
    _, k0 = _from(ta, reference_start, "reference_start")
    ta, ya = ta[k0:], ya[k0:]
    y0, _, step = _step_ends(ya, final_value, initial_value)
    s = math.copysign(1.0, step)
    above_lo = np.flatnonzero(s * (ya - (y0 + lo * step)) >= 0)
    above_hi = np.flatnonzero(s * (ya - (y0 + hi * step)) >= 0)
    if above_hi.size == 0:
        return math.inf
    return float(ta[above_hi[0]] - ta[above_lo[0]])


def peak(y: ArrayLike) -> float:
    """Peak value ``max |y|`` (step_info's ``Peak``), in the units of ``y``."""
    return float(np.max(np.abs(_signal(y, "y"))))


def peak_time(t: ArrayLike, y: ArrayLike, *, reference_start: float | None = None) -> float:
    """Time of the first sample where ``|y|`` is largest, in s from ``t0``.

    step_info's ``PeakTime`` is ``t[argmax |y|]``; here it is measured from
    ``t0 = reference_start`` (default ``t[0]``), so both agree when
    ``t[0] == 0``.  Samples before ``reference_start`` are ignored.
    """
    ta, ya = _pair(t, y)
    t0, k0 = _from(ta, reference_start, "reference_start")
    return float(ta[k0 + int(np.argmax(np.abs(ya[k0:])))] - t0)


def steady_state_error(
    t: ArrayLike,
    y: ArrayLike,
    reference: Reference,
    *,
    window: float = 0.05,
    window_s: float | None = None,
) -> float:
    """Steady-state error ``mean(reference - y)`` over a final window.

    The window holds the samples with ``t >= t[-1] - W`` where
    ``W = window * (t[-1] - t[0])`` (default: the last 5 % of the record) or
    ``W = window_s`` seconds if given; the last sample is always included.
    Averaging over a window rather than taking ``y[-1]`` rejects residual
    oscillation and sensor noise.

    Args:
        t: (N,) time in s.
        y: (N,) response.
        reference: scalar or (N,), in the units of ``y``.
        window: fraction of the record duration, in (0, 1].
        window_s: window length in s (> 0), overrides ``window``.

    Returns:
        Error in the units of ``y``; positive when ``y`` is below the reference.
    """
    ta, ya = _pair(t, y)
    r = _reference(reference, ta.size)
    if window_s is None:
        w = float(window)
        if not (0.0 < w <= 1.0):
            raise ValueError(f"window must be in (0, 1], got {window!r}")
        width = w * (ta[-1] - ta[0])
    else:
        width = _scalar(window_s, "window_s")
        if width <= 0:
            raise ValueError(f"window_s must be positive, got {window_s!r}")
    # Small tolerance so a sample lying exactly on the window edge is kept despite rounding.
    edge = ta[-1] - width - 1e-9 * max(ta[-1] - ta[0], 1.0)
    sel = ta >= edge
    return float(np.mean(r[sel] - ya[sel]))


# --------------------------------------------------------------------------
# Integral indices
# --------------------------------------------------------------------------

def iae(t: ArrayLike, y: ArrayLike, reference: Reference) -> float:
    """Integral of absolute error ``∫|r - y| dt`` (trapezoidal over ``t``), units of y·s."""
    ta, ya = _pair(t, y)
    return _trapz(ta, np.abs(_reference(reference, ta.size) - ya))


def ise(t: ArrayLike, y: ArrayLike, reference: Reference) -> float:
    """Integral of squared error ``∫(r - y)² dt`` (trapezoidal over ``t``), units of y²·s."""
    ta, ya = _pair(t, y)
    return _trapz(ta, (_reference(reference, ta.size) - ya) ** 2)


def itae(t: ArrayLike, y: ArrayLike, reference: Reference, *, t0: float | None = None) -> float:
    """Integral of time-weighted absolute error ``∫(t - t0)|r - y| dt``, units of y·s².

    Trapezoidal over ``t``; ``t0`` defaults to ``t[0]``.
    """
    ta, ya = _pair(t, y)
    origin = float(ta[0]) if t0 is None else _scalar(t0, "t0")
    return _trapz(ta, (ta - origin) * np.abs(_reference(reference, ta.size) - ya))


def control_effort(t: ArrayLike, u: ArrayLike) -> float:
    """Control effort ``∫u² dt`` (trapezoidal over ``t``), in N²·s for a force ``u`` in N."""
    ta, ua = _pair(t, u, "u")
    return _trapz(ta, ua**2)


def peak_force(u: ArrayLike) -> float:
    """Peak actuator command ``max |u|``, in the units of ``u`` (N)."""
    return float(np.max(np.abs(_signal(u, "u"))))


# --------------------------------------------------------------------------
# Regulation indices (signal regulated to 0) -- a documented project choice
# --------------------------------------------------------------------------

def regulation_settling_time(
    t: ArrayLike,
    y: ArrayLike,
    *,
    band: float = SETTLING_BAND,
    disturbance_start: float | None = None,
) -> float:
    """Settling time of a signal regulated to 0, in s.

    Definition: with ``M = max_k |y[k]|`` (the largest excursion), a sample is
    outside the band when ``|y[k]| >= band * M``; the settling time is
    ``t[k* + 1] - t0`` with ``k*`` the last outside sample (same sample
    convention as `settling_time`).  The band is relative to the largest
    excursion because a band relative to the final value 0 is empty.

    Args:
        t: (N,) time in s.
        y: (N,) signal (e.g. pendulum angle in rad).
        band: relative band, in (0, 1).
        disturbance_start: time of the kick in s; earlier samples are ignored
            and the result is measured from it.  Default ``t[0]``.

    Returns:
        Seconds from ``t0``; 0.0 if ``y`` is identically 0 (never left 0);
        ``math.inf`` if the last sample is outside the band.
    """
    ta, ya = _pair(t, y)
    b = _band(band)
    t0, k0 = _from(ta, disturbance_start, "disturbance_start")
    ta, ya = ta[k0:], ya[k0:]
    m = float(np.max(np.abs(ya)))
    if m == 0.0:
        return float(ta[0] - t0)
    k = _settle_index(np.abs(ya) >= b * m)
    return math.inf if k >= ta.size else float(ta[k] - t0)


def regulation_overshoot(
    t: ArrayLike, y: ArrayLike, *, disturbance_start: float | None = None
) -> float:
    """Percent overshoot of a signal regulated to 0.

    Definition: let ``p`` be the first sample of the largest excursion,
    ``p = argmax_k |y[k]|``.  The overshoot is the largest swing to the
    opposite side of 0 after it, as a percent of it:
    ``100 * max(0, max_{k >= p}(-sign(y[p]) * y[k])) / |y[p]|``.
    For ``y = A e^{-ζωt} sin(ω_d t)`` this is ``100 e^{-ζπ/√(1-ζ²)}``, the
    classical percent overshoot.  0.0 if ``y`` is identically 0 or never
    crosses 0 after the peak.  ``t`` is validated and used only with
    ``disturbance_start`` (earlier samples are ignored).
    """
    ta, ya = _pair(t, y)
    _, k0 = _from(ta, disturbance_start, "disturbance_start")
    ya = ya[k0:]
    p = int(np.argmax(np.abs(ya)))
    yp = float(ya[p])
    if yp == 0.0:
        return 0.0
    swing = float(np.max(-math.copysign(1.0, yp) * ya[p:]))
    return 100.0 * swing / abs(yp) if swing > 0 else 0.0


# --------------------------------------------------------------------------
# Bundles
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class StepIndices:
    """Step-response indices; times in s, values in the units of y."""

    settling_time: float
    overshoot_pct: float
    steady_state_error: float
    rise_time: float
    peak: float
    peak_time: float
    iae: float
    ise: float
    itae: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class RegulationIndices:
    """Regulation-to-zero indices; times in s, values in the units of y."""

    settling_time: float
    overshoot_pct: float
    peak: float
    peak_time: float
    iae: float
    ise: float
    itae: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def step_info(
    t: ArrayLike,
    y: ArrayLike,
    *,
    reference: Reference,
    band: float = SETTLING_BAND,
    final_value: float | None = None,
    initial_value: float | None = None,
    reference_start: float | None = None,
    window: float = 0.05,
    window_s: float | None = None,
) -> StepIndices:
    """All step-response indices of ``y`` tracking ``reference``.

    Samples before ``reference_start`` (default ``t[0]``) are dropped first;
    all times and the ITAE weight are measured from it.  ``settling_time``,
    ``overshoot_pct``, ``rise_time`` use ``final_value`` (default the last
    sample, as ``control.step_info``); ``steady_state_error`` and the
    integrals use ``reference`` (scalar or (N,)).  See the single functions
    for the definitions.
    """
    ta, ya = _pair(t, y)
    r = _reference(reference, ta.size)
    t0, k0 = _from(ta, reference_start, "reference_start")
    ta, ya, r = ta[k0:], ya[k0:], r[k0:]
    ends = dict(final_value=final_value, initial_value=initial_value)
    return StepIndices(
        settling_time=settling_time(ta, ya, band=band, reference_start=t0, **ends),
        overshoot_pct=overshoot(ta, ya, **ends),
        steady_state_error=steady_state_error(ta, ya, r, window=window, window_s=window_s),
        rise_time=rise_time(ta, ya, **ends),
        peak=peak(ya),
        peak_time=peak_time(ta, ya, reference_start=t0),
        iae=iae(ta, ya, r),
        ise=ise(ta, ya, r),
        itae=itae(ta, ya, r, t0=t0),
    )


def regulation_info(
    t: ArrayLike,
    y: ArrayLike,
    *,
    band: float = SETTLING_BAND,
    disturbance_start: float | None = None,
    noisy: bool = False,
) -> RegulationIndices:
    """All regulation indices of ``y`` regulated to 0 (error ``e = -y``).

    Samples before ``disturbance_start`` (default ``t[0]``) are dropped;
    times and the ITAE weight are measured from it.  ``peak`` is ``max |y|``
    and ``peak_time`` its first time.  ``noisy``: the settling time uses
    the noise band of ``ipmj.indices.settling`` (a band the noise cannot keep the
    signal out of) instead of ``band`` alone.
    """
    ta, ya = _pair(t, y)
    t0, k0 = _from(ta, disturbance_start, "disturbance_start")
    ta, ya = ta[k0:], ya[k0:]
    settle = noisy_regulation_settling_time if noisy else regulation_settling_time
    return RegulationIndices(
        settling_time=settle(ta, ya, band=band, disturbance_start=t0),
        overshoot_pct=regulation_overshoot(ta, ya),
        peak=peak(ya),
        peak_time=peak_time(ta, ya, reference_start=t0),
        iae=iae(ta, ya, 0.0),
        ise=ise(ta, ya, 0.0),
        itae=itae(ta, ya, 0.0, t0=t0),
    )


# --------------------------------------------------------------------------
# Swing-up (ipmj.problem.tasks.SWINGUP) -- a documented project choice
# --------------------------------------------------------------------------

def swingup_time(
    t: ArrayLike,
    theta: ArrayLike,
    x: ArrayLike,
    *,
    angle_band: float,
    cart_band: float,
    reference: float = 0.0,
) -> float:
    """Swing-up time, in s from ``t[0]``: when the pendulum is in its upright band and the cart
    in its band about ``reference``, both to the end of the record.

    Definition: a sample is *outside* when ``|theta[k]| >= angle_band`` or ``|x[k] -
    reference| >= cart_band``; the swing-up time is ``t[k* + 1] - t[0]`` with ``k*`` the last
    outside sample (the convention of `settling_time`), 0.0 if none is outside, ``math.inf``
    if the last sample is outside (not swung up within the record).

    Args:
        t: (N,) time in s.
        theta: (N,) upright pendulum angle, rad, wrapped to (-pi, pi] (as a run records it).
        x: (N,) cart position, m.
        angle_band: half-width of the upright band, rad, > 0.
        cart_band: half-width of the cart's band, m, > 0.
        reference: where the cart ends, m.
    """
    ta, th = _pair(t, theta, "theta")
    _, xa = _pair(t, x, "x")
    a_band, c_band = (_scalar(v, n) for n, v in (("angle_band", angle_band), ("cart_band", cart_band)))
    for name, v in (("angle_band", a_band), ("cart_band", c_band)):
        if not v > 0:
            raise ValueError(f"{name} must be positive, got {v!r}")
    r = _scalar(reference, "reference")
    k = _settle_index((np.abs(th) >= a_band) | (np.abs(xa - r) >= c_band))
    return math.inf if k >= ta.size else float(ta[k] - ta[0])

"""Identify the rig model (``ipmj.identification.model``) from a recording.

1. **Equation error** (``equation_error``): derivatives of the measured ``x`` and ``q`` by a
   Savitzky-Golay differentiator (SciPy; a cubic over ``SMOOTHING`` s), then the two equations
   of motion, linear in ``p = [M + m, m l, b, f, m l^2, c]``, solved by least squares with the
   measurement delay (whole samples, ``MAX_DELAY``) that fits best. Where the regressor cannot
   separate the parameters (its scaled columns nearly dependent) the data is refused, naming
   which ones and why.
2. **Output error** (``output_error``): the model simulated from the recording's first sample
   under its force, the simulation's ``x`` and ``q`` against the measured ones on the first
   ``1 - HELD_BACK`` of the record, minimised through the model by
   ``scipy.optimize.least_squares`` from the first estimate. 95% intervals from its Jacobian,
   the residual variance corrected for the residuals' correlation (an AR(1) effective number
   of samples: residuals of a model fit are far from independent). The fit's normalised RMS
   error (RMS of the error over the measured signal's standard deviation) on the held-back
   part, simulated on from the start, says how well it predicts data it has not seen.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import scipy.optimize
import scipy.signal
import scipy.stats

from ipmj.identification.model import COULOMB_SPEED, PARAMETERS, simulate
from ipmj.identification.recording import Recording
from ipmj.plant.equations import regressors

__all__ = ["SMOOTHING", "MAX_DELAY", "HELD_BACK", "RATES", "POOR_FIT", "IdentificationError", "Identified",
           "equation_error", "hinge_angle", "rest_state", "output_error", "identify", "fit_problems"]

#: Window of the Savitzky-Golay differentiator, s.
SMOOTHING = 0.05
#: Largest measurement delay tried, samples.
MAX_DELAY = 5
#: Fraction of the record held back from the fit, at its end.
HELD_BACK = 0.3
#: The recording's first seconds, at rest: its starting state.
REST = 0.05
#: Length of the blocks of the intervals' batch means, s.
BLOCK = 1.0
#: Below this reciprocal condition of the scaled regressor, its columns are dependent.
CONDITION = 1e-6
#: A parameter group whose column is below this fraction of the largest carries nothing.
EXCITATION = 1e-3
#: The recording rates identified, Hz: the plant is stepped at the recording's period.
RATES = (100.0, 2000.0)
#: Above this normalised RMS error on the held-back part (x or theta), the model does not
#: predict the rig: no plant file is written unless asked for (``ipmj identify --write-anyway``).
POOR_FIT = 0.1


class IdentificationError(ValueError):
    """The data cannot give the parameters (one line: which ones, and why)."""


@dataclasses.dataclass(frozen=True)
class Identified:
    """Attributes: values (by ``PARAMETERS`` name), intervals (name -> (low, high), 95%),
    first (the equation-error estimate), delay (samples), fit (NRMSE of ``x`` and ``theta`` on
    the fitted and the held-back parts), fixed (names held at a given value)."""

    values: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    first: dict[str, float]
    delay: int
    fit: dict[str, Any]
    fixed: tuple[str, ...]


def _derivatives(y: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    window = max(5, int(round(SMOOTHING / dt)) | 1)
    smooth = scipy.signal.savgol_filter(y, window, 3, deriv=0)
    return smooth, scipy.signal.savgol_filter(y, window, 3, deriv=1, delta=dt), \
        scipy.signal.savgol_filter(y, window, 3, deriv=2, delta=dt)


def hinge_angle(rec: Recording) -> np.ndarray:
    """The hinge angle of the model, rad (n,): the recording's theta, plus pi when hanging."""
    return rec.theta + (math.pi if rec.configuration == "hanging" else 0.0)


def equation_error(rec: Recording, *, g: float = 9.8, fixed: dict[str, float] | None = None) -> tuple[dict[str, float], int]:
    """The first estimate (by name) and the delay (samples) that fits best (module docstring)."""
    fixed = dict(fixed or {})
    dt = rec.period
    q, qd, qdd = _derivatives(hinge_angle(rec), dt)
    x, xd, xdd = _derivatives(rec.x, dt)
    _check_excitation(rec, xd, qd)
    best = None
    edge = max(5, int(round(SMOOTHING / dt)))
    for d in range(MAX_DELAY + 1):
        # The measurement lags the force by d samples: force k moved the state measured at k + d.
        sl = slice(edge + d, len(q) - edge)
        f = rec.force[edge:len(q) - edge - d]
        # The equations' own regressors (ipmj.plant.equations.regressors), m g l tied to m l g.
        rows1, rows2 = (np.column_stack([row["total_mass"], row["first_moment"] + g * row["gravity_moment"],
                                         row["cart_damping"], row["cart_friction"], row["hinge_inertia"],
                                         row["pivot_damping"]])
                        for row in regressors(np.sin(q[sl]), np.cos(q[sl]), qd[sl], xd[sl], xdd[sl], qdd[sl],
                                              np.tanh(xd[sl] / COULOMB_SPEED)))
        # Weigh the second equation (torques, N m) like the first (forces, N): by a length.
        w = float(np.std(rows1[:, 0]) / max(np.std(rows2[:, 1]), 1e-12))
        a = np.vstack([rows1, w * rows2])
        rhs = np.concatenate([f, np.zeros(len(f))])
        p, residual = _solve(a, rhs, fixed)
        if best is None or residual < best[1]:
            best = (p, residual, d)
    p, _, delay = best
    total, ml, b, fc, ml2, cp = p
    l = ml2 / ml if ml > 0 else float("nan")
    m = ml / l if l > 0 else float("nan")
    first = {"M": total - m, "m": m, "l": l, "cart_damping": b, "pivot_damping": cp, "cart_coulomb": fc}
    for name, v in fixed.items():
        first[name] = v
    bad = [n for n in ("M", "m", "l") if not (first[n] > 0 and math.isfinite(first[n]))]
    if bad:
        raise IdentificationError(f"the data does not separate {', '.join(bad)}: the equation-error estimate "
                                  f"is not positive ({', '.join(f'{n}={first[n]:.3g}' for n in bad)})")
    return first, delay


def _solve(a: np.ndarray, rhs: np.ndarray, fixed: dict[str, float]) -> tuple[np.ndarray, float]:
    """Least squares for ``p = [M+m, ml, b, f, ml^2, c]``, with the fixed ones' groups known where
    they are parameters themselves (damping, friction); masses and length fix through ``output_error``."""
    known = {"cart_damping": 2, "cart_coulomb": 3, "pivot_damping": 5}
    free = [i for i in range(6) if i not in {known[n] for n in fixed if n in known}]
    rhs = rhs - sum(a[:, known[n]] * v for n, v in fixed.items() if n in known)
    scale = np.linalg.norm(a[:, free], axis=0)
    _check_regressors(a[:, free], scale, [GROUPS[i] for i in free])
    scale[scale == 0] = 1.0
    sol, *_ = np.linalg.lstsq(a[:, free] / scale, rhs, rcond=None)
    p = np.zeros(6)
    p[free] = sol / scale
    for n, v in fixed.items():
        if n in known:
            p[known[n]] = v
    return p, float(np.sum((a @ p - rhs) ** 2))


#: The equation error's parameter groups, in its columns' order (``_solve``).
GROUPS = ("M + m", "m l", "cart_damping", "cart_coulomb", "m l^2", "pivot_damping")


def _check_regressors(a: np.ndarray, norms: np.ndarray, groups: list[str]) -> None:
    """Refuse a regressor that cannot separate its groups (module docstring): a column below
    ``EXCITATION`` of the largest carries nothing; scaled columns whose reciprocal condition is
    below ``CONDITION`` are nearly dependent (the groups of the weakest direction named)."""
    weak = [g for g, n in zip(groups, norms) if not n >= EXCITATION * float(np.max(norms))]
    if weak:
        raise IdentificationError(f"the data cannot separate {', '.join(weak)}: its regressor carries almost nothing "
                                  "(excite the motion it multiplies)")
    _, s, vt = np.linalg.svd(a / norms, full_matrices=False)
    if not s[-1] >= CONDITION * s[0]:
        direction = np.abs(vt[-1])
        named = [g for g, w in zip(groups, direction) if w >= 0.3 * float(np.max(direction))]
        raise IdentificationError(f"the data cannot separate {', '.join(named)}: their regressors are nearly "
                                  f"dependent (reciprocal condition {s[-1] / s[0]:.1e}); excite more varied motion")


def _check_excitation(rec: Recording, xd: np.ndarray, qd: np.ndarray) -> None:
    """Refuse data that cannot separate the parameters, saying which and why."""
    moved_x = float(np.std(xd))
    moved_q = float(np.std(qd))
    if moved_q < 1e-3 and moved_x < 1e-3:
        raise IdentificationError("the data cannot separate any parameter: neither the cart nor the pendulum "
                                  "moved (too little excitation)")
    if moved_q < 1e-3:
        raise IdentificationError("the data cannot separate m and l (nor pivot_damping): the pendulum never moved")
    if moved_x < 1e-3:
        raise IdentificationError("the data cannot separate M, cart_damping and cart_coulomb: the cart never moved")
    if float(np.std(rec.force)) < 1e-6:
        raise IdentificationError("the data cannot separate the masses: the force never changed (no excitation)")


def _residuals(values: np.ndarray, rec: Recording, delay: int, end: int, g: float, sx: float, sq: float,
               coulomb_speed: float = COULOMB_SPEED):
    sim = simulate(values, rec.force[:end], rest_state(rec), g=g, dt=rec.period, coulomb_speed=coulomb_speed)
    q_meas, x_meas = hinge_angle(rec), rec.x
    n = end - delay
    return np.concatenate([(sim[:n, 2] - x_meas[delay:delay + n]) / sx, (sim[:n, 0] - q_meas[delay:delay + n]) / sq])


def rest_state(rec: Recording) -> np.ndarray:
    """The state at the first sample, ``[q, q_dot, x, x_dot]``: at rest (a recording starts with
    the rig at rest: ``ipmj excite`` fades its force in), where the first ``REST`` s sit."""
    n = max(1, int(round(REST / rec.period)))
    return np.array([float(np.median(hinge_angle(rec)[:n])), 0.0, float(np.median(rec.x[:n])), 0.0])


def output_error(rec: Recording, first: dict[str, float], delay: int, *, g: float = 9.8,
                 fixed: dict[str, float] | None = None) -> Identified:
    """Refine ``first`` by the simulation error (module docstring)."""
    fixed = dict(fixed or {})
    free = [n for n in PARAMETERS if n not in fixed]
    end = int(round(len(rec.t) * (1 - HELD_BACK)))
    sx, sq = float(np.std(rec.x[:end])), float(np.std(hinge_angle(rec)[:end]))
    x0 = np.array([max(first[n], 1e-9 if n in ("M", "m", "l") else 0.0) for n in free])
    scale = np.maximum(np.abs(x0), 1e-3)

    k = len(free)

    def full(z):
        v = dict(fixed)
        v.update(zip(free, z[:k] * scale))
        return np.array([v[n] for n in PARAMETERS])

    def res(z):
        return _residuals(full(z), rec, delay, end, g, sx, sq)

    lower = np.array([1e-6 if n in ("M", "m", "l") else 0.0 for n in free]) / scale
    fit = scipy.optimize.least_squares(res, x0 / scale, bounds=(lower, np.inf), x_scale="jac", method="trf")
    values = dict(zip(PARAMETERS, full(fit.x)))
    r = fit.fun
    try:
        intervals_z, blocks = _batch_means_intervals(fit.jac, r, end - delay, len(fit.x), rec.period)
    except np.linalg.LinAlgError:
        raise IdentificationError(f"the data cannot separate {', '.join(free)}: the fit's Jacobian is singular") from None
    half_width = intervals_z[:k] * scale
    intervals = _at_bounds({nm: (values[nm] - h, values[nm] + h) for nm, h in zip(free, half_width)})
    for nm, v in fixed.items():
        intervals[nm] = (v, v)
    whole = simulate(full(fit.x), rec.force, rest_state(rec), g=g, dt=rec.period)
    m_all = len(rec.t) - delay

    def nrmse(sim, meas, part):
        e, y = sim[part] - meas[part], meas[part]
        return float(np.sqrt(np.mean(e ** 2)) / max(np.std(y), 1e-12))

    fitted, held = slice(0, end - delay), slice(end - delay, m_all)
    fitq = {"x": [nrmse(whole[:m_all, 2], rec.x[delay:], part) for part in (fitted, held)],
            "theta": [nrmse(whole[:m_all, 0], hinge_angle(rec)[delay:], part) for part in (fitted, held)]}
    return Identified(values=values, intervals=intervals, first=dict(first), delay=delay,
                      fit={"nrmse_fitted": {k_: v[0] for k_, v in fitq.items()},
                           "nrmse_held_back": {k_: v[1] for k_, v in fitq.items()},
                           "held_back": HELD_BACK, "samples": len(rec.t),
                           "interval_blocks": blocks, "cost": float(fit.cost), "nfev": int(fit.nfev)},
                      fixed=tuple(fixed))


#: The parameters that cannot be negative, whose least value 0 is an answer (no such friction).
NONNEGATIVE = ("cart_damping", "pivot_damping", "cart_coulomb")


def _at_bounds(intervals: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """The intervals with a friction's lower end at 0 where it would fall below: one-sided,
    ``[0, high]`` (a rig without that friction is identified, its level 0 or near it)."""
    return {n: (max(lo, 0.0), hi) if n in NONNEGATIVE else (lo, hi) for n, (lo, hi) in intervals.items()}


def _check_rate(rec: Recording) -> None:
    """Refuse a recording outside ``RATES``, naming its rate."""
    rate = 1.0 / rec.period
    if not RATES[0] * (1 - 1e-6) <= rate <= RATES[1] * (1 + 1e-6):
        raise IdentificationError(f"the recording's rate is {rate:.4g} Hz: ipmj identifies recordings from "
                                  f"{RATES[0]:g} Hz to {RATES[1]:g} Hz")


def fit_problems(found: Identified) -> list[str]:
    """Why the plant file should not be written (empty: none): the refinement's solver did not
    converge, or the model predicts the held-back part poorly (``POOR_FIT``)."""
    fit = found.fit
    out = [] if fit.get("converged", True) else [f"the fit on the MuJoCo plant did not converge ({fit.get('solver')})"]
    poor = {k: v for k, v in fit["nrmse_held_back"].items() if not v <= POOR_FIT}
    if poor:
        out.append("the model does not predict the held-back part: normalised RMS error "
                   + ", ".join(f"{k} {v:.3g}" for k, v in poor.items()) + f" (above {POOR_FIT:g})")
    return out


def _batch_means_intervals(jac: np.ndarray, r: np.ndarray, n: int, k: int, dt: float) -> tuple[np.ndarray, int]:
    """95% half-widths of the fitted (scaled) parameters: the sandwich covariance
    ``(J'J)^-1 S (J'J)^-1`` with ``S`` from batch means of the score ``J_t r_t`` over blocks of
    ``BLOCK`` s (the residuals of a model fit are correlated over seconds; independent blocks
    are not), the x and angle residuals of a block together; Student-t over the blocks."""
    scores = jac * r[:, None]
    per_time = scores[:n] + scores[n:2 * n]  # x and angle residuals of the same sample
    size = max(1, int(round(BLOCK / dt)))
    blocks = max(2, n // size)
    sums = np.array([per_time[b * size:(b + 1) * size].sum(axis=0) for b in range(blocks)])
    middle = sums.T @ sums * (blocks / (blocks - 1))
    bread = np.linalg.inv(jac.T @ jac)
    cov = bread @ middle @ bread
    return scipy.stats.t.ppf(0.975, max(blocks - k, 1)) * np.sqrt(np.diag(cov)), blocks


def identify(rec: Recording, *, fixed: dict[str, float] | None = None, g: float = 9.8,
             on_plant: bool = True) -> Identified:
    """All steps (module docstring): equation error, output error at the delays around its
    delay (the differentiator blurs it by a sample: the simulation error decides it), then,
    with ``on_plant``, the refinement on the MuJoCo plant (``ipmj.identification.plant_fit``)."""
    from ipmj.identification.plant_fit import refine_on_plant, simulate_on_plant

    fixed = dict(fixed or {})
    _check_rate(rec)
    first, delay = equation_error(rec, g=g, fixed=fixed)
    end = int(round(len(rec.t) * (1 - HELD_BACK)))
    # Delays fit windows of different lengths (end - delay residuals): compared by the mean cost.
    fits = sorted((output_error(rec, first, d, g=g, fixed=fixed) for d in range(max(0, delay - 2), delay + 2)),
                  key=lambda f: f.fit["cost"] / (end - f.delay))
    if not on_plant:
        return fits[0]
    start, hinge = rest_state(rec), hinge_angle(rec)
    # The analytic model's dry friction blurs the delay too: the plant decides between the two
    # delays it fits best.
    refined = [(f, refine_on_plant(rec, f.values, f.delay, fixed=fixed, end=end, start=start, hinge=hinge))
               for f in fits[:2]]
    best, (values, r, jac, info) = min(refined, key=lambda fr: fr[1][3]["cost"] / (end - fr[0].delay))
    try:
        half, blocks = _batch_means_intervals(jac, r, end - best.delay, len(info["free"]), rec.period)
    except np.linalg.LinAlgError:
        raise IdentificationError(f"the data cannot separate {', '.join(info['free'])}: the fit's Jacobian is "
                                  "singular") from None
    half = half * info["scale"]
    intervals = _at_bounds({n: (values[n] - h, values[n] + h) for n, h in zip(info["free"], half)})
    intervals.update({n: (v, v) for n, v in fixed.items()})
    whole = simulate_on_plant(rec.configuration, values, rec.force, start, rec.period)
    d = best.delay
    m_all = len(rec.t) - d

    def nrmse(sim, meas, part):
        e, y = sim[part] - meas[part], meas[part]
        return float(np.sqrt(np.mean(e ** 2)) / max(np.std(y), 1e-12))

    fitted, held = slice(0, end - d), slice(end - d, m_all)
    fit = {"nrmse_fitted": {"x": nrmse(whole[:m_all, 0], rec.x[d:], fitted),
                            "theta": nrmse(whole[:m_all, 1], hinge[d:], fitted)},
           "nrmse_held_back": {"x": nrmse(whole[:m_all, 0], rec.x[d:], held),
                               "theta": nrmse(whole[:m_all, 1], hinge[d:], held)},
           "held_back": HELD_BACK, "samples": len(rec.t), "interval_blocks": blocks, "cost": info["cost"],
           "nfev": info["nfev"], "converged": info["status"] > 0, "solver": info["message"], "model_fit": best.fit}
    if blocks < 2 * len(info["free"]):
        fit["interval_note"] = (f"{blocks} blocks of {BLOCK:g} s for {len(info['free'])} parameters: the 95% "
                                f"intervals are unreliable below {2 * len(info['free'])} (record longer)")
    return Identified(values=values, intervals=intervals, first=best.first, delay=d, fit=fit, fixed=tuple(fixed))

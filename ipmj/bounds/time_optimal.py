"""The time-optimal settling time: an upper bound from IPOPT, certified by simulation.

For a settling tick ``n``, the question "can the output be in the band at every sample from
``n`` on?" is a nonlinear program in direct multiple shooting over ``K`` ticks of the Lagrange
model (``ipmj.bounds.model``): states ``X`` (4, K+1), forces ``U`` (K,) within the limit, one
RK4 tick between samples, the fall limit and the track on every sample, and the band on the
samples ``k >= n`` softened by slacks ``S >= 0`` whose sum is minimised (the program is always
feasible, and IPOPT ends at a minimum, not in restoration, where ``n`` is too soon). On the
upright cart the last sample must be at rest too (the pendulum still at the top, the cart still
for a position, moving at the reference for a velocity), softened by one more slack: a state
the plant can keep for ever, so the bound does not depend on how long the record runs on
(without it the program ends the record with the pendulum on its way down). The hanging
pendulum may swing on: the cart holds it in the band with a small force. It is
built once for the search's longest ``K = n_max + hold`` with the mask of softened samples a
parameter, so every tick of the search reuses one solver, warm-started.

The smallest feasible ``n`` is found by bisection between the relaxation's bound
(``ipmj.bounds.relaxation``: no tick before it can be feasible) and the settling tick of the
best starting trajectory. Starts are saturated LQR responses on the analytic model with several
weightings; a tick counts as infeasible only once every start has failed at it. Each answer is
checked by simulation: the optimal forces, replayed through ``ipmj.plant.equations.rk4_step``, settle
by ipmj's definition at that tick, with the band shrunk by ``MARGIN`` in the program so that
the replay is strictly inside. The result is an upper bound on the true minimum (IPOPT finds
local optima); the relaxation's is the lower one.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ipmj.plant import equations as dynamics
from ipmj.bounds.model import tick_function
from ipmj.bounds.problem import CONTROL_TICK, BoundSpec
from ipmj.bounds.relaxation import lower_bound
from ipmj.controllers.lqr import lqr_design

__all__ = ["TimeOptimal", "BoundError", "MARGIN", "START_WEIGHTS", "time_optimal", "simulate_forces"]

#: Relative shrink of the band in the program: the replay then lies inside ipmj's band.
MARGIN = 1e-4
#: LQR state weights ``diag(q)`` (``R = 1``) of the starting trajectories, paper order.
START_WEIGHTS = ((1e2, 1.0, 1e4, 1.0), (1e3, 1e1, 1e5, 1e2))
#: IPOPT's options: tight, so that the shooting defects are far below the replay's 1e-6.
IPOPT_OPTIONS = {"print_level": 0, "sb": "yes", "tol": 1e-10, "constr_viol_tol": 1e-11, "max_iter": 2000,
                 "mu_strategy": "adaptive"}
#: Weight of the band's slacks before the tick asked for.
EARLY = 1e-3
#: A program is feasible when its slacks sum to less than this (output units).
FEASIBLE = 1e-8


class BoundError(RuntimeError):
    """No trajectory found: the solver failed from every start, or none settles."""


@dataclasses.dataclass(frozen=True)
class TimeOptimal:
    """Attributes:
        settling_time: s, the best trajectory's (ipmj's definition): an upper bound.
        ticks: the same in control ticks.
        lower: s, the relaxation's lower bound (None where none applies).
        lower_argument: the relaxation, in words (or why there is none).
        forces: (K,) N, the optimal force per tick (settling plus hold).
        states: (K+1, 4) the optimiser's states at the ticks, paper order.
        solves: the programs solved (ticks tried, start, slack sum, IPOPT's status).
        wall_s: s.
    """

    settling_time: float
    ticks: int
    lower: float | None
    lower_argument: str
    forces: np.ndarray
    states: np.ndarray
    solves: list[dict[str, Any]]
    wall_s: float

    def summary(self) -> dict[str, Any]:
        return {"settling_time": self.settling_time, "ticks": self.ticks, "lower": self.lower,
                "lower_argument": self.lower_argument, "forces": [float(f) for f in self.forces],
                "solves": self.solves, "wall_s": self.wall_s}


def simulate_forces(spec: BoundSpec, forces: np.ndarray) -> np.ndarray:
    """(K+1, 4) states of the analytic model from the task's start (``BoundSpec.start``: at rest
    at 0 but for the swing-up) under ``forces`` (K,), one per tick; the angle unwrapped."""
    state = spec.start
    out = [state]
    for f in np.asarray(forces, dtype=float):
        state = dynamics.rk4_step(state, f, CONTROL_TICK, spec.params, spec.configuration)
        out.append(state)
    return np.array(out)


def _start(spec: BoundSpec, weights, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """A saturated LQR response (states (ticks+1, 4), forces (ticks,)) on the analytic model;
    for the swing-up, an energy-pumping one (``_swingup_start``)."""
    if spec.task_def.bands is not None:
        return _swingup_start(spec, weights, ticks)
    lin = dynamics.linearise(spec.params, spec.configuration)
    k = lqr_design(lin, weights, 1.0).K
    i = spec.output_index
    target = np.zeros(4)
    if spec.task_def.output == "position":
        target[i] = spec.reference  # the cart at the reference, at rest
        feedforward = 0.0
    else:
        target[i] = spec.reference  # moving at the reference (along a ramp) against the damping
        feedforward = spec.params.cart_damping * spec.reference
    state, states, forces = np.zeros(4), [np.zeros(4)], []
    for tick in range(ticks):
        err = state - target
        if spec.task_def.output == "velocity":
            err[2] = state[2] - spec.reference * tick * CONTROL_TICK  # a ramp in position
        f = float(np.clip(feedforward - k @ err, -spec.force_limit, spec.force_limit))
        state = dynamics.rk4_step(state, f, CONTROL_TICK, spec.params, spec.configuration)
        states.append(state)
        forces.append(f)
    return np.array(states), np.array(forces)


#: The energy controller's gains of the swing-up's starts (``ipmj.swingup.plugin.DEFAULTS``'
#: names), one per entry of ``weights`` in turn: pumping at the limit with a stiff track term, and
#: a gentler one (other swings, another local optimum).
SWINGUP_STARTS = ({"k_energy": 500.0, "accel_limit": 14.0, "k_x": 40.0, "k_v": 10.0, "theta_catch": 0.5,
                   "theta_release": 1.0},
                  {"k_energy": 100.0, "accel_limit": 10.0, "k_x": 20.0, "k_v": 8.0, "theta_catch": 0.5,
                   "theta_release": 1.0})


def _swingup_start(spec: BoundSpec, weights, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """The energy controller's swing-up with the LQR catch of ``weights`` (states (ticks+1,
    4), the angle unwrapped and ending near 0: ``unwrap_to_start``; forces (ticks,)) on the
    analytic model, its gains ``SWINGUP_STARTS`` by the weights' place in ``START_WEIGHTS``."""
    from ipmj.controllers.energy import EnergyController
    from ipmj.problem.tasks import Step
    from ipmj.loop.simulation import simulate_analytic

    from ipmj.bounds.problem import unwrap_to_start

    lin = dynamics.linearise(spec.params, "upright")
    catch = lqr_design(lin, weights, 1.0)
    gains = SWINGUP_STARTS[START_WEIGHTS.index(tuple(weights)) % len(SWINGUP_STARTS)] \
        if tuple(weights) in START_WEIGHTS else SWINGUP_STARTS[0]
    from ipmj.controllers.lqr import LQRController

    controller = EnergyController(spec.params, catch=LQRController(catch.K, sample_time=CONTROL_TICK),
                                  force_limit=spec.force_limit, control_period=CONTROL_TICK, **gains)
    run = simulate_analytic(spec.params, controller, configuration="upright", reference=Step(spec.reference),
                            duration=ticks * CONTROL_TICK, initial_state=spec.start, angle_limit=math.inf,
                            force_limit=spec.force_limit)
    forces = np.zeros(ticks)
    forces[:run.force_applied.size] = run.force_applied[:ticks]
    return unwrap_to_start(simulate_forces(spec, forces), forces, spec.start)


class SettlingProgram:
    """The program of the module docstring over ``ticks`` = K ticks, built once; ``solve(n,
    start)`` asks whether the output can be in the band from sample ``n`` on."""

    def __init__(self, spec: BoundSpec, ticks: int):
        self.spec, self.ticks = spec, ticks
        p, task = spec.params, spec.task_def
        opti = ca.Opti()
        x = opti.variable(4, ticks + 1)
        u = opti.variable(1, ticks)
        slack = opti.variable(1, ticks + 1)
        mask = opti.parameter(1, ticks + 1)
        opti.subject_to(x[:, 0] == spec.start)
        opti.subject_to(x[:, 1:] == tick_function(p, spec.configuration, CONTROL_TICK).map(ticks)(x[:, :-1], u))
        opti.subject_to(opti.bounded(-spec.force_limit, u, spec.force_limit))
        if math.isfinite(task.angle_limit):
            opti.subject_to(opti.bounded(-task.angle_limit, x[0, :], task.angle_limit))
        if math.isfinite(task.track_limit):
            opti.subject_to(opti.bounded(-task.track_limit, x[2, :], task.track_limit))
        # Each band's slack in the first band's unit (one band but for the swing-up).
        self.bands = spec.bands
        unit = self.bands[0].half_width
        opti.subject_to(slack >= 0)
        for band in self.bands:
            w, y, scale = band.half_width * (1.0 - MARGIN), x[band.index, :], band.half_width / unit
            opti.subject_to(y - band.reference <= w + scale * slack)
            opti.subject_to(band.reference - y <= w + scale * slack)
        rest = opti.variable()
        opti.subject_to(rest >= 0)
        # At rest at the end (upright only): these are 0 there.
        self.still = ([0, 1] + ([3] if spec.output_index == 2 else [])) if spec.configuration == "upright" else []
        for i in self.still:
            opti.subject_to(x[i, ticks] <= rest)
            opti.subject_to(-x[i, ticks] <= rest)
        # The band's slacks from the tick asked for, and at EARLY their earlier ones: of the
        # trajectories that settle by the tick, one that enters the band as soon as it can.
        opti.minimize(ca.dot(mask, slack) + EARLY * ca.dot(1 - mask, slack) + rest)
        opti.solver("ipopt", {"print_time": False, "expand": True}, dict(IPOPT_OPTIONS))
        self.opti, self.x, self.u, self.slack, self.mask, self.rest = opti, x, u, slack, mask, rest

    def solve(self, n: int, start: tuple[np.ndarray, np.ndarray]) -> dict[str, Any]:
        """Solve for settling tick ``n`` from ``start`` (states (K+1, 4), forces (K,)). Returns
        ``{"n", "slack", "status", "states", "forces"}``."""
        opti = self.opti
        opti.set_value(self.mask, (np.arange(self.ticks + 1) >= n).astype(float))
        states, forces = start
        opti.set_initial(self.x, states.T)
        opti.set_initial(self.u, forces)
        unit = self.bands[0].half_width
        outside = [np.maximum(np.abs(states[:, b.index] - b.reference) - b.half_width * (1.0 - MARGIN), 0.0)
                   * (unit / b.half_width) for b in self.bands]
        opti.set_initial(self.slack, np.max(outside, axis=0) + 1e-3)
        opti.set_initial(self.rest, float(np.max(np.abs(states[-1, self.still]), initial=0.0)) + 1e-3)
        try:
            sol = opti.solve()
            status = "solved"
        except RuntimeError:
            sol = opti.debug
            status = str(opti.stats().get("return_status", "failed"))
        slack = np.asarray(sol.value(self.slack)).ravel()
        rest = max(float(sol.value(self.rest)), 0.0)
        return {"n": n, "slack": float(np.dot(slack, np.arange(self.ticks + 1) >= n)) + rest, "status": status,
                "iterations": int(opti.stats().get("iter_count", -1)),
                "states": np.asarray(sol.value(self.x)).T.copy(), "forces": np.asarray(sol.value(self.u)).ravel().copy()}


def _settles(spec: BoundSpec, forces: np.ndarray) -> int | None:
    """The settling tick of ``forces`` replayed on the analytic model (ipmj's definition)."""
    return spec.settling_ticks(simulate_forces(spec, forces))


def time_optimal(spec: BoundSpec, *, weights=START_WEIGHTS, max_time: float = 3.0,
                 progress: Callable[[str], None] | None = None) -> TimeOptimal:
    """The least settling time IPOPT finds for ``spec`` (module docstring), with the
    relaxation's lower bound. ``BoundError`` where the solver fails from every start, or no
    trajectory settles within ``max_time`` s."""
    t0 = time.perf_counter()
    low = lower_bound(spec)
    hold = spec.hold_ticks
    most = int(round(max_time / CONTROL_TICK))
    # The relaxation proves every tick before its bound infeasible: lo is infeasible.
    lo = 0 if low.time is None else max(0, math.ceil(low.time / CONTROL_TICK - 1e-9) - 1)
    n = min(most, max(math.ceil(2.5 * (lo + 1)), lo + 50))  # the upright floor is 2.3 times its relaxation's
    solves: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    any_solved = False
    while best is None:  # a tick that some trajectory settles by: double until one does
        program = SettlingProgram(spec, n + hold)
        found, solved = _try(program, spec, n, [_start(spec, weights[0], n + hold)], solves, progress)
        any_solved |= solved
        if found is not None:
            best = found
        elif n >= most:
            break
        else:
            lo, n = n, min(most, 2 * n)
            misses = [(lo, math.sqrt(solves[-1]["slack"]))]
    if best is None:
        if not any_solved:
            raise BoundError("IPOPT failed from every start: no bound")
        if spec.task_def.bands is not None:
            raise BoundError(f"no swing-up within the track (+-{spec.task_def.track_limit:g} m) found that settles "
                             f"within {max_time:g} s")
        raise BoundError(f"no trajectory found that settles within {max_time:g} s")
    hi = best["settled"]
    misses = [m for m in locals().get("misses", []) if m[0] == lo]
    while hi - lo > 1:
        n = _next_tick(lo, hi, misses)
        # The best trajectory so far; at hi - 1 (the certificate of the answer) every start too.
        starts = [(best["states"], best["forces"])]
        if n == hi - 1:
            starts += [_start(spec, w, program.ticks) for w in weights]
        found, _ = _try(program, spec, n, starts, solves, progress)
        if found is None:
            lo = n
            misses.append((n, math.sqrt(max(min(s["slack"] for s in solves if s["ticks"] == n), 0.0))))
        else:
            best, hi = found, found["settled"]
    return TimeOptimal(settling_time=hi * CONTROL_TICK, ticks=hi, lower=low.time,
                       lower_argument=low.argument or low.why_none, forces=best["forces"],
                       states=best["states"], solves=solves, wall_s=time.perf_counter() - t0)


def _next_tick(lo: int, hi: int, misses: list[tuple[int, float]]) -> int:
    """The next tick to try between ``lo`` (infeasible) and ``hi`` (feasible): where the square
    root of the slack sum of the last two infeasible ticks extrapolates to 0 (it falls about
    linearly with the tick as the band's edge nears), else halfway."""
    if len(misses) >= 2:
        (n1, r1), (n2, r2) = misses[-2], misses[-1]
        if r1 > r2 > 0 and n2 != n1:
            root = math.ceil(n2 + r2 * (n2 - n1) / (r1 - r2))
            if lo < root <= hi - 1:
                return int(root)
    return (lo + hi) // 2


def _try(program: SettlingProgram, spec: BoundSpec, n: int, starts, solves: list, progress) -> tuple[dict | None, bool]:
    """Solve for tick ``n`` from each start in turn until one settles by ``n`` when replayed;
    returns that solution (with its replay's ``settled`` tick) or None, and whether IPOPT
    solved any of them."""
    solved = False
    for j, start in enumerate(starts):
        out = program.solve(n, start)
        solved |= out["status"] == "solved"
        settled = _settles(spec, out["forces"]) if out["slack"] <= FEASIBLE else None
        ok = settled is not None and settled <= n
        solves.append({"ticks": n, "start": j, "slack": out["slack"], "status": out["status"],
                       "iterations": out["iterations"], "settled": settled if ok else None})
        if progress:
            progress(f"  settled by {n * CONTROL_TICK:.3f} s? start {j}: slack {out['slack']:.2e} "
                     f"({out['status']}, {out['iterations']} iterations): "
                     + (f"yes, at {settled * CONTROL_TICK:.3f} s" if ok else "no"))
        if ok:
            return {**out, "settled": settled}, solved
    return None, solved

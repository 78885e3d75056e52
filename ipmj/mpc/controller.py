"""Linear model predictive control under the actuator limit (ipmj's own, beyond the paper: issue 34).

``MPCController`` plans ``horizon`` steps of ``period_ticks`` ms ahead on the linearised
plant with the force box in the plan (``ipmj.mpc.formulation``: a condensed QP built once per
design), solves it every period, warm-started from the last plan shifted by a step, and holds
its first force for the period. On the Python engine each QP is solved by OSQP (set up once,
its linear term updated in place); on the native engine by its compiled twin, the same tick
with the unconstrained plan where it stays inside the box and an exact active-set solver
where it does not (``ipmj.mpc.step``): ``compiled_step``, ``parameters`` and
``memory`` are the plug-in contract's (``ipmj.gains.plugins``). A QP left unsolved raises
``RuntimeError`` with the reason (the run ends as ``error``): the active-set solver's failure
code, or an OSQP answer that is not "solved" or misses the optimality conditions by more than
``OSQP_KKT`` (``ipmj.mpc.box_qp.kkt_residual``, relative). No mujoco import.
"""

from __future__ import annotations

import numpy as np

from ipmj.controllers.base import ControllerBase
from ipmj.mpc.box_qp import TOLERANCE, failure_reason, iteration_cap, kkt_residual
from ipmj.mpc.formulation import MPCDesign
from ipmj.mpc.layout import pack

__all__ = ["MPCController", "SOLVERS", "OSQP_KKT"]

#: How the Python engine solves each QP: OSQP (the field's solver), or the compiled active-set
#: twin's solver called from Python.
SOLVERS = ("osqp", "active_set")
#: OSQP's settings: tolerances tight enough that its forces are the exact active-set solver's
#: to well within 1e-6 N on well-conditioned designs (tested), warm-started; no polishing (it
#: prints on every solve).
OSQP_SETTINGS = {"eps_abs": 1e-12, "eps_rel": 1e-12, "polishing": False, "max_iter": 100_000, "verbose": False,
                 "warm_starting": True}
#: The largest relative optimality violation (``kkt_residual``) an OSQP answer may have: an
#: operator-splitting method converges slowly on ill-conditioned designs and may stop "solved"
#: far from the minimiser; such an answer is an error, never a force.
OSQP_KKT = 1e-6


class MPCController(ControllerBase):
    """Linear MPC (module docstring) of ``design``; ``velocity``: the reference is a cart
    velocity (m/s), else a cart position (m)."""

    name = "mpc"
    signal_names = ("mpc_reference_position", "mpc_integral", "mpc_iterations")

    def __init__(self, design: MPCDesign, *, velocity: bool = False, solver: str = "osqp",
                 tolerance: float | None = None, max_iterations: int | None = None) -> None:
        """``tolerance``: the active-set solver's relative tolerance (default this module's
        ``TOLERANCE``, ``ipmj.mpc.box_qp``'s); ``max_iterations``: its cap per QP (default
        ``iteration_cap(horizon)``)."""
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        if velocity == design.integral:
            raise ValueError("a velocity reference's design has no integral state, a position's has one "
                             f"(design.integral is {design.integral}, velocity is {velocity})")
        self.design = design
        self.velocity = bool(velocity)
        self.solver = solver
        tolerance = TOLERANCE if tolerance is None else tolerance
        if not (isinstance(tolerance, (int, float)) and 0.0 < tolerance < 1.0):
            raise ValueError(f"tolerance must be a relative tolerance in (0, 1), got {tolerance!r}")
        cap = iteration_cap(design.horizon) if max_iterations is None else max_iterations
        if isinstance(cap, bool) or not isinstance(cap, (int, np.integer)) or cap < 1:
            raise ValueError(f"max_iterations must be a whole number of at least 1, got {max_iterations!r}")
        self.parameters, self._memory0 = pack(design, velocity=self.velocity, max_iterations=int(cap),
                                              tolerance=float(tolerance))
        self._osqp = None
        self._step = None
        self.reset()

    @property
    def compiled_step(self):
        """The native engine's twin (``ipmj.mpc.step.mpc_step``), imported on first use (numba)."""
        if self._step is None:
            from ipmj.mpc.step import mpc_step

            self._step = mpc_step
        return self._step

    def reset(self) -> None:
        self.memory = self._memory0.copy()
        n = self.design.horizon
        self._plan = np.zeros(n)
        self._signals = np.zeros(3)

    def _setup_osqp(self):
        import osqp
        import scipy.sparse as sp

        n = self.design.horizon
        box = np.full(n, self.design.force_limit)
        prob = osqp.OSQP()
        prob.setup(sp.csc_matrix(np.triu(self.design.H)), np.zeros(n), sp.identity(n, format="csc"), -box, box,
                   **OSQP_SETTINGS)
        return prob

    def _solve_osqp(self, g: np.ndarray, warm: np.ndarray) -> tuple[np.ndarray, int]:
        if self._osqp is None:
            self._osqp = self._setup_osqp()
        self._osqp.update(q=g)
        self._osqp.warm_start(x=warm)
        res = self._osqp.solve(raise_error=False)
        if res.info.status != "solved":
            raise RuntimeError(f"mpc: OSQP ended {res.info.status!r} after {res.info.iter} iterations")
        box = np.full(g.size, self.design.force_limit)
        u = np.clip(res.x, -box, box)
        residual = kkt_residual(self.design.H, g, -box, box, u)
        if not residual <= OSQP_KKT:
            raise RuntimeError(f"mpc: OSQP's answer misses the optimality conditions by {residual:.3g} "
                               f"(relative; at most {OSQP_KKT:g} allowed) after {res.info.iter} iterations")
        return u, int(res.info.iter)

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        if self.solver == "active_set":
            force = self.compiled_step(self.parameters, self.memory, np.ascontiguousarray(state, dtype=float),
                                       float(t), float(reference), self._signals)
            if not np.isfinite(force):
                code = int(self.memory[4])
                raise RuntimeError(f"mpc: the active-set solver did not solve the QP at t = {t:.3f} s: "
                                   f"{failure_reason(code, int(self.parameters[4]))} (code {code})")
            return float(force)
        mem, d = self.memory, self.design
        if self.velocity:
            x_ref, v_ref = mem[3], reference
            mem[3] = x_ref + reference * self.parameters[5]
        else:
            x_ref, v_ref = reference, 0.0
        if mem[0] == 0.0:
            z = [state[0], state[1], state[2] - x_ref, state[3] - v_ref] + ([mem[2]] if d.integral else [])
            g = d.G @ np.array(z)
            warm = np.concatenate([self._plan[1:], self._plan[-1:]])
            self._plan, iterations = self._solve_osqp(g, warm)
            mem[4] = float(iterations)
            mem[1] = self._plan[0]
            if d.integral:
                mem[2] = mem[2] + (d.period_ticks * self.parameters[5]) * (state[2] - x_ref)
        mem[0] += 1.0
        if mem[0] >= d.period_ticks:
            mem[0] = 0.0
        self._signals[:] = (x_ref, mem[2], mem[4])
        return float(mem[1])

    def signals(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self._signals)

    def sample_times(self) -> tuple[float, ...]:
        """The tick its plan counts in (``ipmj.mpc.formulation.TICK``)."""
        return (float(self.parameters[5]),)

    def describe(self) -> dict:
        d = self.design
        return {"name": self.name, "horizon": d.horizon, "period_ticks": d.period_ticks,
                "force_limit": d.force_limit, "K": d.K.tolist(), "velocity": self.velocity, "solver": self.solver}

"""The layouts of the MPC's ``parameters`` and ``memory`` (``ipmj.mpc.step``), and ``pack``."""

from __future__ import annotations

import numpy as np

from ipmj.mpc.formulation import TICK, MPCDesign

__all__ = ["pack", "workspace_size", "HEADER", "MEMORY_HEADER"]


def workspace_size(n: int) -> int:
    """Float64 elements of ``ipmj.mpc.box_qp.solve_box_qp``'s workspace for ``n`` variables."""
    return n * n + 4 * n


#: ``parameters``: horizon N, period (ticks), nz, velocity (1.0) or not, iteration cap, tick (s),
#: the solver's relative tolerance (``ipmj.mpc.box_qp``), then H (N*N, row by row), G (N*nz),
#: L (N*nz: the unconstrained plan's map), lo (N), hi (N).
HEADER = 7
#: ``memory``: ticks since the last solve, the held force (N), the integral state (m s), the
#: velocity reference's integral (m), the last solve's iterations (0: the unconstrained plan,
#: inside the box; negative: unsolved, the solver's failure code), then
#: U (N), g (N), z_0 (nz), the solver's workspace.
MEMORY_HEADER = 5


def pack(design: MPCDesign, *, velocity: bool, max_iterations: int, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """``(parameters, memory)`` of ``design`` for ``mpc_step``, memory as at the run's start;
    ``max_iterations`` and ``tolerance``: the solver's cap and relative tolerance."""
    n, nz = design.horizon, design.A.shape[0]
    lo = np.full(n, -design.force_limit)
    parameters = np.concatenate([[n, design.period_ticks, nz, 1.0 if velocity else 0.0, max_iterations, TICK,
                                  tolerance],
                                 design.H.ravel(), design.G.ravel(), design.L.ravel(),
                                 lo, -lo]).astype(np.float64)
    memory = np.zeros(MEMORY_HEADER + 2 * n + nz + workspace_size(n))
    return parameters, memory

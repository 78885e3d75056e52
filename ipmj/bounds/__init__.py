"""The physical limit (issue 33): the least settling time any controller can reach under the
actuator limit, bounded from above by an optimal trajectory (CasADi and IPOPT) and from below
by a relaxation of the dynamics that no controller can beat.

- ``problem``: what is bounded (``BoundSpec``: task, configuration, plant, force limit);
- ``model``: the Lagrange model's control tick in CasADi;
- ``relaxation``: the lower bounds (momentum, energy);
- ``time_optimal``: the upper bound (multiple shooting, bisection over the settling tick);
- ``replay``: the optimal forces replayed open loop on the MuJoCo plant;
- ``cache``: bounds computed once per plant, task and limit, kept in a file.

It may import the layers below ``ipmj.runs``: the plant, the controllers, the problem, the loop and
the indices (and CasADi); never ``ipmj.experiments``, which decides which bounds the report shows.
"""

from ipmj.bounds.problem import CONTROL_TICK, DEFAULT_HOLD, BoundSpec
from ipmj.bounds.relaxation import LowerBound, double_integrator_time, lower_bound
from ipmj.bounds.time_optimal import BoundError, TimeOptimal, simulate_forces, time_optimal

__all__ = ["BoundSpec", "CONTROL_TICK", "DEFAULT_HOLD", "LowerBound", "lower_bound", "double_integrator_time",
           "BoundError", "TimeOptimal", "time_optimal", "simulate_forces"]

"""Any ``policy(observation) -> action`` as a controller: how a learned policy enters the protocol.

``PolicyController`` calls ``policy`` once per control tick with the observation
``[theta, theta_dot, x, x_dot, reference]`` (rad, rad/s, m, m/s, and the task's reference: m or
m/s), float64 shape (5,), and applies its action as the force on the cart (N; a number or an
array of one). A non-finite action ends the run as ``error`` with the reason.

``linear_policy`` is a factory of the plug-in contract that wraps the simplest such policy,
``action = -weights . observation[:4] + reference_weight * reference``, with the weights from
``gains`` (``w_theta``, ``w_theta_dot``, ``w_x``, ``w_x_dot``, ``w_reference``) or, left out, an
LQR of the nominal plant (``ipmj.controllers.lqr.lqr_design``; equation (11)'s reference gain
for a position; for a velocity no weight on the position and ``x_dot - r`` fed back).
A trained network's ``policy`` goes in the same way: ``PolicyController(policy=net)``.

    ipmj run --controller examples.policy:linear_policy
    ipmj tune --controller examples.policy:linear_policy --budget 200 --out policy.json
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ipmj.controllers.lqr import lqr_design, reference_gain
from ipmj.plant.equations import linearise
from ipmj.plant.parameters import TABLE_I
from ipmj.gains.plugins import Tunable

#: The names of ``linear_policy``'s weights, in the observation's order.
WEIGHTS = ("w_theta", "w_theta_dot", "w_x", "w_x_dot", "w_reference")
#: The LQR that gives ``linear_policy``'s default weights (state weights, input weight).
LQR_Q, LQR_R = (100.0, 1.0, 100.0, 1.0), 0.01


class PolicyController:
    """A controller that asks ``policy(observation)`` for the force (module docstring)."""

    signal_names = ()

    def __init__(self, policy: Callable[[np.ndarray], float | np.ndarray], *, name: str = "policy") -> None:
        if not callable(policy):
            raise TypeError(f"policy must be callable, got {type(policy).__name__}")
        self.policy = policy
        self.name = name
        self._observation = np.zeros(5)

    def reset(self) -> None:
        pass

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        self._observation[:4] = state
        self._observation[4] = reference
        action = np.asarray(self.policy(self._observation.copy()), dtype=float).ravel()
        if action.shape != (1,):
            raise ValueError(f"policy must return one action (the force, N), got shape {action.shape}")
        return float(action[0])

    def signals(self) -> tuple[float, ...]:
        return ()


def lqr_weights(task: str, configuration: str, params=TABLE_I) -> dict[str, float]:
    """``linear_policy``'s default weights: an LQR of the linearised plant (module docstring)."""
    lin = linearise(params, configuration)
    if task == "velocity":  # no weight on the position; the reference enters as x_dot's
        k = lqr_design(lin, (LQR_Q[0], LQR_Q[1], 0.0, LQR_Q[3] * 100), LQR_R).K
        n = k[3]
    else:  # equation (11)'s reference gain
        k = lqr_design(lin, LQR_Q, LQR_R).K
        n = reference_gain(lin, k, 2)
    return {name: float(v) for name, v in zip(WEIGHTS, (*k, n))}


def tunable_parameters(*, task: str, configuration: str) -> list[Tunable]:
    """``linear_policy``'s search space: each weight on a linear scale from -2 to 4 times its
    LQR value (a weight the LQR leaves at zero: -1 to 1)."""
    out = []
    for name, w in lqr_weights(task, configuration).items():
        lower, upper = sorted((-2.0 * w, 4.0 * w)) if w else (-1.0, 1.0)
        out.append(Tunable(name, lower, upper, scale="linear", default=w))
    return out


def linear_policy(*, task: str, configuration: str, params, gains) -> PolicyController:
    """A ``PolicyController`` of a linear policy (module docstring); ``gains`` by ``WEIGHTS``."""
    gains = {**lqr_weights(task, configuration, params), **gains}
    weights = np.array([gains[name] for name in WEIGHTS[:4]])
    reference_weight = float(gains["w_reference"])

    def policy(observation: np.ndarray) -> float:
        return float(-weights @ observation[:4] + reference_weight * observation[4])

    return PolicyController(policy, name="linear_policy")


linear_policy.tunable_parameters = tunable_parameters

"""Pole placement on the linearised cart-pole: ``u = -K x + N r``.

``K`` places the closed loop's poles at ``-bandwidth * POLE_PATTERN`` (rad/s) on the
linearisation of the nominal plant (``ipmj.plant.equations.linearise``) with python-control's
``place``; ``N`` is the paper's equation (11) reference gain (``ipmj.controllers.lqr
.reference_gain``), which makes the DC gain from the position reference to the cart 1. A
velocity reference has no finite ``N``: the reference state ``[0, 0, integral of r, r]`` is
tracked instead, as ipmj's LQR does.

    ipmj run --controller examples.pole_placement:PolePlacement
    ipmj tune --controller examples.pole_placement:PolePlacement --budget 200 --out pp.json
"""

from __future__ import annotations

import control
import numpy as np

from ipmj.controllers.lqr import reference_gain
from ipmj.plant.equations import linearise
from ipmj.gains.plugins import Tunable

#: The poles' pattern, times ``-bandwidth``: four distinct real poles.
POLE_PATTERN = np.array([1.0, 1.25, 1.5, 1.75])


class PolePlacement:
    """State feedback with poles placed on the linearisation (module docstring).

    Args (the plug-in contract's keywords): ``task``, ``configuration``, ``params`` (the nominal
    plant it designs on), ``control_period`` (s, to integrate a velocity reference) and
    ``gains``: ``{"bandwidth": rad/s}`` (default ``DEFAULT_BANDWIDTH``).
    """

    name = "pole_placement"
    signal_names = ("reference_position",)
    DEFAULT_BANDWIDTH = 4.0
    tunable_parameters = (Tunable("bandwidth", 1.0, 30.0, scale="log", default=DEFAULT_BANDWIDTH),)

    def __init__(self, *, task: str, configuration: str, params, control_period: float, gains) -> None:
        self.bandwidth = float(gains.get("bandwidth", self.DEFAULT_BANDWIDTH))
        lin = linearise(params, configuration)
        self.K = np.asarray(control.place(lin.A, lin.B, -self.bandwidth * POLE_PATTERN)).ravel()
        self.tracks_velocity = task == "velocity"
        self.N = 0.0 if self.tracks_velocity else reference_gain(lin, self.K, 2)
        self.dt = control_period
        self.reset()

    def reset(self) -> None:
        self.x_ref = 0.0  # m, the integral of a velocity reference

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        if not self.tracks_velocity:
            return float(-self.K @ state + self.N * reference)
        error = state - np.array([0.0, 0.0, self.x_ref, reference])
        self.x_ref += reference * self.dt
        return float(-self.K @ error)

    def signals(self) -> tuple[float, ...]:
        return (self.x_ref,)

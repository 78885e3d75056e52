"""Discrete PID with a filtered derivative and anti-windup, and the paper's two-loop PID.

``PID`` is one loop on one measured output. ``LoopSum`` joins loops as in the paper's Fig. 4
(the structure is not drawn in detail; ipmj's choice): ``u = sum_i sign_i * loop_i``, each
loop acting on its own error ``reference_i - output_i``. The angle loop's reference is 0 and
the position (or velocity) loop's is the task's. The sign of each loop follows from the
linearisation: hanging, ``+1`` (force towards the error, as the stable LQR gain has it);
upright, ``-1`` for both loops (the inverted pendulum's non-minimum-phase cart loop, and the
angle loop that pushes the cart under the falling bob).
"""

from __future__ import annotations

import math

import numpy as np

from ipmj.controllers.base import ControllerBase, check_finite, check_nonnegative, check_output_index, check_positive

__all__ = ["PID", "LoopSum", "DERIVATIVE_FILTER_TIME", "loop_sign"]

#: Derivative filter time constant, s: Simulink's PID block default filter coefficient
#: N = 100 1/s, i.e. 10 ms.
DERIVATIVE_FILTER_TIME = 0.01


def loop_sign(configuration: str) -> float:
    """Sign of every loop of a joined controller on ``configuration`` (see module docstring)."""
    if configuration == "upright":
        return -1.0
    if configuration == "hanging":
        return 1.0
    raise ValueError(f"configuration must be one of upright, hanging; got {configuration!r}")


class PID(ControllerBase):
    """``u = kp e + ki integral(e) + kd filtered de/dt`` with ``e = reference - state[output_index]``.

    Args:
        kp, ki, kd: gains (N per unit of the output, per unit-second, per unit/s).
        output_index: measured output in the state ``[theta, theta_dot, x, x_dot]``.
        sample_time: s.
        derivative_filter_time: first-order filter on de/dt, s (0: raw difference).
        output_limit: |u| limit, N; the integrator is clamped (not advanced) while the output
            is saturated in the direction of the error (anti-windup).
        name: identifier used in reports and signal names.

    The first sample's derivative is 0: a step present at t = 0 gives no derivative kick.
    """

    def __init__(
        self,
        *,
        kp: float,
        ki: float,
        kd: float,
        output_index: int,
        sample_time: float = 0.001,
        derivative_filter_time: float = DERIVATIVE_FILTER_TIME,
        output_limit: float = math.inf,
        name: str = "pid",
    ) -> None:
        self.kp, self.ki, self.kd = check_finite("kp", kp), check_finite("ki", ki), check_finite("kd", kd)
        self.output_index = check_output_index(output_index)
        self.dt = check_positive("sample_time", sample_time)
        self.tf = tf = check_nonnegative("derivative_filter_time", derivative_filter_time)
        self._alpha = self.dt / (tf + self.dt)
        limit = float(output_limit)
        if not limit > 0:
            raise ValueError(f"output_limit must be positive, got {output_limit!r}")
        self.output_limit = limit
        self.name = name
        self.signal_names = (f"{name}_error", f"{name}_integral", f"{name}_derivative")
        self.reset()

    def reset(self) -> None:
        self.e = 0.0
        self.integral = 0.0
        self.derivative = 0.0
        self._first = True

    def update_terms(self, proportional: float, integrand: float, differentiand: float) -> float:
        """Advance one sample with each term on its own signal; return the output (N).

        ``u = kp proportional + ki integral(integrand) + kd filtered d(differentiand)/dt``: the
        rectangle integral (this sample included), the backward-Euler filtered derivative
        (0 on the first sample after a reset) and the anti-windup clamp of the class
        docstring. ``update(e)`` is ``update_terms(e, e, e)``; the adaptive PID
        (``ipmj.controllers.mrac``) steps its three lambdas through here. ``e`` keeps the
        last ``differentiand``.
        """
        if self._first:
            self._first = False
            self.e = differentiand
        d_raw = (differentiand - self.e) / self.dt
        self.derivative += self._alpha * (d_raw - self.derivative)
        self.e = differentiand
        integral = self.integral + integrand * self.dt
        u = self.kp * proportional + self.ki * integral + self.kd * self.derivative
        lim = self.output_limit
        if u > lim or u < -lim:
            u = lim if u > lim else -lim
            if integrand * self.ki * (1.0 if u > 0 else -1.0) <= 0:
                self.integral = integral  # integrating back out of saturation is allowed
        else:
            self.integral = integral
        return u

    def update(self, error: float) -> float:
        """Advance one sample with ``error`` and return the output (N)."""
        return self.update_terms(error, error, error)

    def step(self, reference: float, measured: float) -> float:
        """One sample as a loop of a multi-loop controller: error ``reference - measured``."""
        e = reference - measured
        return self.update_terms(e, e, e)

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        e = reference - state[self.output_index]
        return self.update_terms(e, e, e)

    def signals(self) -> tuple[float, ...]:
        return (self.e, self.integral, self.derivative)

    def sample_times(self) -> tuple[float, ...]:
        return (self.dt,)

    def describe(self) -> dict:
        return {"name": self.name, "kp": self.kp, "ki": self.ki, "kd": self.kd,
                "output_index": self.output_index, "derivative_filter_time": self.tf,
                "output_limit": self.output_limit}


class LoopSum(ControllerBase):
    """Joins single-output loops: ``u = sum_i sign_i * loop_i.step(ref_i, y_i)``.

    Args:
        loops: sequence of ``(loop, sign, tracks_reference)``: each loop has
            ``step(reference, measured)`` and ``output_index``; a loop that tracks the
            reference gets the task's reference, the others (the angle loop) get 0.
        name: identifier.
    """

    def __init__(self, loops, *, name: str) -> None:
        self.loops = [(loop, float(sign), bool(tracks)) for loop, sign, tracks in loops]
        if not self.loops:
            raise ValueError("loops must not be empty")
        self.name = name
        self.signal_names = tuple(n for loop, _, _ in self.loops for n in loop.signal_names)
        self.reset()

    def reset(self) -> None:
        for loop, _, _ in self.loops:
            loop.reset()

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        u = 0.0
        for loop, sign, tracks in self.loops:
            u += sign * loop.step(reference if tracks else 0.0, state[loop.output_index])
        return u

    def signals(self) -> tuple[float, ...]:
        out: tuple[float, ...] = ()
        for loop, _, _ in self.loops:
            out += tuple(loop.signals())
        return out

    def sample_times(self) -> tuple[float, ...]:
        """Every loop's sample times (a loop without ``sample_times`` has none)."""
        out: tuple[float, ...] = ()
        for loop, _, _ in self.loops:
            times = getattr(loop, "sample_times", None)
            if callable(times):
                out += tuple(times())
        return out

    def describe(self) -> dict:
        return {"name": self.name, "loops": [
            {"sign": sign, "tracks_reference": tracks, **loop.describe()} for loop, sign, tracks in self.loops]}

"""Model-reference adaptive PID with the MIT rule (section V.A of the paper, equations 13-19).

One loop on one measured output ``y`` (an entry of ``[theta, theta_dot, x, x_dot]``) with
reference ``r``. It is usable on its own (the :class:`~ipmj.controllers.base.Controller`
protocol) or as a channel of a multi-loop controller (``step(reference, measured)`` and
``output_index``, as ``LoopSum`` and ``HybridLoop`` expect).

Control law (equation 15), per sample of period ``T``::

    lambda_i = theta_i r - theta_fb y                  (i = 1, 2, 3)
    u        = Kp lambda_1 + Ki integral(lambda_2) + Kd d(lambda_3)/dt        (N)

``theta_1, theta_2, theta_3`` are adaptive feed-forward parameters, ``theta_fb`` (the paper's
``theta'``) an adaptive feedback parameter. All start at 1, so that with zero adaptation gains
the controller is exactly :class:`ipmj.controllers.pid.PID` on ``e = r - y``: its PID part
*is* a ``PID`` (attribute ``pid``), stepped with the three lambdas (``PID.update_terms``), so
the rectangle integral (the current sample included), the first-order derivative filter
(backward Euler, coefficient ``T / (tf + T)``) and the zero derivative on the first sample
after a reset are PID's own.

Reference model (equation 13): ``y_m = G_m r`` with
``G_m(s) = omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)``, discretised exactly with a
zero-order hold at ``T`` and stepped once per sample; the model error is ``e_m = y - y_m``.

Adaptation (equations 14 and 19, MIT rule ``d theta / dt = -gamma e_m d e_m / d theta``).
The paper's sensitivities are garbled (``theta'`` gets ``y_m G_m``); this module uses the
standard MIT-rule approximations (Astrom and Wittenmark, *Adaptive Control*, chapter 5, the
MIT rule for a first-order system, where the feedback regressor is the output filtered by the
model):

* Feed-forward: the loop is ``y = H (theta r - theta_fb y)`` for some ``H`` built from the
  plant and the PID term, so ``d y / d theta_i = H_i r``; near the model-following point
  (``theta_i = theta_fb``, ``y`` close to ``y_m``) that is ``y_m`` times a positive constant
  (``1 / theta``), which the adaptation gain absorbs. Hence ``d e_m / d theta_i ~ +y_m`` and
  ``d theta_i / dt = -gamma_i e_m y_m``, the paper's equation 19 for ``theta_1..3``. It is
  exact (up to the constant) for the term that carries the loop's DC gain (``theta_1`` in a P
  loop, ``theta_2`` in an I loop); for the proportional and derivative terms of a PI or PID
  loop it is the paper's approximation (their true sensitivity is a filtered derivative of
  ``y_m``).
* Feedback: ``d y / d theta_fb = -H y``, and near model following ``H y ~ G_m y / theta``:
  ``d e_m / d theta_fb ~ -phi`` with ``phi = G_m y``, the measured output filtered by the
  reference model (this is the ``G_m`` of the paper's last line of equation 19), hence
  ``d theta_fb / dt = +gamma_fb e_m phi``: a larger ``theta_fb`` means more negative feedback,
  a smaller ``y``. ``feedback_sensitivity="output"`` uses ``phi = y`` instead (the cruder,
  unfiltered approximation), which identifies the gain badly: near model following
  ``y ~ y_m``, so the two updates are nearly equal and opposite (exactly so at ``y = y_m``):
  ``theta_i - theta_fb`` adapts, but ``theta_i + theta_fb`` moves only at a rate ``~ e_m^2``. On
  the tests' plant with half the nominal gain (which needs ``theta = 2``) the model error is
  still 7 % of the amplitude after 50 s (under 2 % after 42 s with ``"filtered"``), and with
  twice the nominal gain it grows without bound. The filtered sensitivity lags ``y_m`` and
  so breaks the tie.

These signs assume a loop that tracks its reference with a positive DC gain from ``r`` to
``y`` (the only case where model following makes sense), whatever the sign of the plant or of
the loop inside a multi-loop controller. An output that lags the model (``e_m < 0`` while
``y_m > 0``) raises ``theta_i``, and (while ``phi > 0``) lowers ``theta_fb``: both raise ``y``.

Normalised MIT rule (``normalised=True``, the default): both updates are divided by
``n = alpha + y_m^2 + phi^2``, the squared norm of the regressor ``(y_m, -phi)`` plus
``alpha`` (:attr:`MRACDefaults.normalisation_constant`). That bounds the rate for large
signals (``|e_m y_m| / n <= |e_m| / (2 sqrt(alpha))``, and near model following, for signals
much larger than ``sqrt(alpha)``, ``~ |e_m| / (2 |y_m|)``), which makes one gamma work for a
0.3 m and a 1 m step. One
common norm, not one per parameter: ``y_m`` and ``phi`` cross zero at different instants (a
square-wave reference), and a per-parameter norm ``alpha + y_m^2`` would then let that
parameter's rate peak at every crossing. The parameters are integrated once per call
(forward Euler, step ``T``) and clamped to ``[-parameter_limit, +parameter_limit]``.

The MIT rule is a gradient method with no stability guarantee: too large a gamma makes the
loop oscillate. On the tests' textbook plant (the loop ``b Ki / (s (s + 2.7))`` that matches the
default model at ``b = 1``), gamma = 0.5 1/s (normalised) converges for ``b`` = 0.5 and 2;
gamma = 1 already fails for ``b = 2``.

Defaults the paper does not give (reference model, normalisation, limit) live in
:data:`DEFAULTS`; the adaptation gains have no default (they belong to a gain set).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ipmj.controllers.base import ControllerBase, check_finite, check_nonnegative, check_output_index, check_positive
from ipmj.controllers.pid import PID

FEEDBACK_SENSITIVITIES = ("filtered", "output")

__all__ = [
    "FEEDBACK_SENSITIVITIES",
    "MRACDefaults",
    "DEFAULTS",
    "ReferenceModel",
    "DiscreteReferenceModel",
    "zero_order_hold",
    "AdaptivePID",
]


@dataclass(frozen=True)
class MRACDefaults:
    """The choices the paper leaves open, with their reasons (one place for all of them).

    Attributes:
        damping: reference-model damping ratio zeta (dimensionless), 0.9: a well damped model,
            0.15 % overshoot, so that the adaptation never asks the loop for an overshoot.
        natural_frequency: reference-model omega_n, rad/s, 1.5: with zeta = 0.9 the model's
            2 % settling time is about 3 s (4 / (zeta omega_n) = 2.96 s), close to what a
            cart-position loop of the Table I cart-pole can reach with little overshoot; a
            faster model would ask the adaptation for gains the loop cannot stand.
        normalisation_constant: alpha of the normalised MIT rule, in (output unit)^2, 0.01:
            for signals below ~0.1 output units (m, m/s or rad) the rule is the plain MIT rule
            with gain gamma / alpha; well above, the update no longer depends on the signal's
            scale (a 0.3 m step adapts at nearly the same relative rate as a 1 m one). Small
            against the paper's 0.3 m step, so that the rule is normalised where it matters.
        parameter_limit: bound on |theta|, dimensionless, 10: lets the adaptation scale any
            PID term by up to a factor of 10 either way of its nominal 1, and stops the slow
            drift of the MIT rule from running away.
        sample_time: s, the testbed's 1 kHz control tick.
        derivative_filter_time: s, that of ``ipmj.controllers.pid`` (Simulink's N = 100 1/s).
    """

    damping: float = 0.9
    natural_frequency: float = 1.5
    normalisation_constant: float = 0.01
    parameter_limit: float = 10.0
    sample_time: float = 0.001
    derivative_filter_time: float = 0.01


DEFAULTS = MRACDefaults()


@dataclass(frozen=True)
class ReferenceModel:
    """Second-order reference model ``G_m(s) = omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)``.

    Unit DC gain, so that ``y_m`` follows a constant reference exactly.

    Attributes:
        damping: zeta, dimensionless, > 0.
        natural_frequency: omega_n, rad/s, > 0.
    """

    damping: float = DEFAULTS.damping
    natural_frequency: float = DEFAULTS.natural_frequency

    def __post_init__(self) -> None:
        object.__setattr__(self, "damping", check_positive("damping", self.damping))
        object.__setattr__(self, "natural_frequency",
                           check_positive("natural_frequency", self.natural_frequency))

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous ``(A, B, C, D)`` with state ``[y_m, dy_m/dt]``."""
        z, w = self.damping, self.natural_frequency
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        b = np.array([[0.0], [w * w]])
        c = np.array([[1.0, 0.0]])
        d = np.zeros((1, 1))
        return a, b, c, d

    def transfer_function(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``(numerator, denominator)`` coefficients in descending powers of s."""
        z, w = self.damping, self.natural_frequency
        return (w * w,), (1.0, 2.0 * z * w, w * w)

    def settling_time_estimate(self) -> float:
        """``4 / (zeta omega_n)``, s: the usual 2 % settling-time estimate."""
        return 4.0 / (self.damping * self.natural_frequency)

    def discretise(self, sample_time: float) -> "DiscreteReferenceModel":
        """The exact zero-order-hold discretisation at ``sample_time`` (s)."""
        return DiscreteReferenceModel(self, sample_time)

    def describe(self) -> dict:
        return {"damping": self.damping, "natural_frequency": self.natural_frequency}


def zero_order_hold(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: ``expm(dt [[A, B], [0, 0]]) = [[Ad, Bd], [0, I]]``.

    The operations of ``scipy.signal.cont2discrete(..., method="zoh")``, bit for bit (tested),
    without importing ``scipy.signal`` (a slow import that every worker process would pay for).

    Args:
        a: (n, n) continuous state matrix, 1/s. b: (n, m) input matrix. dt: sample time, s.
    Returns:
        ``(Ad, Bd)``, shapes (n, n) and (n, m).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    em_upper = np.hstack((a, b))
    em_lower = np.hstack((np.zeros((b.shape[1], a.shape[0])), np.zeros((b.shape[1], b.shape[1]))))
    ms = scipy.linalg.expm(dt * np.vstack((em_upper, em_lower)))[: a.shape[0], :]
    return ms[:, : a.shape[1]], ms[:, a.shape[1]:]


@functools.lru_cache(maxsize=1024)
def _zero_order_hold_of(model: "ReferenceModel", dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``zero_order_hold`` of a (frozen, hashable) reference model, remembered: a tuning search
    builds the same reference model for every run of a candidate (equal fields, so the same
    bits). Callers copy the arrays."""
    return zero_order_hold(*model.state_space()[:2], dt)


class DiscreteReferenceModel:
    """``x[k+1] = Ad x[k] + Bd r[k]``, ``y_m[k] = x1[k]``: ``G_m`` under a zero-order hold.

    ``output()`` is ``y_m`` at the current sample time ``k T``, which depends on
    ``r[0..k-1]`` only; ``step(r)`` then advances to ``(k+1) T`` with ``r`` held. For a step
    input the outputs equal the continuous step response at the sample instants (exact ZOH).
    Scalar floats, not numpy arrays: a sample's update stays cheap inside the control loop.
    """

    def __init__(self, model: ReferenceModel, sample_time: float) -> None:
        self.model = model
        self.sample_time = check_positive("sample_time", sample_time)
        ad, bd = _zero_order_hold_of(model, self.sample_time)
        self.Ad, self.Bd = np.array(ad, dtype=float), np.array(bd, dtype=float)
        (self._a11, self._a12), (self._a21, self._a22) = (tuple(float(v) for v in row) for row in self.Ad)
        self._b1, self._b2 = float(self.Bd[0, 0]), float(self.Bd[1, 0])
        self.reset()

    def reset(self, output: float = 0.0) -> None:
        """At rest at ``output`` (0 by default)."""
        self.x1 = float(output)
        self.x2 = 0.0

    def output(self) -> float:
        """``y_m`` at the current sample."""
        return self.x1

    def step(self, reference: float) -> float:
        """Advance one sample with ``reference`` held; return the new ``y_m``."""
        x1, x2 = self.x1, self.x2
        self.x1 = self._a11 * x1 + self._a12 * x2 + self._b1 * reference
        self.x2 = self._a21 * x1 + self._a22 * x2 + self._b2 * reference
        return self.x1

    def response(self, reference) -> np.ndarray:
        """``y_m`` at each sample of the sequence ``reference`` (from rest; state then reset)."""
        out = np.empty(len(reference))
        self.reset()
        for k, r in enumerate(reference):
            out[k] = self.x1
            self.step(float(r))
        self.reset()
        return out


class AdaptivePID(ControllerBase):
    """MIT-rule model-reference adaptive PID on ``y = state[output_index]`` (see module docstring).

    Per call, at sample ``k`` (period ``T``), with ``r`` and ``y``:

    1. ``y_m = `` reference-model output at ``k T``; ``e_m = y - y_m`` (equation 13).
    2. ``lambda_i = theta_i r - theta_fb y``; ``I += lambda_2 T``;
       ``D += T / (tf + T) ((lambda_3 - lambda_3_prev) / T - D)`` (0 on the first sample);
       ``u = Kp lambda_1 + Ki I + Kd D``, with the parameters of sample ``k``.
    3. ``phi = `` the output filter ``G_m y`` at ``k T`` (or ``y`` with
       ``feedback_sensitivity="output"``); ``theta_i -= T gamma_i e_m y_m / n`` and
       ``theta_fb += T gamma_fb e_m phi / n``, with ``n = alpha + y_m^2 + phi^2`` if
       ``normalised``, else 1; each clamped to ``[-parameter_limit, parameter_limit]``.
    4. The reference model advances with ``r`` held, the output filter with ``y`` held.

    Args (keyword-only):
        kp: proportional gain, N per output unit (m, m/s, rad or rad/s).
        ki: integral gain, N per output unit-second.
        kd: derivative gain, N per output unit per second.
        output_index: the measured output in ``[theta (rad), theta_dot (rad/s), x (m),
            x_dot (m/s)]``: 0, 1, 2 or 3.
        reference_model: :class:`ReferenceModel`; default zeta = 0.9, omega_n = 1.5 rad/s
            (:data:`DEFAULTS`).
        gamma_p, gamma_i, gamma_d: adaptation gains of theta_1..3, >= 0; 1/s when normalised,
            1/(s output unit^2) otherwise.
        gamma_feedback: adaptation gain of theta_fb, >= 0, same units.
        sample_time: T, s, > 0.
        derivative_filter_time: tf, s, >= 0 (0: raw difference).
        parameter_limit: bound on |theta|, >= 1 (the parameters start at 1).
        normalised: use the normalised MIT rule.
        normalisation_constant: alpha, (output unit)^2, > 0 (used when normalised).
        feedback_sensitivity: ``"filtered"`` (``phi = G_m y``, the default) or ``"output"``
            (``phi = y``), the sensitivity of the feedback parameter (module docstring).
        name: identifier; prefixes the signal names.

    Attributes (state, public for tests and inspection): ``theta1, theta2, theta3,
    theta_fb`` (dimensionless), ``integral`` (of lambda_2, output unit s), ``derivative``
    (filtered d lambda_3/dt, output unit/s), both held by ``pid`` (the :class:`PID` on the
    lambdas, which also holds ``kp, ki, kd``), ``model_output``, ``model_error`` and
    ``feedback_signal`` (``phi``) of the last sample (output unit). ``signals()`` reports the
    parameters *after* this sample's update, with this sample's ``y_m``, ``e_m`` and ``phi``:
    the difference of two consecutive logged parameters is exactly ``T`` times the rate
    computed from the later sample's signals (unless clamped).

    Raises:
        ValueError: naming the parameter and the value, for a bad argument, and from
            ``step`` for a non-finite reference or measurement (which would poison the
            adaptive parameters).
    """

    def __init__(
        self,
        *,
        kp: float,
        ki: float,
        kd: float,
        output_index: int,
        reference_model: ReferenceModel | None = None,
        gamma_p: float,
        gamma_i: float,
        gamma_d: float,
        gamma_feedback: float,
        sample_time: float = DEFAULTS.sample_time,
        derivative_filter_time: float = DEFAULTS.derivative_filter_time,
        parameter_limit: float = DEFAULTS.parameter_limit,
        normalised: bool = True,
        normalisation_constant: float = DEFAULTS.normalisation_constant,
        feedback_sensitivity: str = "filtered",
        name: str = "mrac",
    ) -> None:
        kp, ki, kd = check_finite("kp", kp), check_finite("ki", ki), check_finite("kd", kd)
        self.output_index = check_output_index(output_index)
        if reference_model is None:
            reference_model = ReferenceModel()
        if not isinstance(reference_model, ReferenceModel):
            raise ValueError(f"reference_model must be a ReferenceModel, got {reference_model!r}")
        self.reference_model = reference_model
        self.gamma_p = check_nonnegative("gamma_p", gamma_p)
        self.gamma_i = check_nonnegative("gamma_i", gamma_i)
        self.gamma_d = check_nonnegative("gamma_d", gamma_d)
        self.gamma_feedback = check_nonnegative("gamma_feedback", gamma_feedback)
        self.dt = check_positive("sample_time", sample_time)
        self.tf = check_nonnegative("derivative_filter_time", derivative_filter_time)
        limit = check_finite("parameter_limit", parameter_limit)
        if limit < 1.0:
            raise ValueError(f"parameter_limit must be >= 1 (the parameters start at 1), "
                             f"got {parameter_limit!r}")
        self.parameter_limit = limit
        if not isinstance(normalised, (bool, np.bool_)):
            raise ValueError(f"normalised must be True or False, got {normalised!r}")
        self.normalised = bool(normalised)
        self.normalisation_constant = check_positive("normalisation_constant", normalisation_constant)
        if feedback_sensitivity not in FEEDBACK_SENSITIVITIES:
            raise ValueError(f"feedback_sensitivity must be one of {', '.join(FEEDBACK_SENSITIVITIES)}, "
                             f"got {feedback_sensitivity!r}")
        self.feedback_sensitivity = feedback_sensitivity
        self._filtered = feedback_sensitivity == "filtered"
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be a non-empty string, got {name!r}")
        self.name = name
        self.signal_names = (f"{name}_theta1", f"{name}_theta2", f"{name}_theta3",
                             f"{name}_theta_fb", f"{name}_model_output", f"{name}_model_error",
                             f"{name}_feedback_signal")
        self.model = reference_model.discretise(self.dt)
        self.output_filter = reference_model.discretise(self.dt)
        # The PID of equation 15, on the lambdas: integral, derivative filter and first-sample
        # rule are PID's own (no output limit, so its anti-windup never acts).
        self.pid = PID(kp=kp, ki=ki, kd=kd, output_index=self.output_index, sample_time=self.dt,
                       derivative_filter_time=self.tf, name=f"{name}_pid")
        self.reset()

    # The gains and the PID state live in ``pid``; these keep AdaptivePID's own names.
    kp = property(lambda self: self.pid.kp, lambda self, v: setattr(self.pid, "kp", v),
                  doc="Proportional gain, N per output unit (that of ``pid``).")
    ki = property(lambda self: self.pid.ki, lambda self, v: setattr(self.pid, "ki", v),
                  doc="Integral gain, N per output unit-second (that of ``pid``).")
    kd = property(lambda self: self.pid.kd, lambda self, v: setattr(self.pid, "kd", v),
                  doc="Derivative gain, N per output unit per second (that of ``pid``).")
    integral = property(lambda self: self.pid.integral, lambda self, v: setattr(self.pid, "integral", v),
                        doc="Integral of lambda_2, output unit s (that of ``pid``).")
    derivative = property(lambda self: self.pid.derivative, lambda self, v: setattr(self.pid, "derivative", v),
                          doc="Filtered d lambda_3 / dt, output unit/s (that of ``pid``).")

    def reset(self) -> None:
        """Parameters back to 1, integral and derivative to 0, reference model at rest at 0."""
        self.theta1 = self.theta2 = self.theta3 = self.theta_fb = 1.0
        self.pid.reset()
        self.model.reset()
        self.output_filter.reset()
        self.model_output = 0.0
        self.model_error = 0.0
        self.feedback_signal = 0.0

    def step(self, reference: float, measured: float) -> float:
        """One sample with reference ``r`` and measured output ``y`` (output units); the force, N."""
        r = float(reference)
        y = float(measured)
        if not (math.isfinite(r) and math.isfinite(y)):
            raise ValueError(f"reference and measured must be finite, got reference={reference!r}, "
                             f"measured={measured!r}")
        dt = self.dt
        model = self.model
        ym = model.x1
        em = y - ym
        t1, t2, t3, tfb = self.theta1, self.theta2, self.theta3, self.theta_fb
        fb = tfb * y
        l1 = t1 * r - fb
        l2 = t2 * r - fb
        l3 = t3 * r - fb
        u = self.pid.update_terms(l1, l2, l3)
        # MIT rule, forward Euler, clamped
        phi = self.output_filter.x1 if self._filtered else y
        g_ff = em * ym
        g_fb = em * phi
        if self.normalised:
            alpha = self.normalisation_constant
            norm = alpha + ym * ym + phi * phi
            g_ff /= norm
            g_fb /= norm
        lim = self.parameter_limit
        if self.gamma_p:
            t1 = min(lim, max(-lim, t1 - dt * self.gamma_p * g_ff))
        if self.gamma_i:
            t2 = min(lim, max(-lim, t2 - dt * self.gamma_i * g_ff))
        if self.gamma_d:
            t3 = min(lim, max(-lim, t3 - dt * self.gamma_d * g_ff))
        if self.gamma_feedback:
            tfb = min(lim, max(-lim, tfb + dt * self.gamma_feedback * g_fb))
        self.theta1, self.theta2, self.theta3, self.theta_fb = t1, t2, t3, tfb
        self.model_output = ym
        self.model_error = em
        self.feedback_signal = phi
        model.step(r)
        if self._filtered:
            self.output_filter.step(y)
        return u

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        """The force on the cart, N: ``step(reference, state[output_index])`` (``t`` unused)."""
        return self.step(reference, state[self.output_index])

    def parameters(self) -> tuple[float, float, float, float]:
        """``(theta1, theta2, theta3, theta_fb)`` now."""
        return (self.theta1, self.theta2, self.theta3, self.theta_fb)

    def signals(self) -> tuple[float, ...]:
        """Values of ``signal_names``: the four parameters (after this sample's update), and
        this sample's ``y_m``, ``e_m`` and ``phi`` (output units)."""
        return (self.theta1, self.theta2, self.theta3, self.theta_fb, self.model_output, self.model_error,
                self.feedback_signal)

    def sample_times(self) -> tuple[float, ...]:
        """The sample times of its adaptation, its reference model and output filter (their
        zero-order holds) and its PID: all ``sample_time`` as built."""
        return (self.dt, self.model.sample_time, self.output_filter.sample_time) + tuple(self.pid.sample_times())

    def describe(self) -> dict:
        """Gains and settings (JSON-friendly)."""
        return {"name": self.name, "kp": self.kp, "ki": self.ki, "kd": self.kd,
                "output_index": self.output_index, "reference_model": self.reference_model.describe(),
                "gamma_p": self.gamma_p, "gamma_i": self.gamma_i, "gamma_d": self.gamma_d,
                "gamma_feedback": self.gamma_feedback, "sample_time": self.dt,
                "derivative_filter_time": self.tf, "parameter_limit": self.parameter_limit,
                "normalised": self.normalised, "normalisation_constant": self.normalisation_constant,
                "feedback_sensitivity": self.feedback_sensitivity}

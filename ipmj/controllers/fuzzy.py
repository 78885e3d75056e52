"""Fuzzy PI+D controller of section V.B of the paper (Mamdani, 7x7 rules).

The paper's fuzzy block takes two inputs, ``(P+I)(k)`` and the change of error ``Δe(k)``, and
one output ``u(k)``, each with the seven terms NB NM NS Z PS PM PB, triangles inside and
trapezoids at the ends (Fig. 5). It gives neither breakpoints, nor the rule table, nor the
scaling factors: this module picks them (see :class:`FuzzyDefaults`) and keeps them in one place.

Pieces, from data to control loop:

* ``ipmj.controllers.fuzzy_rules``: :class:`FuzzyTerm`, :class:`LinguisticVariable`,
  :class:`RuleBase`, the rule base as plain, frozen data; :func:`default_rule_base` builds the
  one used here, with the defaults of :class:`FuzzyDefaults`.
* ``ipmj.controllers.fuzzy_skfuzzy``: :class:`SkfuzzyEvaluator`, the same rule base evaluated
  by ``skfuzzy.control``, the reference the tests compare against (far too slow for the loop).
* ``ipmj.controllers.fuzzy_inference``: :class:`CompiledFuzzyInference`, an exact, closed-form
  reproduction of what the reference computes (to rounding), fast enough for the 1 kHz loop
  (``benchmarks/bench_fuzzy.py`` times both).
* here: :class:`FuzzyPIDController`, the controller protocol of the testbed around the compiled
  evaluator (and the names above, re-exported).

Everything lives on normalised universes: the controller multiplies its raw signals by the
input scaling factors, the evaluator saturates them to the universe, and the crisp output is
multiplied by the output scaling factor to give a force in N.
"""

from __future__ import annotations

import numpy as np

from ipmj.controllers.base import check_finite, check_output_index, check_positive
from ipmj.controllers.fuzzy_inference import CompiledFuzzyInference
from ipmj.controllers.fuzzy_skfuzzy import SkfuzzyEvaluator
from ipmj.controllers.fuzzy_rules import (
    DEFAULTS,
    TERM_LABELS,
    FuzzyDefaults,
    FuzzyTerm,
    LinguisticVariable,
    RuleBase,
    default_rule_base,
    diagonal_rule_table,
    evenly_spaced_terms,
)

__all__ = [
    "TERM_LABELS",
    "FuzzyTerm",
    "LinguisticVariable",
    "RuleBase",
    "FuzzyDefaults",
    "DEFAULTS",
    "evenly_spaced_terms",
    "diagonal_rule_table",
    "default_rule_base",
    "SkfuzzyEvaluator",
    "CompiledFuzzyInference",
    "FuzzyPIDController",
]

class FuzzyPIDController:
    """The paper's fuzzy PI+D (section V.B) on one measured output.

    Per call (one per sample, period ``sample_time``):

    * ``e(k) = reference - sign * state[output_index]``
    * ``I(k) = I(k-1) + e(k) T``  (advances exactly once per call; ``I = 0`` after reset)
    * ``(P+I)(k) = kp e(k) + ki I(k)``, in N
    * ``Δe(k) = kd (e(k) - e(k-1)) / T``, in N; 0 on the first call after reset (no kick)
    * ``u(k) = output_scale * F(pi_scale (P+I)(k), de_scale Δe(k))``, in N, where ``F`` is
      the compiled Mamdani evaluator, which saturates its inputs to the universe.

    Args (keyword-only):
        output_index: index into the state ``[theta (rad), theta_dot (rad/s), x (m),
            x_dot (m/s)]`` of the measured output: 2 cart position, 3 cart velocity,
            0 pendulum angle, 1 pendulum rate.
        sign: +1 or -1, multiplies the measurement (flips the loop's sense).
        kp, ki, kd: gains; the force units come out as N through the scaling factors.
        sample_time: T, s, > 0.
        pi_scale, de_scale: input scaling factors, 1/N, > 0.
        output_scale: output scaling factor, N, > 0.
        rule_base: rule base; default :func:`default_rule_base`.
        inference: a prebuilt :class:`CompiledFuzzyInference` to share (overrides rule_base).
        name: the controller's name for logs.
    Raises:
        ValueError: naming the parameter and the value, for a bad argument.
    """

    signal_names: tuple[str, ...] = ("fuzzy_pid_pi_input", "fuzzy_pid_de_input", "fuzzy_pid_u")
    """Logged signals: normalised (P+I) and Δe inputs before saturation (dimensionless),
    and the fuzzy force u (N)."""

    def __init__(self, *, output_index: int = DEFAULTS.output_index, sign: float = 1.0,
                 kp: float = DEFAULTS.kp, ki: float = DEFAULTS.ki, kd: float = DEFAULTS.kd,
                 sample_time: float = DEFAULTS.sample_time,
                 pi_scale: float = DEFAULTS.pi_scale, de_scale: float = DEFAULTS.de_scale,
                 output_scale: float = DEFAULTS.output_scale,
                 rule_base: RuleBase | None = None,
                 inference: CompiledFuzzyInference | None = None,
                 name: str = "fuzzy_pid") -> None:
        if sign not in (1, -1) or isinstance(sign, bool):
            raise ValueError(f"sign must be +1 or -1, got {sign!r}")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be a non-empty string, got {name!r}")
        self.name = name
        self.signal_names = (f"{name}_pi_input", f"{name}_de_input", f"{name}_u")
        self.output_index = check_output_index(output_index)
        self.sign = float(sign)
        self.kp = check_finite("kp", kp)
        self.ki = check_finite("ki", ki)
        self.kd = check_finite("kd", kd)
        self.sample_time = check_positive("sample_time", sample_time)
        self.pi_scale = check_positive("pi_scale", pi_scale)
        self.de_scale = check_positive("de_scale", de_scale)
        self.output_scale = check_positive("output_scale", output_scale)
        self.inference = inference if inference is not None else CompiledFuzzyInference(rule_base)
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the previous error; signals back to zero."""
        self.integral = 0.0  # ∫e dt, error units times s
        self._prev_error: float | None = None
        self._signals = (0.0, 0.0, 0.0)

    def update(self, e: float) -> float:
        """Advance one sample with the error ``e`` (output units) and return the force (N)."""
        T = self.sample_time
        self.integral += e * T
        prev = self._prev_error
        de = 0.0 if prev is None else (e - prev) / T
        self._prev_error = e
        pi_in = (self.kp * e + self.ki * self.integral) * self.pi_scale
        de_in = self.kd * de * self.de_scale
        u = self.output_scale * self.inference(pi_in, de_in)
        self._signals = (pi_in, de_in, u)
        return u

    def step(self, reference: float, measured: float) -> float:
        """One sample as a loop of a multi-loop controller: error ``reference - measured``."""
        return self.update(reference - measured)

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        """One sample of the controller.

        Args:
            t: time, s (unused: the controller is sampled, one call per period).
            state: shape (4,), ``[theta (rad), theta_dot (rad/s), x (m), x_dot (m/s)]``.
            reference: set point of the measured output, in its unit.
        Returns:
            The force on the cart, N.
        """
        return self.update(reference - self.sign * float(state[self.output_index]))

    def describe(self) -> dict:
        """Gains and scaling factors (JSON-friendly)."""
        return {"name": self.name, "output_index": self.output_index, "sign": self.sign,
                "kp": self.kp, "ki": self.ki, "kd": self.kd, "pi_scale": self.pi_scale,
                "de_scale": self.de_scale, "output_scale": self.output_scale}

    def signals(self) -> tuple[float, ...]:
        """Current values of ``signal_names``, same order."""
        return self._signals

    def sample_times(self) -> tuple[float, ...]:
        """``(sample_time,)``: its integral and difference assume that period (``ipmj.loop.simulation``
        refuses a run at another)."""
        return (self.sample_time,)

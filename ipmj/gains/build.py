"""Build any of ipmj's controllers for a task and configuration from a gain set.

The one place where gain data (``ipmj.gains.sets``) meets the control laws
(``ipmj.controllers``). Loop families get one loop per channel, joined by
``ipmj.controllers.pid.LoopSum`` with the configuration's sign (``loop_sign``); the angle loop
gets reference 0, the cart loop the task's (a loop on any output but the task's gets 0: the
``table2-velocity-loop`` reading's speed loop on the position task). LQR gets
``u = -K x + N r`` with equation (11)'s ``N`` (a position or balance task), or tracks the
velocity reference's state (velocity task); a K designed from Q and R uses the linearisation
of the design parameters, computed once per process for each (configuration, parameters, Q,
R) and task output. A reading of the paper
(``ipmj.paper.readings``) that changes a law, not the gains (the MIT rule's normaliser), is applied
here; one that changes the gains is in the gain set already (``ipmj.gains.sets.resolve``).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np

from ipmj.controllers.base import Controller
from ipmj.controllers.fuzzy import CompiledFuzzyInference, FuzzyPIDController
from ipmj.controllers.hybrid import HybridLoop
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.controllers.mrac import AdaptivePID, ReferenceModel
from ipmj.controllers.pid import PID, LoopSum, loop_sign
from ipmj.plant.equations import linearise
from ipmj.gains.sets import (
    FAMILIES, AdaptiveGains, FuzzyGains, GainSet, HybridGains, LoopGains, LQRGains, PIDGains,
)
from ipmj.plant.parameters import ACTUATOR_LIMIT, TABLE_I, CartPoleParams, check_configuration
from ipmj.paper.readings import DEFAULT_READING, check_reading, reading as get_reading
from ipmj.problem.tasks import OUTPUT_INDEX, task as get_task

__all__ = ["build_controller", "build_loop", "lqr_law", "shared_inference"]


@functools.lru_cache(maxsize=1)
def shared_inference() -> CompiledFuzzyInference:
    """One compiled evaluator of the default rule base, shared by every fuzzy loop (it is
    stateless, and building it once keeps controller construction cheap)."""
    return CompiledFuzzyInference()


@functools.lru_cache(maxsize=256)
def lqr_law(configuration: str, params: CartPoleParams, gains: LQRGains,
            output: str) -> tuple[tuple[float, ...], float | None]:
    """``(K, N)`` of an LQR for ``output`` (``position`` or ``velocity``): K (4,) as given or
    designed from Q and R on the linearisation of ``params``; N of equation (11), or None for
    the velocity (which has no N). Cached: the same numbers for the same arguments."""
    lin = linearise(params, configuration)
    k = np.asarray(gains.K, dtype=float) if gains.K is not None else lqr_design(lin, gains.Q_diag, gains.R).K
    n = None if output == "velocity" else reference_gain(lin, k, OUTPUT_INDEX[output])
    return tuple(float(v) for v in k), n


def build_loop(family: str, role: str, gains: LoopGains, *, sample_time: float = 0.001,
               normalised: bool = True):
    """One loop of ``family`` (``pid``, ``mrac``, ``fuzzy``, ``hybrid``) on channel ``role``
    with the family's record ``gains``; named ``{role}_{family}``. ``normalised``: the
    adaptive part's MIT rule (``AdaptivePID(normalised=...)``)."""
    index = OUTPUT_INDEX[role]
    name = f"{role}_{family}"
    if family == "pid" and isinstance(gains, PIDGains):
        return PID(kp=gains.kp, ki=gains.ki, kd=gains.kd, output_index=index, sample_time=sample_time, name=name)
    if family == "fuzzy" and isinstance(gains, FuzzyGains):
        return FuzzyPIDController(output_index=index, kp=gains.kp, ki=gains.ki, kd=gains.kd,
                                  pi_scale=gains.pi_scale, de_scale=gains.de_scale,
                                  output_scale=gains.output_scale, sample_time=sample_time, name=name,
                                  inference=shared_inference())
    if family == "mrac" and isinstance(gains, AdaptiveGains):
        return AdaptivePID(kp=gains.kp, ki=gains.ki, kd=gains.kd, output_index=index,
                           gamma_p=gains.gamma_p, gamma_i=gains.gamma_i, gamma_d=gains.gamma_d,
                           gamma_feedback=gains.gamma_feedback, sample_time=sample_time, name=name,
                           normalised=normalised,
                           reference_model=ReferenceModel(gains.reference_damping, gains.reference_frequency))
    if family == "hybrid" and isinstance(gains, HybridGains):
        return HybridLoop(build_loop("fuzzy", role, gains.fuzzy, sample_time=sample_time),
                          build_loop("mrac", role, gains.adaptive, sample_time=sample_time, normalised=normalised),
                          name=name)
    raise ValueError(f"no {family!r} loop from {gains!r}; loop families: pid, mrac, fuzzy, hybrid, "
                     "each with its record of ipmj.gains.sets")


def build_controller(
    family: str,
    gains: GainSet | Mapping[str, Any],
    *,
    task_name: str,
    configuration: str,
    params: CartPoleParams = TABLE_I,
    sample_time: float = 0.001,
    reading: str = DEFAULT_READING,
    force_limit: float = ACTUATOR_LIMIT,
) -> Controller:
    """A controller of ``family`` with ``gains`` for ``task_name`` on ``configuration``.

    ``family`` may be a plug-in spec (``ipmj.gains.plugins``): its factory is called with ``gains``
    (its parameters by name), ``params``, ``sample_time`` as ``control_period`` and
    ``force_limit`` (N, the plant's actuator limit, for a law that plans with it; the paper's
    families do not: the plant saturates their force).

    Args:
        gains: a :class:`~ipmj.gains.sets.GainSet`, or its JSON form (a run log's ``gains``).
        params: the parameters the controller is designed with (LQR's linearisation and
            N): the nominal Table I, also when the plant runs a parameter variation.
        sample_time: controller period, s.
        reading: a reading of ``ipmj.paper.readings.READINGS`` that applies to ``family`` and
            ``task_name`` (``ValueError`` otherwise): its law changes (the MIT rule's
            normaliser); its gain changes are ``gains``' (``ipmj.gains.sets.resolve``).
    """
    if family not in FAMILIES:  # a plug-in spec (ipmj.gains.plugins): its own factory, its gains by name
        from ipmj.gains.plugins import build

        get_task(task_name)
        check_configuration(configuration)
        if reading != DEFAULT_READING:
            raise ValueError(f"a reading of the paper applies only to its controllers, not to the plug-in {family!r}; "
                             f"got reading {reading!r}")
        return build(family, task=task_name, configuration=configuration, params=params, control_period=sample_time,
                     gains=gains, force_limit=force_limit)
    t = get_task(task_name)
    check_configuration(configuration)
    check_reading(reading, controller=family, task=task_name)
    if isinstance(gains, GainSet):
        if gains.family != family:
            raise ValueError(f"gain set is for {gains.family!r}, not {family!r}")
        gain_set = gains
    else:
        gain_set = GainSet.from_dict(gains, family=family)
    if family == "lqr":
        k, n = lqr_law(configuration, params, gain_set.lqr, t.output)
        if n is None:
            return LQRController(np.asarray(k), task_output="velocity", sample_time=sample_time)
        return LQRController(np.asarray(k), N=n, sample_time=sample_time)
    sign = loop_sign(configuration)
    normalised = get_reading(reading).normalised_mit_rule
    loops = [(build_loop(family, role, g, sample_time=sample_time, normalised=normalised), sign, role == t.output)
             for role, g in gain_set.channels.items()]
    return LoopSum(loops, name=family)

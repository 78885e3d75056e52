"""Build any of ipmj's controllers for a task and configuration from a gain set.

A gain set is JSON-friendly data (what ``ipmj tune`` writes and run logs record)::

    {"family": "pid",    "channels": {"angle": {"kp", "ki", "kd"}, "position": {...}}}
    {"family": "lqr",    "K": [4 numbers]}            or  {"family": "lqr", "Q_diag": [...], "R": r}
    {"family": "mrac",   "channels": {role: {"kp", "ki", "kd", "gamma_p", "gamma_i", "gamma_d", "gamma_feedback"}}}
    {"family": "fuzzy",  "channels": {role: {"kp", "ki", "kd", "pi_scale", "de_scale", "output_scale"}}}
    {"family": "hybrid", "channels": {role: {"fuzzy": {...fuzzy...}, "adaptive": {...mrac...}}}}

Channel roles are ``angle`` (pendulum angle, reference 0), ``position`` and ``velocity`` (the
task's reference). Which channels a task uses (``channels_for``): with the pendulum hanging,
VI.A's loops act on the cart alone (the paper's Fig. 3); every upright task, and VI.B in both
configurations, adds the angle loop (Fig. 4), since no loop on the cart alone can hold the
pendulum up (``ipmj assess``, erratum 6).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ipmj import paper
from ipmj.controllers import defaults
from ipmj.controllers.base import Controller
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.controllers.pid import PID, LoopSum, loop_sign
from ipmj.dynamics import linearise
from ipmj.params import TABLE_I, CartPoleParams, check_configuration
from ipmj.references import OUTPUT_INDEX, task as get_task

__all__ = ["FAMILIES", "GAIN_SETS", "channels_for", "paper_gains", "build_controller", "check_family"]

#: Controller families, in the order reports list them.
FAMILIES = ("hybrid", "lqr", "pid", "mrac", "fuzzy")
#: Gain sets (design.md).
GAIN_SETS = ("paper", "tuned")


def check_family(family: str) -> str:
    if family not in FAMILIES:
        raise ValueError(f"controller must be one of {', '.join(FAMILIES)}; got {family!r}")
    return family


def channels_for(task_name: str, configuration: str) -> tuple[str, ...]:
    """Channel roles of a loop controller for ``task_name`` on ``configuration``."""
    t = get_task(task_name)
    check_configuration(configuration)
    tracked = t.output  # position or velocity
    if task_name == "balance" or configuration == "upright":
        return ("angle", tracked)
    return (tracked,)


def _paper_pid_channels(task_name: str) -> dict[str, dict[str, float]]:
    """Tables II and III verbatim: VI.A has one loop on the cart, VI.B an angle and a position loop."""
    if task_name == "balance":
        return copy.deepcopy(paper.PID_TABLE_III)
    return {task_name: dict(paper.PID_TABLE_II[task_name])}


def paper_gains(family: str, task_name: str, configuration: str) -> dict[str, Any]:
    """The ``paper`` gain set: every number the paper gives, verbatim; the rest defaults.

    The paper prints loops for VI.A on the cart alone even where the pendulum is upright:
    they are kept as printed (and fall), never completed silently.
    """
    check_family(family)
    get_task(task_name)
    check_configuration(configuration)
    if family == "lqr":
        return {"family": "lqr", "K": list(paper.K_REPORTED)}
    pid = _paper_pid_channels(task_name)
    if family == "pid":
        return {"family": "pid", "channels": pid}
    if family == "mrac":
        return {"family": "mrac", "channels": {r: {**g, **defaults.MRAC_ADAPTATION} for r, g in pid.items()}}
    if family == "fuzzy":
        return {"family": "fuzzy", "channels": {r: {**g, **defaults.FUZZY_SCALING} for r, g in pid.items()}}
    return {
        "family": "hybrid",
        "channels": {
            r: {"fuzzy": {**g, **defaults.FUZZY_SCALING}, "adaptive": {**g, **defaults.MRAC_ADAPTATION}}
            for r, g in pid.items()
        },
    }


def _loop(kind: str, role: str, gains: dict[str, Any], sample_time: float):
    index = OUTPUT_INDEX[role]
    name = f"{role}_{kind}"
    if kind == "pid":
        return PID(kp=gains["kp"], ki=gains["ki"], kd=gains["kd"], output_index=index,
                   sample_time=sample_time, name=name)
    if kind == "fuzzy":
        from ipmj.controllers.fuzzy import FuzzyPIDController

        return FuzzyPIDController(output_index=index, kp=gains["kp"], ki=gains["ki"], kd=gains["kd"],
                                  pi_scale=gains["pi_scale"], de_scale=gains["de_scale"],
                                  output_scale=gains["output_scale"], sample_time=sample_time, name=name,
                                  inference=defaults.shared_inference())
    if kind == "mrac":
        from ipmj.controllers.mrac import AdaptivePID

        return AdaptivePID(kp=gains["kp"], ki=gains["ki"], kd=gains["kd"], output_index=index,
                           gamma_p=gains["gamma_p"], gamma_i=gains["gamma_i"], gamma_d=gains["gamma_d"],
                           gamma_feedback=gains["gamma_feedback"], sample_time=sample_time, name=name)
    if kind == "hybrid":
        from ipmj.controllers.hybrid import HybridLoop

        return HybridLoop(_loop("fuzzy", role, gains["fuzzy"], sample_time),
                          _loop("mrac", role, gains["adaptive"], sample_time), name=name)
    raise ValueError(f"unknown loop kind {kind!r}")


def build_controller(
    family: str,
    gains: dict[str, Any],
    *,
    task_name: str,
    configuration: str,
    params: CartPoleParams = TABLE_I,
    sample_time: float = 0.001,
) -> Controller:
    """A controller of ``family`` with ``gains`` for ``task_name`` on ``configuration``.

    ``params`` are the parameters the controller is designed with (LQR's linearisation and
    N): the nominal Table I, also when the plant runs a parameter variation.
    """
    check_family(family)
    t = get_task(task_name)
    check_configuration(configuration)
    if gains.get("family", family) != family:
        raise ValueError(f"gain set is for {gains.get('family')!r}, not {family!r}")
    if family == "lqr":
        lin = linearise(params, configuration)
        if "K" in gains:
            k = np.asarray(gains["K"], dtype=float)
        else:
            k = lqr_design(lin, gains["Q_diag"], gains["R"]).K
        if t.output == "velocity":
            return LQRController(k, task_output="velocity", sample_time=sample_time)
        return LQRController(k, N=reference_gain(lin, k, OUTPUT_INDEX[t.output]), sample_time=sample_time)
    channels = gains["channels"]
    sign = loop_sign(configuration)
    loops = []
    for role, g in channels.items():
        if role not in OUTPUT_INDEX:
            raise ValueError(f"unknown channel {role!r}; allowed: {', '.join(OUTPUT_INDEX)}")
        loops.append((_loop(family, role, g, sample_time), sign, role != "angle"))
    return LoopSum(loops, name=family)

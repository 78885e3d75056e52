"""What one search tunes: the free parameters of a family, their bounds and initial guess.

A :class:`TuningProblem` holds the gain data of its initial guess (the JSON form of an
``ipmj.gains.sets.GainSet``) and one :class:`Parameter` per free number in it. The optimizer
sees a point ``u`` of the box ``[0, UNIT]^n``: coordinate ``i`` is the logarithm of parameter
``i`` mapped linearly from ``[log lower, log upper]`` onto ``[0, UNIT]``, so that every
coordinate has the same range (CMA-ES's one step size fits all) and no gain can reach zero or
change sign (each loop keeps the sign ``ipmj.gains.sets.channels_for`` documents).

Free parameters (the choices are the package docstring's, ``ipmj.tuning``):

- ``pid``: kp, ki, kd per channel.
- ``lqr``: the four diagonal weights of Q, over eight decades (K grows as their square root:
  four decades of gain, as the loop families'); R stays at the paper's 1.5 (scaling Q and R
  together leaves K unchanged, so a free R would only add a direction the cost cannot see).
- ``mrac``: kp, ki, kd, gamma_p, gamma_i, gamma_d and gamma_feedback per channel, and the
  reference model: one per controller, as equation (13) has one ``G_m``, set in every channel.
  It is searched as its damping and its settling time (``reference_settling_time``, ``4 /``
  the decay rate of its slowest pole, s; the natural frequency follows from the two), the
  settling time at most half the tuning horizon (``reference_settling_bounds``): the MIT rule
  drives the loop toward ``y_m``, so a reference model still moving at the end of the runs
  moves the loop after them where the cost cannot see it. (Searched as a natural frequency
  down to 0.1 rad/s, the hybrid's upright position search found a reference model settling in
  about 90 s: its cart looked settled at 6 s and was 26 mm off at the table's 30 s. With its
  position channel's adaptation off the cart held 0.3 m.) On the angle channel (reference 0, so the
  reference model stays at rest, ``y_m = 0``, and the feed-forward updates
  ``-gamma_i e_m y_m`` are zero) the three feed-forward gammas act on nothing and stay at the
  ``paper`` set's values; its reference model still filters the output for the feedback
  sensitivity (``phi = G_m y``).
- ``fuzzy``: kp, ki, kd and the output scale per channel; the input scales follow as
  ``1 / output_scale``. The fuzzy map's inputs are ``pi_scale (kp e + ki I)`` and
  ``de_scale kd de``, so the input scales are redundant with the gains: tying them loses no
  controller and removes two directions the cost cannot see.
- ``hybrid``: the fuzzy part's four and the adaptive part's adaptation gains and reference
  model (as ``mrac``, the angle channel's feed-forward gammas excepted); the adaptive part's
  kp, ki, kd are the fuzzy part's (equation 20 sums a fuzzy PI+D and an adaptive PID of one
  set of PID gains, as the paper's tables print one set per loop).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ipmj.paper import printed as paper
from ipmj.controllers.lqr import lqr_design
from ipmj.plant.equations import linearise
from ipmj.gains.sets import (
    FAMILIES, MRAC_ADAPTATION, AdaptiveGains, FuzzyGains, GainSet, HybridGains, LQRGains, PIDGains, channels_for,
)
from ipmj.plant.parameters import TABLE_I, check_configuration
from ipmj.problem.tasks import SWINGUP, check_task_configuration, task as get_task
from ipmj.tuning.cost import horizon_for

__all__ = ["Parameter", "TuningProblem", "problem", "UNIT", "GAIN_RANGE", "INITIAL_KI", "BOUNDS",
           "REFERENCE_SETTLING_MIN", "REFERENCE_SETTLING_FRACTION", "slowest_decay", "reference_settling_time",
           "reference_frequency", "reference_settling_bounds"]

#: Width of every search coordinate (CMA-ES's documentation suggests a box of about [0, 10]).
UNIT = 10.0
#: Bounds of the PID-like gains (kp, ki, kd): the initial guess times 1/GAIN_RANGE to
#: GAIN_RANGE (four decades in all); LQR's Q weights: times 1/GAIN_RANGE^2 to GAIN_RANGE^2.
GAIN_RANGE = 100.0
#: Initial integral gain of every position or angle loop.
INITIAL_KI = 0.5
#: Bounds of the other free parameters, (lower, upper), in their units: the fuzzy output scale
#: (N; 1 N to 20 times the 20 N actuator limit), the adaptation gains (1/s; 1e-4 is the
#: adaptation all but off, 20 well past where the MIT rule oscillates on the tests' plant), the
#: reference model's damping (0.3 to 3); its settling time's bounds are ``reference_settling_bounds``.
BOUNDS: dict[str, tuple[float, float]] = {
    "output_scale": (1.0, 400.0),
    "gamma_p": (1e-4, 20.0), "gamma_i": (1e-4, 20.0), "gamma_d": (1e-4, 20.0), "gamma_feedback": (1e-4, 20.0),
    "reference_damping": (0.3, 3.0),
}
#: Shortest settling time of the reference model, s (100 control ticks).
REFERENCE_SETTLING_MIN = 0.1
#: Longest settling time of the reference model, as a fraction of the tuning horizon: it has
#: settled by mid-run, and the second half of every run shows where the adaptation holds the loop.
REFERENCE_SETTLING_FRACTION = 0.5
_FEEDFORWARD = ("gamma_p", "gamma_i", "gamma_d")
#: The search coordinate of the reference model's speed; the gain data hold its natural frequency.
_SETTLING = "reference_settling_time"


def slowest_decay(damping: float) -> float:
    """The decay rate of the slowest pole of ``omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)``
    per unit ``omega_n``: ``zeta`` up to critical damping, ``zeta - sqrt(zeta^2 - 1)`` beyond
    (an overdamped model is as slow as its slower real pole)."""
    return damping if damping <= 1.0 else damping - math.sqrt(damping * damping - 1.0)


def reference_settling_time(damping: float, frequency: float) -> float:
    """The reference model's 2% settling time from its slowest pole, ``4 / (omega_n
    slowest_decay(zeta))``, s (``frequency``: omega_n, rad/s)."""
    return 4.0 / (frequency * slowest_decay(damping))


def reference_frequency(damping: float, settling_time: float) -> float:
    """The natural frequency, rad/s, of the reference model of ``damping`` that settles in
    ``settling_time`` s (the inverse of ``reference_settling_time``)."""
    return 4.0 / (settling_time * slowest_decay(damping))


def reference_settling_bounds(horizon: float) -> tuple[float, float]:
    """Bounds of the reference model's settling time in a search whose runs last ``horizon`` s:
    ``REFERENCE_SETTLING_MIN`` to ``REFERENCE_SETTLING_FRACTION * horizon``."""
    return REFERENCE_SETTLING_MIN, REFERENCE_SETTLING_FRACTION * float(horizon)


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One free number of a gain set.

    Attributes:
        path: keys into the gain data, e.g. ``("channels", "angle", "kp")`` or ``("Q_diag", 2)``.
        lower, upper: bounds, 0 < lower < upper, in the parameter's unit (on the ``linear``
            scale any finite lower < upper).
        tied: further paths that take the same value (the one reference model of a controller).
        scale: ``log`` (the coordinate is the logarithm of the value; every built-in
            parameter) or ``linear`` (the value itself: a plug-in may declare it).
        integer: the value is rounded to a whole number (an ``int``; a plug-in's horizon).
    """

    path: tuple
    lower: float
    upper: float
    tied: tuple = ()
    scale: str = "log"
    integer: bool = False

    def __post_init__(self) -> None:
        if self.scale == "linear":
            if not -math.inf < self.lower < self.upper < math.inf:
                raise ValueError(f"parameter {self.name} needs finite lower < upper, got {self.lower!r}, {self.upper!r}")
        elif self.scale != "log":
            raise ValueError(f"parameter {self.name}: scale must be log or linear, got {self.scale!r}")
        elif not 0 < self.lower < self.upper < math.inf:
            raise ValueError(f"parameter {self.name} needs 0 < lower < upper, got {self.lower!r}, {self.upper!r}")

    @property
    def name(self) -> str:
        """The path joined by dots: ``channels.angle.kp``."""
        return ".".join(str(k) for k in self.path)

    def to_unit(self, value: float) -> float:
        """``value`` (clipped to the bounds) as a coordinate in [0, UNIT]."""
        if self.scale == "linear":
            v = min(max(float(value), self.lower), self.upper)
            return UNIT * (v - self.lower) / (self.upper - self.lower)
        lo, hi = math.log(self.lower), math.log(self.upper)
        v = min(max(math.log(value), lo), hi)
        return UNIT * (v - lo) / (hi - lo)

    def from_unit(self, u: float) -> float:
        """The parameter value at coordinate ``u`` (clipped to [0, UNIT]; rounded, an ``int``,
        where ``integer``)."""
        w = min(max(float(u), 0.0), UNIT) / UNIT
        if self.scale == "linear":
            value = self.lower + (self.upper - self.lower) * w
        else:
            lo, hi = math.log(self.lower), math.log(self.upper)
            value = math.exp(lo + (hi - lo) * w)
        if self.integer:
            return int(min(max(round(value), math.ceil(self.lower)), math.floor(self.upper)))
        return value


@dataclasses.dataclass
class TuningProblem:
    """A search: the free parameters (paths into the gain data) and how to build gains.

    Attributes:
        family, configuration, task: what is tuned.
        template: gain data with the initial values (the JSON form of a ``GainSet``).
        parameters: the free parameters, in the order of the search coordinates.
    """

    family: str
    configuration: str
    task: str
    template: dict[str, Any]
    parameters: tuple[Parameter, ...]

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def initial(self) -> np.ndarray:
        """The initial guess as a point of [0, UNIT]^n (shape (n,))."""
        return self.point(self.template)

    def point(self, gains: dict[str, Any]) -> np.ndarray:
        """The point of [0, UNIT]^n (shape (n,)) of gain data ``gains`` (values clipped to the bounds)."""
        return np.array([p.to_unit(_value(gains, p.path)) for p in self.parameters])

    def gains(self, u: Sequence[float]) -> dict[str, Any]:
        """The gain data at the point ``u`` (shape (n,)), ties applied (module docstring)."""
        if len(u) != self.dimension:
            raise ValueError(f"u must have {self.dimension} coordinates (one per free parameter), got {len(u)}")
        g = copy.deepcopy(self.template)
        for p, value in zip(self.parameters, u):
            for path in (p.path, *p.tied):
                _set(g, path, p.from_unit(value))
        for ch in g.get("channels", {}).values():  # the reference model's settling time as its frequency
            adaptive = ch.get("adaptive", ch)
            if _SETTLING in adaptive:
                adaptive["reference_frequency"] = reference_frequency(adaptive["reference_damping"],
                                                                      adaptive.pop(_SETTLING))
        if self.family in ("fuzzy", "hybrid"):
            for ch in g["channels"].values():
                fz = ch["fuzzy"] if self.family == "hybrid" else ch
                fz["pi_scale"] = fz["de_scale"] = 1.0 / fz["output_scale"]
                if self.family == "hybrid":
                    for name in ("kp", "ki", "kd"):
                        ch["adaptive"][name] = fz[name]
        return g


def _get(d, path):
    for key in path:
        d = d[key]
    return d


def _value(gains, path):
    """The value at ``path``; the reference model's settling time from its damping and frequency."""
    if path[-1] == _SETTLING:
        model = _get(gains, path[:-1])
        return reference_settling_time(model["reference_damping"], model["reference_frequency"])
    return _get(gains, path)


def _set(d, path, value):
    for key in path[:-1]:
        d = d[key]
    d[path[-1]] = value


def _lqr_k(configuration: str) -> np.ndarray:
    lin = linearise(TABLE_I, configuration)
    return np.abs(lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R).K)


def _initial_pid(role: str, k: np.ndarray) -> PIDGains:
    """Initial PID gains of a channel from the LQR gain of the configuration's linearisation:
    angle kp, kd from K[0], K[1]; position kp, kd from K[2], K[3]; velocity kp, ki from K[3], K[2]."""
    if role == "angle":
        return PIDGains(kp=float(k[0]), ki=INITIAL_KI, kd=float(k[1]))
    if role == "position":
        return PIDGains(kp=float(k[2]), ki=INITIAL_KI, kd=float(k[3]))
    return PIDGains(kp=float(k[3]), ki=float(k[2]), kd=0.1)  # velocity: ki acts on position


def _gain_parameters(prefix: tuple, pid: PIDGains) -> list[Parameter]:
    return [Parameter(prefix + (name,), v / GAIN_RANGE, v * GAIN_RANGE)
            for name, v in (("kp", pid.kp), ("ki", pid.ki), ("kd", pid.kd))]


def _adaptive_parameters(prefix: tuple, role: str, roles: tuple[str, ...], horizon: float) -> list[Parameter]:
    """The adaptation gains of channel ``role`` (its feed-forward ones unless it is the angle
    channel) and, on the tracked channel, the controller's one reference model (damping and
    settling time, within ``reference_settling_bounds(horizon)``), tied into the angle
    channel's (equation 13 has one ``G_m``)."""
    names = [n for n in (*_FEEDFORWARD, "gamma_feedback") if role != "angle" or n not in _FEEDFORWARD]
    out = [Parameter(prefix + (n,), *BOUNDS[n]) for n in names]
    if role != "angle":
        others = [prefix[:1] + (r,) + prefix[2:] for r in roles if r != role]
        bounds = {"reference_damping": BOUNDS["reference_damping"], _SETTLING: reference_settling_bounds(horizon)}
        out += [Parameter(prefix + (n,), *bounds[n], tied=tuple(o + (n,) for o in others)) for n in bounds]
    return out


def _plugin_problem(spec: str, configuration: str, task: str) -> TuningProblem:
    """The search of a plug-in (``ipmj.gains.plugins``): one coordinate per declared parameter."""
    from ipmj.gains.plugins import PluginError, tunable_parameters

    space = tunable_parameters(spec, task=task, configuration=configuration)
    if not space:
        raise PluginError(f"controller spec {spec!r} declares no tunable parameters (tunable_parameters: a sequence "
                          "of ipmj.gains.plugins.Tunable): nothing to tune")
    template = {t.name: t.default for t in space}
    params = tuple(Parameter((t.name,), t.lower, t.upper, scale=t.scale, integer=t.integer) for t in space)
    return TuningProblem(spec, configuration, task, template, params)


def problem(family: str, configuration: str, task: str, *, horizon: float | None = None) -> TuningProblem:
    """The tuning problem of one family, configuration and task (module docstring); ``horizon``:
    s, of the search's runs (default ``ipmj.tuning.cost.horizon_for``), which bounds the
    reference model's settling time. ``family`` may be a plug-in spec: its declared tunable
    parameters (``ipmj.gains.plugins.Tunable``) on their scales, from their defaults. The swing-up is
    tuned upright only, and for a plug-in only (``ValueError``, one line, otherwise)."""
    check_configuration(configuration)
    get_task(task)
    if task == SWINGUP.name:
        check_task_configuration(task, configuration)
        if family in FAMILIES:
            raise ValueError(f"controller for the task {task!r} must be a plug-in spec (the swing-up's own: energy, "
                             f"energy-FAMILY): it is beyond the paper, whose families do not run it; got {family!r}")
    if family not in FAMILIES:
        return _plugin_problem(family, configuration, task)
    if horizon is None:
        horizon = horizon_for(task, configuration)
    k = _lqr_k(configuration)
    if family == "lqr":
        template = GainSet("lqr", lqr=LQRGains(Q_diag=paper.LQR_Q_DIAG, R=paper.LQR_R)).as_dict()
        # K grows as the square root of Q: Q's range is GAIN_RANGE squared, so that K spans the
        # loop families' four decades of gain.
        params = [Parameter(("Q_diag", i), q / GAIN_RANGE**2, q * GAIN_RANGE**2)
                  for i, q in enumerate(paper.LQR_Q_DIAG)]
        return TuningProblem(family, configuration, task, template, tuple(params))
    channels: dict[str, Any] = {}
    params = []
    roles = channels_for(task, configuration)
    for role in roles:
        pid = _initial_pid(role, k)
        adaptive = AdaptiveGains.from_pid(pid, MRAC_ADAPTATION)
        if family == "pid":
            channels[role] = pid
            params += _gain_parameters(("channels", role), pid)
        elif family == "mrac":
            channels[role] = adaptive
            params += _gain_parameters(("channels", role), pid)
            params += _adaptive_parameters(("channels", role), role, roles, horizon)
        elif family == "fuzzy":
            channels[role] = FuzzyGains.from_pid(pid)
            params += _gain_parameters(("channels", role), pid)
            params.append(Parameter(("channels", role, "output_scale"), *BOUNDS["output_scale"]))
        else:
            channels[role] = HybridGains(FuzzyGains.from_pid(pid), adaptive)
            params += _gain_parameters(("channels", role, "fuzzy"), pid)
            params.append(Parameter(("channels", role, "fuzzy", "output_scale"), *BOUNDS["output_scale"]))
            params += _adaptive_parameters(("channels", role, "adaptive"), role, roles, horizon)
    template = GainSet(family, channels).as_dict()
    return TuningProblem(family, configuration, task, template, tuple(params))

"""Gain records: the typed, frozen records of one controller's gains, per family.

:class:`GainSet` is the family and, per channel role, one record (:class:`PIDGains`,
:class:`AdaptiveGains`, :class:`FuzzyGains`, :class:`HybridGains`), or for LQR one
:class:`LQRGains`; ``GainSet.from_dict`` validates the JSON form (``ipmj.gains.sets``' module
docstring) and ``GainSet.as_dict`` writes it back exactly. Which gain set a run gets (``paper``,
``design``, ``tuned``) is ``ipmj.gains.sets``'; these are only the records, re-exported there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

from ipmj.controllers.base import check_finite, check_nonnegative, check_positive
from ipmj.controllers.fuzzy import DEFAULTS as FUZZY_DEFAULTS
from ipmj.controllers.mrac import DEFAULTS as MRAC_DEFAULTS
from ipmj.problem.tasks import OUTPUT_INDEX

__all__ = [
    "FAMILIES", "BEYOND_PAPER", "SWINGUP_TUNED", "SHARED_GAINS", "PIDGains", "AdaptiveGains", "FuzzyGains",
    "HybridGains", "LQRGains", "GainSet",
    "LoopGains", "CHANNEL_RECORDS", "FUZZY_SCALING", "MRAC_ADAPTATION", "check_family",
]

#: Controller families, in the order reports list them.
FAMILIES = ("hybrid", "lqr", "pid", "mrac", "fuzzy")
#: ipmj's own controllers beyond the paper's families: plug-ins that ipmj itself registers
#: (entry points of ``ipmj.gains.plugins``), whose tuned gains ship in ipmj's tuned-gains file. A run
#: of one gets those unless told, ``ipmj tune`` tunes them with the families, and the
#: reproduction gives each a row in every table and a section of its own. Not part of the
#: paper's claims. The MPC (``ipmj.mpc``) and the trajectory tracker (``ipmj.trajectory``).
BEYOND_PAPER = ("mpc", "trajectory")
#: The swing-up's catches (``ipmj.swingup``, ``--catch``) and their registered names.
#: The catching controllers ``--catch`` takes: the paper's five families and ipmj's MPC.
CATCHES = ("lqr", "pid", "mrac", "fuzzy", "hybrid", "mpc")
#: The default catch: the tuned upright-balance LQR.
DEFAULT_CATCH = "lqr"
#: The registered name of the energy controller with each catch.
CATCH_SPECS = {c: "energy" if c == DEFAULT_CATCH else f"energy-{c}" for c in CATCHES}


def spec_with_catch(catch: str) -> str:
    """The controller spec of the energy controller catching with ``catch`` (``CATCHES``);
    ``ValueError`` (one line) naming the choices otherwise."""
    if catch not in CATCH_SPECS:
        raise ValueError(f"catch must be one of {', '.join(CATCHES)}; got {catch!r}")
    return CATCH_SPECS[catch]


#: ipmj's own swing-up controller (``ipmj.swingup``, issue 47), tuned on the swing-up alone
#: (``ipmj tune --controllers energy --configurations upright --tasks swingup``): its tuned gains
#: ship in ipmj's tuned-gains file and a run of it gets them unless told, as a ``BEYOND_PAPER``
#: controller does; it is no row of the paper's tables, whose tasks are not its task.
SWINGUP_TUNED = ("energy",)
#: Plug-ins that run another's tuned gains where the tuned-gains file has none of their own:
#: the energy controller with another catch (``energy-FAMILY``, ``ipmj.swingup``) pumps with
#: ``energy``'s (one law, one set of pump parameters; the catch keeps its own tuned gains), where
#: they swing it up at least as well as the defaults: the PID, MRAC, fuzzy and MPC catches, each
#: sooner. Not the hybrid catch: it swings up nominally with neither, and under the paper's noise
#: on fewer seeds with the tuned pump (docs/controllers.md); it runs the defaults unless tuned
#: itself (``ipmj tune --controllers energy-hybrid``).
SHARED_GAINS: Mapping[str, str] = MappingProxyType({spec: "energy" for catch, spec in CATCH_SPECS.items()
                                                   if catch not in ("lqr", "hybrid")})

#: Input and output scaling factors of every fuzzy loop in the ``paper`` gain set (see
#: FuzzyDefaults for why: the universe edge is a 20 N action, about 1.5 (M+m) g).
FUZZY_SCALING: Mapping[str, float] = MappingProxyType({
    "pi_scale": FUZZY_DEFAULTS.pi_scale,
    "de_scale": FUZZY_DEFAULTS.de_scale,
    "output_scale": FUZZY_DEFAULTS.output_scale,
})

#: MIT-rule adaptation gains of every adaptive loop in the ``paper`` gain set, 1/s. Small: the
#: adaptation is meant to trim the PID over tens of seconds, not to fight it (the reference
#: model and the normalisation are ``ipmj.controllers.mrac``'s defaults).
MRAC_ADAPTATION: Mapping[str, float] = MappingProxyType(
    {"gamma_p": 0.05, "gamma_i": 0.05, "gamma_d": 0.05, "gamma_feedback": 0.05})


def check_family(family: str) -> str:
    """``family`` if it is one of ``FAMILIES``, else ``ValueError`` listing them."""
    if family not in FAMILIES:
        raise ValueError(f"controller must be one of {', '.join(FAMILIES)}; got {family!r}")
    return family


def _fields_of(data: Any, cls: type, where: str) -> dict[str, Any]:
    """The entries of ``data`` for ``cls``'s fields, or ``ValueError`` naming what is wrong."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must be a mapping with keys {', '.join(names)}, got {data!r}")
    unknown = [k for k in data if k not in names]
    if unknown:
        raise ValueError(f"{where} has unknown field {unknown[0]!r}; allowed: {', '.join(names)}")
    # Fields with a default (the reference model of AdaptiveGains) may be left out.
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in data and f.default is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{where} is missing {', '.join(missing)} (needs {', '.join(names)})")
    return dict(data)


def _build(cls, data: Any, where: str):
    """``cls(**data)`` with every field checked; errors prefixed with ``where``."""
    fields = _fields_of(data, cls, where)
    try:
        return cls(**fields)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


class _Record:
    """Shared code of the loop records: per-field checks and the JSON form."""

    #: field name -> checker (``check_finite``, ``check_positive`` or ``check_nonnegative``).
    CHECKS: ClassVar[dict[str, Any]] = {}

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, self.CHECKS.get(f.name, check_finite)(f.name, getattr(self, f.name)))

    def as_dict(self) -> dict[str, float]:
        """The record as JSON-friendly data, fields in declaration order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str | None = None):
        """The record of ``data`` (exactly the record's fields), or ``ValueError`` naming the field."""
        return _build(cls, data, where or cls.__name__)


@dataclasses.dataclass(frozen=True)
class PIDGains(_Record):
    """One PID loop: ``kp`` (N per output unit), ``ki`` (N per output unit-second), ``kd``
    (N per output unit per second); finite."""

    kp: float
    ki: float
    kd: float


@dataclasses.dataclass(frozen=True)
class AdaptiveGains(_Record):
    """One MIT-rule adaptive PID loop: the PID gains (as :class:`PIDGains`), the adaptation
    gains ``gamma_p, gamma_i, gamma_d, gamma_feedback`` (1/s, normalised MIT rule), >= 0, and
    the reference model of equation (13): ``reference_damping`` zeta (dimensionless) and
    ``reference_frequency`` omega_n (rad/s), > 0, optional in the JSON form (default
    ``ipmj.controllers.mrac.DEFAULTS``'s, which every gain set had before they could be set)."""

    kp: float
    ki: float
    kd: float
    gamma_p: float
    gamma_i: float
    gamma_d: float
    gamma_feedback: float
    reference_damping: float = MRAC_DEFAULTS.damping
    reference_frequency: float = MRAC_DEFAULTS.natural_frequency

    CHECKS: ClassVar[dict[str, Any]] = {
        **{g: check_nonnegative for g in ("gamma_p", "gamma_i", "gamma_d", "gamma_feedback")},
        "reference_damping": check_positive, "reference_frequency": check_positive}

    @classmethod
    def from_pid(cls, pid: PIDGains, adaptation: Mapping[str, float] = MRAC_ADAPTATION) -> "AdaptiveGains":
        """``pid``'s gains with the adaptation gains ``adaptation`` (default: the paper set's)."""
        return cls(pid.kp, pid.ki, pid.kd, **adaptation)


@dataclasses.dataclass(frozen=True)
class FuzzyGains(_Record):
    """One fuzzy PI+D loop: the PID gains, the input scaling factors ``pi_scale`` and
    ``de_scale`` (1/N) and the output scaling factor ``output_scale`` (N), > 0."""

    kp: float
    ki: float
    kd: float
    pi_scale: float
    de_scale: float
    output_scale: float

    CHECKS: ClassVar[dict[str, Any]] = {s: check_positive for s in ("pi_scale", "de_scale", "output_scale")}

    @classmethod
    def from_pid(cls, pid: PIDGains, scaling: Mapping[str, float] = FUZZY_SCALING) -> "FuzzyGains":
        """``pid``'s gains with the scaling factors ``scaling`` (default: the paper set's)."""
        return cls(pid.kp, pid.ki, pid.kd, **scaling)


@dataclasses.dataclass(frozen=True)
class HybridGains:
    """One hybrid loop of equation (20): its fuzzy PI+D part and its adaptive PID part."""

    fuzzy: FuzzyGains
    adaptive: AdaptiveGains

    def __post_init__(self) -> None:
        for name, cls in (("fuzzy", FuzzyGains), ("adaptive", AdaptiveGains)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {"fuzzy": self.fuzzy.as_dict(), "adaptive": self.adaptive.as_dict()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "HybridGains") -> "HybridGains":
        fields = _fields_of(data, cls, where)
        return cls(FuzzyGains.from_dict(fields["fuzzy"], f"{where}.fuzzy"),
                   AdaptiveGains.from_dict(fields["adaptive"], f"{where}.adaptive"))


def _numbers(name: str, values: Any, n: int, check) -> tuple[float, ...]:
    if isinstance(values, (str, bytes, Mapping)) or not hasattr(values, "__len__") or len(values) != n:
        raise ValueError(f"{name} must be {n} numbers, got {values!r}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(values))


@dataclasses.dataclass(frozen=True)
class LQRGains:
    """An LQR gain set: either the gain ``K`` itself (4 finite numbers, ``u = -K x``), or the
    weights it is designed from, ``Q_diag`` (4 numbers >= 0, the diagonal of Q) and ``R`` (> 0).
    """

    K: tuple[float, ...] | None = None
    Q_diag: tuple[float, ...] | None = None
    R: float | None = None

    def __post_init__(self) -> None:
        if self.K is not None:
            if self.Q_diag is not None or self.R is not None:
                raise ValueError(f"an LQR gain set has either K or Q_diag and R, not both; got {self!r}")
            object.__setattr__(self, "K", _numbers("K", self.K, 4, check_finite))
        elif self.Q_diag is None or self.R is None:
            raise ValueError(f"an LQR gain set needs K, or Q_diag and R; got {self!r}")
        else:
            object.__setattr__(self, "Q_diag", _numbers("Q_diag", self.Q_diag, 4, check_nonnegative))
            object.__setattr__(self, "R", check_positive("R", self.R))

    def as_dict(self) -> dict[str, Any]:
        if self.K is not None:
            return {"K": list(self.K)}
        return {"Q_diag": list(self.Q_diag), "R": self.R}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "LQRGains") -> "LQRGains":
        if not isinstance(data, Mapping):
            raise ValueError(f"{where} must be a mapping with K, or Q_diag and R; got {data!r}")
        unknown = [k for k in data if k not in ("K", "Q_diag", "R")]
        if unknown:
            raise ValueError(f"{where} has unknown field {unknown[0]!r}; allowed: K, or Q_diag and R")
        try:
            return cls(**data)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None


#: The record of one loop, whatever its family.
LoopGains = PIDGains | AdaptiveGains | FuzzyGains | HybridGains

#: The record of one channel, per loop family.
CHANNEL_RECORDS: Mapping[str, type] = MappingProxyType(
    {"pid": PIDGains, "mrac": AdaptiveGains, "fuzzy": FuzzyGains, "hybrid": HybridGains})


@dataclasses.dataclass(frozen=True)
class GainSet:
    """The gains of one controller of ``family``.

    Attributes:
        family: one of ``FAMILIES``.
        channels: loop families: role (``angle``, ``position``, ``velocity``) -> the family's
            record, in the order the loops are summed (read-only mapping); empty for LQR.
        lqr: LQR: its :class:`LQRGains`; None for the loop families.
    """

    family: str
    channels: Mapping[str, LoopGains] = dataclasses.field(default_factory=lambda: MappingProxyType({}))
    lqr: LQRGains | None = None

    def __post_init__(self) -> None:
        check_family(self.family)
        if self.family == "lqr":
            if not isinstance(self.lqr, LQRGains) or self.channels:
                raise ValueError(f"an lqr gain set needs lqr=LQRGains(...) and no channels; got {self!r}")
            return
        if self.lqr is not None:
            raise ValueError(f"a {self.family} gain set has channels, not lqr gains; got lqr={self.lqr!r}")
        if not isinstance(self.channels, Mapping) or not self.channels:
            raise ValueError(f"a {self.family} gain set needs channels (role -> gains), got {self.channels!r}")
        record = CHANNEL_RECORDS[self.family]
        for role, gains in self.channels.items():
            if role not in OUTPUT_INDEX:
                raise ValueError(f"unknown channel {role!r}; allowed: {', '.join(OUTPUT_INDEX)}")
            if type(gains) is not record:
                raise ValueError(f"channel {role!r} of a {self.family} gain set must be {record.__name__}, "
                                 f"got {gains!r}")
        object.__setattr__(self, "channels", MappingProxyType(dict(self.channels)))

    def __hash__(self) -> int:
        return hash((self.family, frozenset(self.channels.items()), self.lqr))

    def as_dict(self) -> dict[str, Any]:
        """The JSON form (module docstring): what logs record and the data file holds."""
        if self.family == "lqr":
            return {"family": "lqr", **self.lqr.as_dict()}
        return {"family": self.family, "channels": {role: g.as_dict() for role, g in self.channels.items()}}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, family: str | None = None) -> "GainSet":
        """The gain set of the JSON form ``data``; ``family``: the family expected (also used
        where ``data`` has no ``family`` entry). ``ValueError`` naming the field on bad data."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a gain set must be a mapping (module docstring of ipmj.gains.sets), got {data!r}")
        fam = data.get("family", family)
        if fam is None:
            raise ValueError(f"a gain set needs a family, one of {', '.join(FAMILIES)}; got {dict(data)!r}")
        check_family(fam)
        if family is not None and fam != family:
            raise ValueError(f"gain set is for {fam!r}, not {family!r}")
        rest = {k: v for k, v in data.items() if k != "family"}
        if fam == "lqr":
            return cls("lqr", lqr=LQRGains.from_dict(rest, "lqr gain set"))
        unknown = [k for k in rest if k != "channels"]
        if unknown:
            raise ValueError(f"{fam} gain set has unknown field {unknown[0]!r}; allowed: family, channels")
        channels = rest.get("channels")
        if not isinstance(channels, Mapping) or not channels:
            raise ValueError(f"{fam} gain set needs channels (role -> gains), got {channels!r}")
        record = CHANNEL_RECORDS[fam]
        parsed = {}
        for role, g in channels.items():
            if role not in OUTPUT_INDEX:
                raise ValueError(f"unknown channel {role!r}; allowed: {', '.join(OUTPUT_INDEX)}")
            parsed[role] = record.from_dict(g, f"channels.{role}")
        return cls(fam, parsed)

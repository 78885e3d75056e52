"""Physical parameters of the cart-pole: Table I of the paper, and variations of it.

Plain data, no mujoco import. Every value is validated before anything is built from it:
a value out of its field's range (zero, negative, NaN or infinite masses, lengths, gravity;
negative or non-finite damping and friction; a force limit that is not positive), or an
unknown field, raises ``ValueError`` naming the field and the value.

The plant options (damping, dry friction, force limit) default to 0 / no limit, so that the
default parameters are Table I's frictionless plant exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import Any

__all__ = [
    "ACTUATOR_LIMIT",
    "CartPoleParams",
    "TABLE_I",
    "BOB_INERTIA",
    "Variation",
    "VARIATIONS",
    "CONFIGURATIONS",
    "check_configuration",
    "LATER_FIELDS",
    "PlantOption",
    "PLANT_OPTIONS",
    "plant_option_fields",
]

#: Moment of inertia of the bob about its own centre, kg m^2. MuJoCo refuses a moving body
#: with zero inertia, so the "point mass" of Table I gets this tiny one: 4e-8 of m l^2, and
#: the analytic model carries it too, so that both describe exactly the same body.
BOB_INERTIA = 1e-9

#: The two configurations of the same plant (docs/design.md): the inverted pendulum of the
#: paper's title, and the hanging pendulum that the paper's equations (1)-(7) describe.
CONFIGURATIONS = ("upright", "hanging")


def check_configuration(configuration: str) -> str:
    """Return ``configuration`` if it is known, else raise ``ValueError`` listing the choices."""
    if configuration not in CONFIGURATIONS:
        raise ValueError(
            f"configuration must be one of {', '.join(CONFIGURATIONS)}; got {configuration!r}"
        )
    return configuration


def _check_positive_finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value


def _check_nonnegative_finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f"{name} must be non-negative and finite, got {value!r}")
    return value + 0.0  # -0.0 becomes 0.0: the MJCF and the edited model then hold the same bits


def _check_force_limit(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if math.isnan(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive (math.inf for no limit), got {value!r}")
    return value


def _check_fraction(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be between 0 and 1, got {value!r}")
    return value + 0.0


#: Fields added after shipped data (bounds, gains, logs) existed, with their defaults: at the
#: default each is left out of ``key_values`` and ``as_dict``, so that such data keeps its key.
LATER_FIELDS: dict[str, float] = {"rod_fraction": 0.0}

#: Validator of each field that is not positive-and-finite.
_CHECKS = {
    "rod_fraction": _check_fraction,
    "cart_damping": _check_nonnegative_finite,
    "pivot_damping": _check_nonnegative_finite,
    "cart_coulomb": _check_nonnegative_finite,
    "force_limit": _check_force_limit,
}


@dataclasses.dataclass(frozen=True)
class CartPoleParams:
    """Cart-pole parameters in SI units.

    Attributes:
        M: cart mass, kg.
        m: bob mass, kg (a point mass at distance ``l`` from the hinge).
        l: distance from the hinge to the bob, m (the rod is massless).
        g: gravitational acceleration, m/s^2.
        bob_inertia: the bob's moment of inertia about its own centre (hinge axis), kg m^2.
        cart_damping: viscous friction of the cart on its rail, N s/m (force ``-cart_damping
            * x_dot``); >= 0, default 0.
        pivot_damping: viscous friction of the hinge, N m s/rad (torque ``-pivot_damping *
            theta_dot`` on the pendulum); >= 0, default 0.
        cart_coulomb: dry (Coulomb) friction of the cart on its rail, N: the largest force
            the rail's friction can exert; >= 0, default 0. MuJoCo carries it (a friction-loss
            constraint); the analytic model ``ipmj.plant.equations`` does not.
        force_limit: the largest force the actuator can apply to the cart, N; the plant clips
            the command to ``[-force_limit, force_limit]``. > 0, default ``math.inf`` (no
            limit); ``as_dict`` writes an infinite limit as ``None`` (JSON has no infinity).
        rod_fraction: the share of the pendulum's mass ``m`` spread uniformly along the rod from
            the hinge to the bob, in [0, 1]; the rest is the bob at ``l``. 0 (the default) is
            Table I's point bob; 1 a uniform rod of length ``l``.
    """

    M: float = 1.2
    m: float = 0.2
    l: float = 0.36
    g: float = 9.8
    bob_inertia: float = BOB_INERTIA
    cart_damping: float = 0.0
    pivot_damping: float = 0.0
    cart_coulomb: float = 0.0
    force_limit: float = math.inf
    rod_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name, check in _FIELD_CHECKS:
            object.__setattr__(self, name, check(name, getattr(self, name)))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "CartPoleParams":
        """Build from a mapping (``as_dict``'s output, e.g. a run log's), refusing unknown
        fields by name. Missing fields take their defaults (logs written before a field
        existed); ``force_limit: None`` means no limit."""
        for key, value in values.items():
            if key not in _FIELD_NAMES:
                raise ValueError(
                    f"unknown parameter {key!r} (value {value!r}); allowed: {', '.join(sorted(_FIELD_NAMES))}"
                )
        values = dict(values)
        if "force_limit" in values and values["force_limit"] is None:
            values["force_limit"] = math.inf
        return cls(**values)

    def replace(self, **changes: float) -> "CartPoleParams":
        """A copy with ``changes`` applied, validated (unknown names are refused)."""
        return CartPoleParams.from_mapping({**field_values(self), **changes})

    def scaled(self, **factors: float) -> "CartPoleParams":
        """A copy with fields multiplied by ``factors`` (``M=1.2`` means cart mass x1.2; a
        zero damping stays zero, an infinite force limit stays infinite)."""
        known = field_values(self)
        for key, factor in factors.items():
            if key not in known:
                raise ValueError(
                    f"unknown parameter {key!r} (factor {factor!r}); allowed: {', '.join(sorted(known))}"
                )
            _check_positive_finite(f"factor for {key}", factor)
        return self.replace(**{k: known[k] * float(f) for k, f in factors.items()})

    def as_dict(self) -> dict[str, float | None]:
        """Every field by name, JSON-safe: an infinite ``force_limit`` is ``None``.
        ``from_mapping`` reads it back exactly."""
        out: dict[str, float | None] = self.key_values()
        if math.isinf(self.force_limit):
            out["force_limit"] = None
        return out

    def key_values(self) -> dict[str, float]:
        """Every field by name, but a field added after data was shipped (``LATER_FIELDS``)
        left out at its default: what cache keys and records hold, so that the bounds, gains
        and logs written before the field existed keep their keys."""
        return {k: v for k, v in field_values(self).items() if not (k in LATER_FIELDS and v == LATER_FIELDS[k])}

    @property
    def total_mass(self) -> float:
        """``M + m``, kg."""
        return self.M + self.m

    @property
    def centre_distance(self) -> float:
        """The distance from the hinge to the pendulum's centre of mass, m: ``l (1 - f / 2)``
        with ``f = rod_fraction`` (``l`` exactly for the point bob)."""
        return self.l * (1.0 - 0.5 * self.rod_fraction) if self.rod_fraction else self.l

    @property
    def first_moment(self) -> float:
        """The pendulum's mass times its centre's distance from the hinge, kg m: ``m l_c``."""
        return self.m * self.centre_distance

    @property
    def gravity_moment(self) -> float:
        """The largest gravity torque on the pendulum, N m: ``m g l_c``."""
        return self.m * self.g * self.centre_distance

    @property
    def pendulum_inertia(self) -> float:
        """Moment of inertia of the pendulum about the hinge, kg m^2: ``m l^2 (1 - 2 f / 3) +
        bob_inertia`` (the bob ``(1 - f) m l^2``, the rod ``f m l^2 / 3``); ``m l^2 +
        bob_inertia`` for the point bob."""
        if self.rod_fraction:
            return self.m * self.l**2 * (1.0 - 2.0 * self.rod_fraction / 3.0) + self.bob_inertia
        return self.m * self.l**2 + self.bob_inertia

    @property
    def central_inertia(self) -> float:
        """Moment of inertia of the pendulum about its centre of mass, kg m^2 (what the MJCF's
        inertial holds): ``pendulum_inertia - m l_c^2``; ``bob_inertia`` for the point bob."""
        if self.rod_fraction:
            return self.pendulum_inertia - self.m * self.centre_distance**2
        return self.bob_inertia


#: The fields of ``CartPoleParams`` in order, and the check of each (``__post_init__``).
_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(CartPoleParams))
_FIELD_CHECKS = tuple((name, _CHECKS.get(name, _check_positive_finite)) for name in _FIELD_NAMES)


def field_values(obj: Any) -> dict[str, Any]:
    """The fields of the dataclass instance ``obj`` by name, in order: what ``dataclasses.asdict``
    gives for a dataclass whose fields hold immutable values (numbers, strings, tuples of them:
    every caller's), without its recursive deep copy, which copies such values into equal ones
    at many times the cost (paid for every dataclass of every run's metadata)."""
    return {name: getattr(obj, name) for name in _field_names(type(obj))}


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


@dataclasses.dataclass(frozen=True)
class PlantOption:
    """One plant option: a ``CartPoleParams`` field that a run, a sweep, a plant file or an
    environment may set, described once. The command-line flags (``--cart-damping``), the
    sweep axes, the environment options, a ``Scenario``'s fields, its key and stem tag, and the
    checks are all derived from ``PLANT_OPTIONS``.

    Attributes:
        name: the ``CartPoleParams`` field.
        unit: its unit (``""``: a number).
        high: the largest value the command line, sweeps and environments accept (the
            dataclass itself accepts what is physical: its field's check).
        help: what it is, in a few words.
        why_high: why the largest is that (an error names it).
        tag: its tag in a run's file stem (``ipmj.runs.scenario.Scenario.stem``).
        metavar: the command line's name for the value.
        low, default: the least value and the default (0: Table I's plant).
    """

    name: str
    unit: str
    high: float
    help: str
    why_high: str
    tag: str
    metavar: str
    low: float = 0.0
    default: float = 0.0

    @property
    def flag(self) -> str:
        """The command line's flag: ``--`` and the name with dashes."""
        return "--" + self.name.replace("_", "-")


#: The plant options, in the order of a stem's tags and of a command's help. A new option is
#: one entry here and its ``CartPoleParams`` field (tests/test_plant_options_once.py checks).
PLANT_OPTIONS: tuple[PlantOption, ...] = (
    PlantOption("cart_damping", "N s/m", 100.0, "viscous friction of the cart", "the cart's time constant is then 14 ms",
                "cd", "B"),
    PlantOption("pivot_damping", "N m s/rad", 1.0, "viscous friction of the hinge",
                "the hinge's time constant is then 26 ms", "pd", "C"),
    PlantOption("cart_coulomb", "N", 100.0, "dry friction of the cart", "seven times the weight of cart and pendulum",
                "cc", "F"),
    PlantOption("rod_fraction", "", 1.0, "share of the pendulum's mass spread along the rod (0: Table I's point bob)",
                "all of it: a uniform rod", "rf", "F"),
)


def plant_option_fields(after: str):
    """A class decorator, applied before ``dataclasses.dataclass``: one float field per
    ``PLANT_OPTIONS`` entry, at its default, inserted after the field ``after`` (so that the
    fields keep the order they had when they were written out)."""
    def add(cls):
        names = list(cls.__dict__.get("__annotations__", {}).items())
        at = [n for n, _ in names].index(after) + 1
        cls.__annotations__ = dict(names[:at] + [(o.name, "float") for o in PLANT_OPTIONS] + names[at:])
        for o in PLANT_OPTIONS:
            setattr(cls, o.name, o.default)
        return cls

    return add


#: Table I of the paper: g = 9.8 m/s^2, m = 0.2 kg, M = 1.2 kg, l = 0.36 m.
TABLE_I = CartPoleParams()

#: The actuator limit of the reproduction and of every tuning search, N: the same hard
#: saturation (the plant's ``force_limit``) for every family. The paper states none; 20 N is
#: about 1.5 (M+m) g for Table I, the edge of the fuzzy universes, and over twice what a
#: well-damped 0.3 m step needs.
ACTUATOR_LIMIT = 20.0


@dataclasses.dataclass(frozen=True)
class Variation:
    """A parameter variation expressed as multiplicative factors on ``CartPoleParams`` fields.

    Attributes:
        name: identifier used on the command line and in reports.
        factors: field name -> factor (1.2 means +20%).
        description: where the variation comes from.
    """

    name: str
    factors: Mapping[str, float]
    description: str

    def __post_init__(self) -> None:
        TABLE_I.scaled(**self.factors)  # validates names and factors now, not at run time

    def apply(self, params: CartPoleParams = TABLE_I) -> CartPoleParams:
        """The parameters ``params`` with this variation applied."""
        return params.scaled(**self.factors)


#: The paper's parameter variations (section VI.A: cart mass +20%; VI.B: length +5%, cart
#: mass +15%). ``none`` keeps Table I.
VARIATIONS: dict[str, Variation] = {
    v.name: v
    for v in (
        Variation("none", {}, "Table I as printed"),
        Variation("mass_variation", {"M": 1.2}, "cart mass +20% (paper section VI.A)"),
        Variation(
            "mass_length_variation",
            {"l": 1.05, "M": 1.15},
            "pendulum length +5% and cart mass +15% (paper section VI.B)",
        ),
    )
}

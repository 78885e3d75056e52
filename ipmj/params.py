"""Physical parameters of the cart-pole: Table I of the paper, and variations of it.

Plain data, no mujoco import. Every value is validated before anything is built from it:
a zero, negative, NaN or infinite value, or an unknown field, raises ``ValueError`` naming
the field and the value.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

__all__ = [
    "CartPoleParams",
    "TABLE_I",
    "BOB_INERTIA",
    "Variation",
    "VARIATIONS",
    "CONFIGURATIONS",
    "check_configuration",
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


@dataclasses.dataclass(frozen=True)
class CartPoleParams:
    """Cart-pole parameters in SI units.

    Attributes:
        M: cart mass, kg.
        m: bob mass, kg (a point mass at distance ``l`` from the hinge).
        l: distance from the hinge to the bob, m (the rod is massless).
        g: gravitational acceleration, m/s^2.
        bob_inertia: the bob's moment of inertia about its own centre (hinge axis), kg m^2.
    """

    M: float = 1.2
    m: float = 0.2
    l: float = 0.36
    g: float = 9.8
    bob_inertia: float = BOB_INERTIA

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            object.__setattr__(
                self, field.name, _check_positive_finite(field.name, getattr(self, field.name))
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "CartPoleParams":
        """Build from a mapping, refusing unknown fields by name."""
        known = {f.name for f in dataclasses.fields(cls)}
        for key, value in values.items():
            if key not in known:
                raise ValueError(
                    f"unknown parameter {key!r} (value {value!r}); allowed: {', '.join(sorted(known))}"
                )
        return cls(**dict(values))

    def replace(self, **changes: float) -> "CartPoleParams":
        """A copy with ``changes`` applied, validated (unknown names are refused)."""
        return CartPoleParams.from_mapping({**self.as_dict(), **changes})

    def scaled(self, **factors: float) -> "CartPoleParams":
        """A copy with fields multiplied by ``factors`` (``M=1.2`` means cart mass x1.2)."""
        known = self.as_dict()
        for key, factor in factors.items():
            if key not in known:
                raise ValueError(
                    f"unknown parameter {key!r} (factor {factor!r}); allowed: {', '.join(sorted(known))}"
                )
            _check_positive_finite(f"factor for {key}", factor)
        return self.replace(**{k: known[k] * float(f) for k, f in factors.items()})

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @property
    def pendulum_inertia(self) -> float:
        """Moment of inertia of the pendulum about the hinge, kg m^2: m l^2 + bob_inertia."""
        return self.m * self.l**2 + self.bob_inertia


#: Table I of the paper: g = 9.8 m/s^2, m = 0.2 kg, M = 1.2 kg, l = 0.36 m.
TABLE_I = CartPoleParams()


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

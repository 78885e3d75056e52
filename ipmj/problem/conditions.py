"""The paper's test conditions: nominal, input noise, and the parameter variations.

A condition is a parameter variation (applied as an in-place edit of the MjModel) and a
disturbance. Configurations (``upright``/``hanging``) are orthogonal to conditions.
"""

from __future__ import annotations

import dataclasses

from ipmj.plant.disturbances import PAPER_NOISE, NoDisturbance
from ipmj.plant.parameters import TABLE_I, VARIATIONS, CartPoleParams, Variation

__all__ = ["Condition", "CONDITIONS", "condition"]


@dataclasses.dataclass(frozen=True)
class Condition:
    """Attributes: name; variation of Table I; disturbance (an ``ipmj.plant.disturbances`` object)."""

    name: str
    variation: Variation
    disturbance: object
    description: str

    def params(self, base: CartPoleParams = TABLE_I) -> CartPoleParams:
        return self.variation.apply(base)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "factors": dict(self.variation.factors),
            "disturbance": self.disturbance.describe(),
            "description": self.description,
        }


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition("nominal", VARIATIONS["none"], NoDisturbance(), "no disturbance"),
        Condition("disturbance", VARIATIONS["none"], PAPER_NOISE, "random noise added to the control input"),
        Condition("mass_variation", VARIATIONS["mass_variation"], NoDisturbance(), "cart mass +20% (section VI.A)"),
        Condition(
            "mass_length_variation", VARIATIONS["mass_length_variation"], NoDisturbance(),
            "pendulum length +5% and cart mass +15% (section VI.B)",
        ),
    )
}


def condition(name: str) -> Condition:
    """The condition called ``name``; ``ValueError`` listing the choices otherwise."""
    if name not in CONDITIONS:
        raise ValueError(f"condition must be one of {', '.join(CONDITIONS)}; got {name!r}")
    return CONDITIONS[name]

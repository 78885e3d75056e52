"""Disturbance forces on the cart, added to the controller's force (N).

Each disturbance is sampled for a whole run at once, on the control ticks, from the run's
single seeded ``numpy.random.Generator``: the same seed gives the same disturbance, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ipmj.plant.parameters import field_values

__all__ = [
    "NoDisturbance",
    "InputNoise",
    "Impulse",
    "StepDisturbance",
    "PAPER_NOISE",
]


def _finite(name: str, value: float, *, positive: bool = False, nonnegative: bool = False) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class NoDisturbance:
    """Zero force."""

    def sample(self, times: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        return np.zeros(len(times))  # draws nothing: ipmj.loop.simulation gives it no generator

    def describe(self) -> dict:
        return {"kind": "none"}


@dataclasses.dataclass(frozen=True)
class InputNoise:
    """The paper's "random noise through the control input": zero-mean Gaussian force,
    held for ``hold`` seconds at a time (a band-limited noise, as Simulink's Random Number
    block with a sample time gives).

    Attributes:
        std: standard deviation, N.
        hold: interval between new samples, s (a multiple of the control period is sensible).
        start: no noise before this time, s.
    """

    std: float
    hold: float
    start: float = 0.0

    def __post_init__(self) -> None:
        _finite("noise std", self.std, nonnegative=True)
        _finite("noise hold", self.hold, positive=True)
        _finite("noise start", self.start, nonnegative=True)

    def sample(self, times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        # Index of the hold interval of each tick; a tiny offset keeps exact multiples in place.
        slot = np.floor(times / self.hold + 1e-9).astype(np.int64)
        draws = rng.normal(0.0, self.std, size=int(slot[-1]) + 1 if len(slot) else 0)
        out = draws[slot] if len(slot) else np.zeros(0)
        return np.where(times >= self.start, out, 0.0)

    def describe(self) -> dict:
        return {"kind": "input_noise", **field_values(self)}


@dataclasses.dataclass(frozen=True)
class Impulse:
    """A rectangular force pulse of ``magnitude`` N from ``start`` for ``duration`` s."""

    magnitude: float
    start: float
    duration: float

    def __post_init__(self) -> None:
        _finite("impulse magnitude", self.magnitude)
        _finite("impulse start", self.start, nonnegative=True)
        _finite("impulse duration", self.duration, positive=True)

    def sample(self, times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        on = (times >= self.start - 1e-12) & (times < self.start + self.duration - 1e-12)
        return np.where(on, self.magnitude, 0.0)

    def describe(self) -> dict:
        return {"kind": "impulse", **field_values(self)}


@dataclasses.dataclass(frozen=True)
class StepDisturbance:
    """A constant force of ``magnitude`` N from ``start`` on."""

    magnitude: float
    start: float

    def __post_init__(self) -> None:
        _finite("step disturbance magnitude", self.magnitude)
        _finite("step disturbance start", self.start, nonnegative=True)

    def sample(self, times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.where(np.asarray(times) >= self.start - 1e-12, self.magnitude, 0.0)

    def describe(self) -> dict:
        return {"kind": "step", **field_values(self)}


#: The paper's noise is unspecified. 0.5 N standard deviation (about 10% of the peak force a
#: 0.3 m step asks of the tuned controllers), new sample every 10 ms: large enough to be seen
#: in the responses, small enough that the paper's tables barely change with it, as they do.
PAPER_NOISE = InputNoise(std=0.5, hold=0.01)

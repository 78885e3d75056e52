"""What the controller sees: the true state through a sensor model (noise, quantisation, delay).

At control tick ``k`` the controller gets, channel by channel (``[theta rad, theta_dot rad/s,
x m, x_dot m/s]``)::

    measured[k] = quantise(true[max(k - d, 0)] + noise[k])

with ``d`` the delay in whole ticks (before the first ``d`` ticks have passed the sensor
reports the state at tick 0), ``noise[k]`` Gaussian with the channel's standard deviation
(pre-sampled from the run's Generator after the disturbance, so a run without noise draws
exactly what it drew before), and ``quantise(v) = q * floor(v / q + 0.5)`` for a resolution
``q > 0`` (round half up; ``q = 0``: none). Fall detection and the recorded ``Run.state`` use
the true state. Both engines apply these operations in this order, in float64, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

__all__ = ["SensorModel", "IDEAL", "quantise", "delay_ticks"]

_CHANNELS = ("theta", "theta_dot", "x", "x_dot")


def _four(name: str, value) -> tuple[float, float, float, float]:
    """Four finite non-negative floats (a number: the same for every channel)."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = (value,) * 4
    try:
        out = tuple(float(v) for v in value if not isinstance(v, bool) and isinstance(v, numbers.Real))
        ok = len(out) == len(tuple(value)) == 4
    except TypeError:
        ok = False
    if not ok or not all(math.isfinite(v) and v >= 0 for v in out):
        raise ValueError(f"{name} must be 4 finite non-negative numbers (theta, theta_dot, x, x_dot), "
                         f"got {value!r}")
    return out  # type: ignore[return-value]


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """A sensor model (module docstring).

    Attributes:
        noise_std: (4,) standard deviation of the additive Gaussian noise per channel
            (rad, rad/s, m, m/s); 0: none.
        quantization: (4,) resolution per channel, same units; 0: none.
        delay_ticks: measurement delay in whole control ticks, >= 0.
    """

    noise_std: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    quantization: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    delay_ticks: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "noise_std", _four("noise_std", self.noise_std))
        object.__setattr__(self, "quantization", _four("quantization", self.quantization))
        d = self.delay_ticks
        if isinstance(d, bool) or not isinstance(d, numbers.Integral) or d < 0:
            raise ValueError(f"delay_ticks must be a whole number of ticks >= 0, got {d!r}")
        object.__setattr__(self, "delay_ticks", int(d))

    @property
    def active(self) -> bool:
        """Whether the controller sees anything but the true state."""
        return self.delay_ticks > 0 or any(self.noise_std) or any(self.quantization)

    def sample_noise(self, rng: np.random.Generator, ticks: int) -> np.ndarray | None:
        """(ticks, 4) the noise of every tick, or None (and nothing drawn) without noise."""
        if not any(self.noise_std):
            return None
        return rng.standard_normal((ticks, 4)) * np.asarray(self.noise_std)

    def describe(self) -> dict:
        """JSON-friendly description (for ``Run.metadata``)."""
        return {"noise_std": list(self.noise_std), "quantization": list(self.quantization),
                "delay_ticks": self.delay_ticks}

    def measure(self, rows: list, k: int, noise: np.ndarray | None) -> list[float]:
        """The measured state at tick ``k`` from the true rows recorded so far (``rows[j]``:
        the true ``(theta, theta_dot, x, x_dot)`` at tick j, ``j <= k``)."""
        src = rows[max(k - self.delay_ticks, 0)]
        nz = noise[k].tolist() if noise is not None else None
        out = []
        for i in range(4):
            v = src[i]
            if nz is not None:
                v = v + nz[i]
            out.append(quantise(v, self.quantization[i]))
        return out


#: No sensor effects: the controller sees the true state.
IDEAL = SensorModel()


def quantise(value: float, resolution: float) -> float:
    """``resolution * floor(value / resolution + 0.5)`` (round half up); ``value`` if the
    resolution is 0. The native engine computes the same operations."""
    if resolution > 0.0:
        return resolution * float(np.floor(value / resolution + 0.5))
    return value


def delay_ticks(delay: float, control_period: float, *, maximum: float = 1.0) -> int:
    """A delay in seconds as whole control ticks; ``ValueError`` unless it is a whole number
    of ticks (to 1e-9 of a tick) in ``[0, maximum]`` s."""
    if isinstance(delay, bool) or not isinstance(delay, numbers.Real) or not (0 <= delay <= maximum):
        raise ValueError(f"delay must be a number of seconds in [0, {maximum:g}], got {delay!r}")
    n = round(delay / control_period)
    if abs(n * control_period - delay) > 1e-9 * control_period:
        raise ValueError(f"delay {delay!r} s is not a whole number of control ticks of {control_period!r} s")
    return int(n)

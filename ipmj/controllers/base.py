"""The controller protocol shared by every controller of ipmj.

A controller is a plain Python object (no mujoco import): the same object runs on the MuJoCo
plant (``ipmj.loop.simulation.simulate``) and on the analytic model (``ipmj.loop.simulation.simulate_analytic``).
It is sampled once per control tick with zero-order hold in between.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller", "ControllerBase", "check_finite", "check_positive", "check_nonnegative", "check_output_index"]


@runtime_checkable
class Controller(Protocol):
    """What the simulation needs of a controller.

    Attributes:
        name: short identifier (``pid``, ``lqr``, ``mrac``, ``fuzzy``, ``hybrid``...).
        signal_names: names of the internal signals exposed for logging.
    """

    name: str
    signal_names: tuple[str, ...]

    def reset(self) -> None:
        """Return to the initial internal state (integrators, adaptive parameters, memories)."""

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        """The force on the cart (N) for one tick.

        Args:
            t: time of the tick, s.
            state: measured ``[theta, theta_dot, x, x_dot]`` (rad, rad/s, m, m/s), shape (4,).
                The array is reused by the caller: copy it to keep it.
            reference: the task's reference at ``t`` (cart position in m, or velocity in m/s).
        """

    def signals(self) -> tuple[float, ...]:
        """Current internal signals, in the order of ``signal_names``."""


class ControllerBase:
    """Defaults for controllers with no internal signals and nothing to reset."""

    name = "controller"
    signal_names: tuple[str, ...] = ()

    def reset(self) -> None:
        pass

    def signals(self) -> tuple[float, ...]:
        return ()

    def sample_times(self) -> tuple[float, ...]:
        """The sample times (s) its laws were built for, one per loop that integrates,
        differentiates or counts ticks; () for a law that does not depend on one.
        ``ipmj.loop.simulation`` refuses a run whose control period differs from any of them."""
        return ()

    def describe(self) -> dict:
        """Gains and settings as JSON-friendly data (for logs and reports)."""
        return {"name": self.name}


def check_finite(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` if it is not a finite number."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def check_positive(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` unless it is finite and > 0."""
    value = check_finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


def check_nonnegative(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` unless it is finite and >= 0."""
    value = check_finite(name, value)
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


def check_output_index(value: int) -> int:
    """An index into the paper-order state ``[theta, theta_dot, x, x_dot]``, or ``ValueError``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= 3:
        raise ValueError(f"output_index must be 0, 1, 2 or 3, got {value!r} "
                         "(an index into [theta, theta_dot, x, x_dot])")
    return int(value)

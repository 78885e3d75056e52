"""Reference signals and the paper's tasks.

A task says which output the controller tracks, what its reference is, and when a run of it
counts as fallen. The defaults the paper leaves open (step amplitudes, start times, limits,
horizons) are chosen here, once.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ipmj.params import field_values

__all__ = ["Step", "Task", "TASKS", "OUTPUT_INDEX", "task"]

#: Index into the paper-order state ``[theta, theta_dot, x, x_dot]`` of each tracked output.
OUTPUT_INDEX = {"angle": 0, "position": 2, "velocity": 3}


@dataclasses.dataclass(frozen=True)
class Step:
    """A step reference: ``initial`` before ``start``, ``amplitude`` from ``start`` on.

    Attributes:
        amplitude: final value, in the output's unit (m or m/s).
        start: time of the step, s.
        initial: value before the step.
    """

    amplitude: float
    start: float = 0.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        for name in ("amplitude", "start", "initial"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"step {name} must be a finite number, got {v!r}")
        if self.start < 0:
            raise ValueError(f"step start must be >= 0 s, got {self.start!r}")

    def __call__(self, t: float) -> float:
        return self.amplitude if t >= self.start else self.initial

    def sample(self, times: np.ndarray) -> np.ndarray:
        """The reference at ``times`` (s), shape like ``times``."""
        return np.where(np.asarray(times) >= self.start, self.amplitude, self.initial).astype(float)

    def describe(self) -> dict:
        return {"kind": "step", **field_values(self)}


@dataclasses.dataclass(frozen=True)
class Task:
    """One of the paper's tasks.

    Attributes:
        name: ``position`` (VI.A cart position step), ``velocity`` (VI.A cart velocity step)
            or ``balance`` (VI.B: pendulum held at 0 while the cart goes to 0.3 m).
        output: the tracked output, a key of ``OUTPUT_INDEX``.
        reference: the step reference of that output.
        duration: default horizon, s.
        angle_limit: |theta| beyond this (rad) ends a run as ``fell``.
        track_limit: |x| beyond this (m) ends a run as ``fell`` (``inf``: no track end).
        description: what the paper does.
    """

    name: str
    output: str
    reference: Step
    duration: float
    angle_limit: float
    track_limit: float
    description: str

    @property
    def output_index(self) -> int:
        return OUTPUT_INDEX[self.output]

    def describe(self) -> dict:
        d = field_values(self)
        d["reference"] = self.reference.describe()
        return d


#: The paper gives no step amplitudes for VI.A; 0.3 (m, m/s) matches VI.B's 0.3 m reference.
#: Horizons: 30 s for VI.A (the paper's slowest settling that it reports as settled is about
#: 31 s), 20 s for VI.B. A pendulum past 90 degrees from its equilibrium has fallen (or swung
#: out); the cart may travel 5 m either way in the position tasks, without bound in the
#: velocity task (it is meant to keep moving).
TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        Task("position", "position", Step(0.3), 30.0, math.pi / 2, 5.0,
             "VI.A: step in cart position, PID on the cart alone"),
        Task("velocity", "velocity", Step(0.3), 30.0, math.pi / 2, math.inf,
             "VI.A: step in cart velocity (Table II's velocity PID)"),
        Task("balance", "position", Step(0.3), 20.0, math.pi / 2, 5.0,
             "VI.B: pendulum angle held while the cart moves to 0.3 m"),
    )
}


def task(name: str) -> Task:
    """The task called ``name``; ``ValueError`` listing the choices otherwise."""
    if name not in TASKS:
        raise ValueError(f"task must be one of {', '.join(TASKS)}; got {name!r}")
    return TASKS[name]

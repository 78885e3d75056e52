"""Reference signals and the tasks: the paper's three, and the swing-up beyond it.

A task says which output the controller tracks, what its reference is, and when a run of it
counts as fallen; a task beyond the paper may also fix its start, its configuration and the
bands its index is judged in (``SWINGUP``). The defaults the paper leaves open (step
amplitudes, start times, limits, horizons) are chosen here, once; so is every number of the
swing-up, which the protocol (``ipmj.runs.scenario``), the indices (``ipmj.indices.evaluation``) and the
learning environments (``ipmj.envs``) all read from here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, Protocol

import numpy as np

from ipmj.plant.parameters import field_values
from ipmj.settings import SETTLING_BAND, check_band

__all__ = ["ReferenceSignal", "Step", "Ramp", "REFERENCES", "reference_signal", "check_band", "SETTLING_BAND",
           "Task", "Bands", "TASKS", "SWINGUP", "ALL_TASKS", "OUTPUT_INDEX", "TRACK_HALF_TRAVEL", "task",
           "check_task_configuration"]

class ReferenceSignal(Protocol):
    """What every reference signal gives (``Step``, ``Ramp``): its value at a time and over
    times, where it starts and ends, and the size normalised indices divide by."""

    start: float
    initial: float

    def __call__(self, t: float) -> float: ...

    def sample(self, times: np.ndarray) -> np.ndarray: ...

    @property
    def final(self) -> float: ...

    @property
    def size(self) -> float: ...

    def describe(self) -> dict: ...


#: Index into the paper-order state ``[theta, theta_dot, x, x_dot]`` of each tracked output.
OUTPUT_INDEX = {"angle": 0, "position": 2, "velocity": 3}


class _ToAmplitude:
    """What a reference that goes from ``initial`` to ``amplitude`` gives besides its values:
    ``final``, ``size`` and ``describe`` (``ReferenceSignal``); ``KIND`` names it."""

    KIND: ClassVar[str] = ""

    @property
    def final(self) -> float:
        """The value it ends at (the output's unit)."""
        return self.amplitude

    @property
    def size(self) -> float:
        """``|amplitude - initial|``: what a normalised index divides by."""
        return abs(self.amplitude - self.initial)

    def describe(self) -> dict:
        return {"kind": self.KIND, **field_values(self)}


@dataclasses.dataclass(frozen=True)
class Step(_ToAmplitude):
    """A step reference: ``initial`` before ``start``, ``amplitude`` from ``start`` on.

    Attributes:
        amplitude: final value, in the output's unit (m or m/s).
        start: time of the step, s.
        initial: value before the step.
    """

    KIND: ClassVar[str] = "step"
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



@dataclasses.dataclass(frozen=True)
class Ramp(_ToAmplitude):
    """A ramp reference: ``initial`` until ``start``, then a constant-speed move to
    ``amplitude`` over ``duration`` s, then held there.

    Attributes:
        amplitude: final value, in the output's unit (m or m/s).
        duration: the time of the move, s (> 0).
        start: time the move begins, s.
        initial: value before it.
    """

    KIND: ClassVar[str] = "ramp"
    amplitude: float
    duration: float = 1.0
    start: float = 0.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        for name in ("amplitude", "duration", "start", "initial"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"ramp {name} must be a finite number, got {v!r}")
        if self.start < 0:
            raise ValueError(f"ramp start must be >= 0 s, got {self.start!r}")
        if not 0 < self.duration <= 1e4:
            raise ValueError(f"ramp duration must be above 0 s and at most 1e4 s, got {self.duration!r}")

    def __call__(self, t: float) -> float:
        return float(self.sample(np.array([t]))[0])

    def sample(self, times: np.ndarray) -> np.ndarray:
        """The reference at ``times`` (s), shape like ``times``."""
        frac = np.clip((np.asarray(times, dtype=float) - self.start) / self.duration, 0.0, 1.0)
        return self.initial + (self.amplitude - self.initial) * frac



#: The reference signals a run may choose, by the name ``--reference`` takes: each built from
#: the task's step (its amplitude, start and initial value) and the text after ``:`` (a ramp's
#: duration, s: ``ramp:2``; ``ramp`` alone takes 1 s).
REFERENCES = ("step", "ramp")


def reference_signal(spec: str, step: Step) -> ReferenceSignal:
    """The reference ``spec`` names (``REFERENCES``, ``kind`` or ``kind:value``) built on the
    task's ``step``; ``ValueError`` (one line) naming the choices otherwise."""
    kind, _, value = str(spec).partition(":")
    if kind == "step" and not value:
        return step
    if kind == "ramp":
        try:
            duration = float(value) if value else 1.0
        except ValueError:
            raise ValueError(f"reference {spec!r}: a ramp's time must be a number of s (ramp:2), got {value!r}") from None
        return Ramp(step.amplitude, duration, step.start, step.initial)
    raise ValueError(f"reference must be step, ramp or ramp:T (T the ramp's time, s); got {spec!r}")


@dataclasses.dataclass(frozen=True)
class Bands:
    """The bands a swing-up ends in: ``|theta| < angle`` (rad, the upright angle wrapped to
    (-pi, pi]) and ``|x - reference| < cart`` (m)."""

    angle: float
    cart: float

    def __post_init__(self) -> None:
        for name in ("angle", "cart"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"band {name} must be a positive finite number, got {v!r}")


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
        start: the state a run starts from, ``[theta, theta_dot, x, x_dot]`` (rad, rad/s, m,
            m/s, the angle of ``configuration``); None: at rest at the configuration's equilibrium.
        configuration: the one configuration the task runs in (None: either).
        bands: the bands of a swing-up's index (``Bands``; None for the paper's tasks).
        band: the settling band, a fraction (``SETTLING_BAND``, 2%, by default).

    ``describe`` leaves out the start, configuration and bands where None, and the band at
    its default, so the paper's tasks describe as they did.
    """

    name: str
    output: str
    reference: ReferenceSignal
    duration: float
    angle_limit: float
    track_limit: float
    description: str
    start: tuple[float, float, float, float] | None = None
    configuration: str | None = None
    bands: Bands | None = None
    band: float = SETTLING_BAND

    def __post_init__(self) -> None:
        object.__setattr__(self, "band", check_band(self.band))

    def with_options(self, *, reference: str = "step", band: float = SETTLING_BAND) -> "Task":
        """This task with another reference signal (``reference_signal``: ``step``, ``ramp``,
        ``ramp:T``) and settling band; itself where both are the defaults."""
        if reference == "step" and band == self.band:
            return self
        if reference != "step" and self.bands is not None:
            raise ValueError(f"reference must be step for the task {self.name!r} (it has no step to ramp), "
                             f"got {reference!r}")
        return dataclasses.replace(self, reference=reference_signal(reference, self.reference), band=check_band(band))

    @property
    def output_index(self) -> int:
        return OUTPUT_INDEX[self.output]

    def initial_state(self) -> np.ndarray | None:
        """``start`` as a fresh (4,) float array, or None (``ipmj.loop.simulation.simulate``'s default)."""
        return None if self.start is None else np.array(self.start, dtype=float)

    def describe(self) -> dict:
        d = field_values(self)
        d["reference"] = self.reference.describe()
        for name in ("start", "configuration", "bands"):
            if d[name] is None:
                del d[name]
        if self.band == SETTLING_BAND:
            del d["band"]
        if self.start is not None:
            d["start"] = list(self.start)
        if self.bands is not None:
            d["bands"] = field_values(self.bands)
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


#: The usable half-travel of a teaching rig's cart, m: ipmj's choice, of the order of a
#: linear-pendulum lab cart's (Quanser's IP02 runs on a track of about a metre; the figure is
#: not a measured rig's, so set your own rig's travel).
TRACK_HALF_TRAVEL = 0.4

#: Beyond the paper: from hanging at rest (theta = pi on the upright angle) to upright, the
#: cart back at 0, on the track of ``TRACK_HALF_TRAVEL`` (leaving it is ``fell``; no angle
#: limit: the pendulum swings through every angle). Its index, the swing-up time
#: (``ipmj.indices.evaluation``), is judged in the bands: the angle within 2% of the swing (2% of pi,
#: 0.063 rad, ipmj's 2% band of the largest excursion) and the cart within 2% of the half-travel
#: (8 mm, the same rule: the largest excursion the track allows). Horizon 10 s: a pumped
#: swing-up of Table I's pendulum under 20 N takes a few swings (docs/controllers.md has the
#: times), and the final window (5%) must find it settled.
SWINGUP = Task("swingup", "position", Step(0.0), 10.0, math.inf, TRACK_HALF_TRAVEL,
               "beyond the paper: swing the pendulum up from hanging at rest and hold it upright, the cart back at 0",
               start=(math.pi, 0.0, 0.0, 0.0), configuration="upright",
               bands=Bands(angle=SETTLING_BAND * math.pi, cart=SETTLING_BAND * TRACK_HALF_TRAVEL))

#: Every task a run may have: the paper's (``TASKS``) and the swing-up.
ALL_TASKS: dict[str, Task] = {**TASKS, SWINGUP.name: SWINGUP}


def task(name: str) -> Task:
    """The task called ``name`` (``ALL_TASKS``); ``ValueError`` listing the choices otherwise."""
    if name not in ALL_TASKS:
        raise ValueError(f"task must be one of {', '.join(ALL_TASKS)}; got {name!r}")
    return ALL_TASKS[name]


def check_task_configuration(name: str, configuration: str) -> str:
    """``configuration`` where task ``name`` runs in it; ``ValueError`` (one line) naming the
    one it needs otherwise (the swing-up ends upright: its angle is the upright one)."""
    t = task(name)
    if t.configuration is not None and configuration != t.configuration:
        start = t.start[0] if t.start else 0.0
        raise ValueError(f"configuration must be {t.configuration!r} for the task {name!r} (it starts at theta = "
                         f"{start:.4g} rad of the {t.configuration} angle), got {configuration!r}")
    return configuration

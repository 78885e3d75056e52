"""A sweep's grid: its axes over plant parameters, its cells, and each run's seed.

An axis ``NAME=START:STOP:COUNT`` takes ``COUNT`` evenly spaced values of one parameter of
the plant the controllers run on, both ends included (``numpy.linspace``). The grid is
controllers x axis values x seeds; the controllers are designed on the nominal model (Table
I) whatever the axes, as the paper's are: the axes vary the plant, not the design. A grid with
a ``plant`` (a plant file's parameters, ``ipmj sweep --plant FILE``) has that plant at its
centre: the axes vary its parameters, and its friction holds where no axis varies it.

A run's seed comes from its coordinates alone (the seed index and the axis values, not the
controller, so that the controllers of one cell meet the same noise): the rows of a sweep do
not depend on the order its runs are done in, the backend or the number of workers.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import struct
import zlib
from collections.abc import Iterator
from typing import Any

import numpy as np

from ipmj.plant.parameters import PLANT_OPTIONS
from ipmj.settings import SETTLING_BAND, check_band

__all__ = ["AxisKind", "AXES", "PARAM_AXES", "Axis", "parse_axis", "Grid", "Cell", "cell_seed", "MAX_COUNT",
           "MAX_RUNS", "CONTROL_TICK"]

#: Most values of one axis, and most runs of one grid.
MAX_COUNT = 1000
MAX_RUNS = 10_000_000
#: The control period of every run, s: a ``delay`` axis takes whole ticks only.
CONTROL_TICK = 0.001


@dataclasses.dataclass(frozen=True)
class AxisKind:
    """What an axis varies: its description, unit and allowed range (both ends included)."""

    description: str
    unit: str
    minimum: float
    maximum: float

    def allowed(self) -> str:
        return f"from {self.minimum:g} to {self.maximum:g} {self.unit} ({self.description})"


#: The physical parameters (``CartPoleParams`` fields, passed to ``run_scenario(params=...)``).
PARAM_AXES = ("M", "m", "l", "g")
#: Every axis by name: the physical parameters, the plant options and the sensor options of a
#: ``Scenario`` (one number for all four channels of ``sensor_noise`` and ``quantization``).
#: The bounds are those of the ``ipmj run`` options of the same name (``ipmj.cli.options``).
AXES: dict[str, AxisKind] = {
    "M": AxisKind("cart mass", "kg", 0.01, 100.0),
    "m": AxisKind("bob mass", "kg", 0.001, 100.0),
    "l": AxisKind("pendulum length", "m", 0.01, 10.0),
    "g": AxisKind("gravitational acceleration", "m/s^2", 0.01, 100.0),
    **{o.name: AxisKind(o.help, o.unit, o.low, o.high) for o in PLANT_OPTIONS},
    "force_limit": AxisKind("largest force of the motor", "N", 0.01, 10_000.0),
    "sensor_noise": AxisKind("measurement noise std of every channel", "(rad, rad/s, m, m/s)", 0.0, 1000.0),
    "quantization": AxisKind("measurement resolution of every channel", "(rad, rad/s, m, m/s)", 0.0, 1000.0),
    "delay": AxisKind("measurement delay, whole 1 ms ticks", "s", 0.0, 1.0),
}


@dataclasses.dataclass(frozen=True)
class Axis:
    """``count`` evenly spaced values of parameter ``name`` from ``start`` to ``stop``."""

    name: str
    start: float
    stop: float
    count: int

    def __post_init__(self) -> None:
        spec = f"{self.name}={self.start:g}:{self.stop:g}:{self.count}"
        if self.name not in AXES:
            raise ValueError(f"axis {spec!r}: {self.name!r} is not a parameter; allowed: {', '.join(AXES)}")
        if isinstance(self.count, bool) or not isinstance(self.count, int) or not 1 <= self.count <= MAX_COUNT:
            raise ValueError(f"axis {spec!r}: COUNT must be a whole number from 1 to {MAX_COUNT}, got {self.count!r}")
        kind = AXES[self.name]
        for end, value in (("START", self.start), ("STOP", self.stop)):
            if not (isinstance(value, (int, float)) and kind.minimum <= value <= kind.maximum):
                raise ValueError(f"axis {spec!r}: {self.name} must be {kind.allowed()}, got {end} {value!r}")
        if self.count == 1 and self.start != self.stop:
            raise ValueError(f"axis {spec!r}: one value needs START equal to STOP, got {self.start:g} and {self.stop:g}")
        object.__setattr__(self, "start", float(self.start) + 0.0)
        object.__setattr__(self, "stop", float(self.stop) + 0.0)
        if self.name == "delay":
            for v in self.values:
                if abs(round(v / CONTROL_TICK) * CONTROL_TICK - v) > 1e-9 * CONTROL_TICK:
                    raise ValueError(f"axis {spec!r}: every delay must be a whole number of {CONTROL_TICK:g} s "
                                     f"ticks, got {v!r}")

    @property
    def values(self) -> tuple[float, ...]:
        """The axis's values, both ends included exactly (floats), each the shortest decimal
        within 12 significant digits (``linspace`` gives 1.7999999999999998 for 1.8)."""
        v = np.linspace(self.start, self.stop, self.count)
        if self.count > 1:
            v[0], v[-1] = self.start, self.stop
        return tuple(float(f"{float(x):.12g}") + 0.0 for x in v)

    @property
    def text(self) -> str:
        return f"{self.name}={self.start!r}:{self.stop!r}:{self.count}"

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "start": self.start, "stop": self.stop, "count": self.count,
                "values": list(self.values)}


def parse_axis(text: str) -> Axis:
    """An axis from ``NAME=START:STOP:COUNT`` (e.g. ``M=0.6:2.4:4``); ``ValueError`` naming the
    axis, the bad part and what is allowed."""
    text = str(text)
    shown = text if len(text) <= 60 else text[:56] + "..."
    name, eq, rest = text.partition("=")
    parts = rest.split(":")
    name = name.strip()
    if not eq or len(parts) != 3:
        raise ValueError(f"axis {shown!r} must be NAME=START:STOP:COUNT (e.g. M=0.6:2.4:4) with NAME one of "
                         f"{', '.join(AXES)}")
    if name not in AXES:
        raise ValueError(f"axis {shown!r}: {name!r} is not a parameter; allowed: {', '.join(AXES)}")
    numbers = []
    for label, part in zip(("START", "STOP"), parts[:2]):
        try:
            value = float(part.strip())
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ValueError(f"axis {shown!r}: {label} must be a number {AXES[name].allowed()}, got {part.strip()!r}")
        numbers.append(value)
    try:
        count = int(parts[2].strip())
    except ValueError:
        raise ValueError(f"axis {shown!r}: COUNT must be a whole number from 1 to {MAX_COUNT}, "
                         f"got {parts[2].strip()!r}") from None
    return Axis(name, numbers[0], numbers[1], count)


def _words(value: float) -> tuple[int, int]:
    lo, hi = struct.unpack("<2I", struct.pack("<d", float(value) + 0.0))
    return lo, hi


def cell_seed(axes: tuple[tuple[str, float], ...], seed_index: int) -> int:
    """The seed of a run (a non-negative 63-bit integer) from its coordinates: the seed index
    and the ``(name, value)`` of every axis (``numpy.random.SeedSequence`` of their bits)."""
    entropy = [int(seed_index)]
    for name, value in axes:
        entropy += [zlib.crc32(name.encode()), *_words(value)]
    lo, hi = np.random.SeedSequence(entropy).generate_state(2, np.uint32)
    return (int(hi) << 32 | int(lo)) >> 1


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of the grid: a controller, one value per axis (in the grid's order), a seed index."""

    controller: str
    values: tuple[float, ...]
    seed_index: int

    @property
    def key(self) -> tuple:
        return (self.controller, self.values, self.seed_index)


@dataclasses.dataclass(frozen=True)
class Grid:
    """A sweep's definition: what runs (everything but the axes and seeds is shared by all)
    and over which axes. ``duration`` s; ``force_limit`` N (``math.inf``: none), unless an axis
    varies it."""

    controllers: tuple[str, ...]
    task: str
    configuration: str
    condition: str
    gains: str | None
    seeds: int
    duration: float
    force_limit: float
    axes: tuple[Axis, ...]
    #: A plant file's plant as ``((field, value), ...)`` of ``CartPoleParams`` (None: Table I).
    plant: tuple[tuple[str, float], ...] | None = None
    #: The task's reference signal (``ipmj.runs.scenario.Scenario.reference``).
    reference: str = "step"
    #: The settling band the rows are judged in (the job's, ``ipmj.settings``): part of the
    #: definition, so that a sweep resumed with another band is refused rather than mixed.
    band: float = SETTLING_BAND

    def __post_init__(self) -> None:
        from ipmj.runs.scenario import Scenario

        if not self.controllers:
            raise ValueError("a sweep needs at least one controller")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers must be distinct, got {list(self.controllers)}")
        if not self.axes:
            raise ValueError("a sweep needs at least one axis (NAME=START:STOP:COUNT)")
        names = [a.name for a in self.axes]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"each axis may be given once; {', '.join(repeated)} is given twice")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ValueError(f"seeds must be a whole number of at least 1, got {self.seeds!r}")
        if self.n_runs > MAX_RUNS:
            raise ValueError(f"the grid has {self.n_runs} runs; at most {MAX_RUNS} are allowed")
        if self.plant is not None:
            from ipmj.plant.parameters import CartPoleParams

            CartPoleParams.from_mapping(dict(self.plant))  # ValueError naming a bad field
        for c in self.controllers:  # names checked now, not in a worker
            Scenario(controller=c, task=self.task, condition=self.condition, configuration=self.configuration,
                     gains=self.gains, duration=self.duration, force_limit=self.force_limit, reference=self.reference)
        object.__setattr__(self, "band", check_band(self.band))

    def gains_of(self, controller: str) -> str:
        """The gain set ``controller`` runs with: ``gains``, or where it is None each
        controller's default (``ipmj.gains.sets.default_gain_set``: a plug-in's own defaults)."""
        from ipmj.gains.sets import default_gain_set

        return (default_gain_set(controller, task=self.task, configuration=self.configuration)
                if self.gains is None else self.gains)

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def n_cells(self) -> int:
        """Points of the axes' product (per controller, per seed)."""
        return math.prod(a.count for a in self.axes)

    @property
    def n_runs(self) -> int:
        return len(self.controllers) * self.n_cells * self.seeds

    def points(self) -> Iterator[tuple[float, ...]]:
        """The axes' product, first axis slowest."""
        return itertools.product(*(a.values for a in self.axes))

    def cells(self) -> Iterator[Cell]:
        """Every run, lazily: per point, per seed, per controller."""
        for values in self.points():
            for k in range(self.seeds):
                for c in self.controllers:
                    yield Cell(c, values, k)

    def seed_of(self, cell: Cell) -> int:
        return cell_seed(tuple(zip(self.axis_names, cell.values)), cell.seed_index)

    def definition(self) -> dict[str, Any]:
        """The grid as JSON-safe data (``sweep.json``): two sweeps with equal definitions are
        the same sweep. It holds each controller's resolved gain data too (``gains_data``), so
        that a sweep resumed after the tuned gains changed (``ipmj tune``, ``--tuned-gains``)
        is refused rather than mixed. ``ValueError`` if a controller has no such gain set."""
        from ipmj.gains.sets import resolve_gains
        from ipmj.runs.scenario import Scenario

        gains = {c: resolve_gains(Scenario(controller=c, task=self.task, configuration=self.configuration,
                                           gains=self.gains_of(c))) for c in self.controllers}
        return {"controllers": list(self.controllers), "task": self.task, "configuration": self.configuration,
                "condition": self.condition, "gains": self.gains, "seeds": self.seeds, "duration": self.duration,
                "force_limit": None if math.isinf(self.force_limit) else self.force_limit,
                "axes": [a.as_dict() for a in self.axes], "gains_data": json.loads(json.dumps(gains)),
                **({} if self.plant is None else {"plant": dict(self.plant)}),
                **({} if self.reference == "step" else {"reference": self.reference}),
                **({} if self.band == SETTLING_BAND else {"band": self.band})}

    @classmethod
    def from_definition(cls, d: dict[str, Any]) -> "Grid":
        axes = tuple(Axis(a["name"], a["start"], a["stop"], a["count"]) for a in d["axes"])
        fl = d.get("force_limit")
        plant = d.get("plant")
        return cls(tuple(d["controllers"]), d["task"], d["configuration"], d["condition"], d["gains"], d["seeds"],
                   d["duration"], math.inf if fl is None else fl, axes,
                   None if plant is None else tuple((k, float(v)) for k, v in plant.items()),
                   d.get("reference", "step"), d.get("band", SETTLING_BAND))

    def spec(self, gains_data: dict[str, Any] | None = None) -> dict[str, Any]:
        """What a worker needs to run any cell (small, picklable), the gains included: each
        controller's gain-set name (``gain_sets``) and its resolved data (``gains_data``:
        ``definition()``'s, or the ``gains_data`` given, ``sweep.json``'s). A worker runs the
        data handed to it and looks nothing up by name, so that a worker with another install
        or another tuned-gains file runs the gains the sweep records."""
        if gains_data is None:
            gains_data = self.definition()["gains_data"]
        missing = [c for c in self.controllers if c not in gains_data]
        if missing:
            raise ValueError(f"gains_data must hold the gains of every controller; {', '.join(missing)} missing")
        return {"task": self.task, "configuration": self.configuration, "condition": self.condition,
                "gains": self.gains, "duration": self.duration, "force_limit": self.force_limit,
                "axes": self.axis_names, "plant": None if self.plant is None else dict(self.plant),
                "reference": self.reference,
                "gain_sets": {c: self.gains_of(c) for c in self.controllers},
                "gains_data": {c: gains_data[c] for c in self.controllers}}

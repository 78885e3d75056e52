"""Option types and checks shared by the sub-commands of ``ipmj`` (and the table scripts).

An option type is an argparse ``type=``: it returns the value or raises
``argparse.ArgumentTypeError`` with a one-line message that states the allowed range, which
the parser prints as one line before exiting with status 2. The same option has the same type
in every sub-command: ``DURATION``, ``JOBS``, ``BUDGET``, ``SEED``, ``SEED_COUNT``, ``FPS``,
``PIXELS``, ``TABLES``, ``AXIS``, ``MP4_PATH``, ``JSON_PATH``, ``LAYOUT_PATH``, ``SCENE_RATE``,
``PORT``, ``SPEED``, ``WAIT``, ``TUNE``, ``TUNED_GAINS`` and the plant options
``CART_DAMPING``, ``PIVOT_DAMPING``, ``CART_COULOMB``, ``FORCE_LIMIT`` and the sensor options
``SENSOR_NOISE``, ``QUANTIZATION``, ``DELAY``. A user error found after
parsing is a ``CliError``: ``main`` prints it as one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NoReturn

from ipmj.plant.parameters import PLANT_OPTIONS
from ipmj.settings import SETTLING_BAND, JobSettings

__all__ = [
    "CliError", "OneLineParser", "IntRange", "FloatRange", "FloatRangeOrNone", "TableList", "AxisOption", "AXIS",
    "PathWithSuffix", "TunedGainsFile", "one_line",
    "CONTROL_TICK", "MAX_DURATION", "RUN_BYTES_PER_SECOND", "MAX_JOBS", "MAX_BUDGET", "MAX_RESTARTS", "MAX_SEED",
    "MAX_SEED_COUNT", "MAX_FPS", "MAX_PIXELS", "MIN_PIXELS",
    "DURATION", "JOBS", "BUDGET", "RESTARTS", "SEED", "SEED_COUNT", "FPS", "PIXELS", "TABLES", "MP4_PATH", "JSON_PATH",
    "LAYOUT_PATH", "SCENE_RATE", "PORT", "SPEED", "WAIT", "TUNE", "TUNED_GAINS", "CART_DAMPING", "PIVOT_DAMPING", "CART_COULOMB", "ROD_FRACTION", "PLANT_OPTION_TYPES", "add_plant_options", "plant_options_of", "BAND", "add_band_option", "add_reference_option", "job_settings_of", "FORCE_LIMIT", "ChannelNumbers",
    "WholeTicks", "SENSOR_NOISE", "QUANTIZATION", "DELAY", "output_folder", "writable_file", "use_tuned_gains", "use_plant_file",
]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def one_line(text: str) -> str:
    """``text`` with every non-printable character escaped, so that it prints as one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``PROG: error: MESSAGE`` (status 2):
    no usage block (``--help`` shows it), control characters of the input escaped."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


def _shown(text: Any, width: int = 40) -> str:
    r = repr(text)
    return r if len(r) <= width else r[: width - 4] + "...'"


def _num(v: float) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _range(low: str, high: str, unit: str, low_why: str, high_why: str) -> str:
    # "from 0.001 s (one tick) to 600 s (...)"; the unit once, at the end, when the minimum has no note.
    u = f" {unit}" if unit else ""
    first = f"{low}{u} ({low_why})" if low_why else low
    return f"from {first} to {high}{u}" + (f" ({high_why})" if high_why else "")


#: Control period of every run, s (``ipmj.loop.simulation.simulate``'s default, which ``run_scenario`` uses).
CONTROL_TICK = 0.001
#: Memory a run keeps per simulated second, bytes: 19 float64 per tick at 1 kHz (time, the
#: state's 4, reference, commanded and applied force, disturbance, and up to 10 controller
#: internals: the hybrid's), as ``ipmj.loop.simulation.Run`` holds them; its log takes about as much on disk.
RUN_BYTES_PER_SECOND = 19 * 8 * round(1 / CONTROL_TICK)
#: Longest ``--duration``, s: about 91 MB of run in memory (and as much of log on disk).
MAX_DURATION = 600.0
#: Most worker processes: 4 per CPU core here (the runs are CPU-bound; more only cost memory,
#: a whole Python process with MuJoCo each).
MAX_JOBS = 4 * (os.cpu_count() or 1)
#: Largest tuning budget, cost evaluations per search (each a candidate's runs over the task's
#: conditions, so that many make a long search: ``benchmarks/bench_batch.py`` measures the
#: evaluations per second; the default cap of the hybrid's 15 parameters is 37500,
#: ``ipmj.tuning.default_evaluations``).
MAX_BUDGET = 100_000
#: Most restarts of a tuning search.
MAX_RESTARTS = 20
#: Largest ``--seed``: a signed 64-bit integer (what other tools reading the logs hold).
MAX_SEED = 2**63 - 1
#: Most noise seeds per disturbance table (the runs grow in proportion; the default is 5).
MAX_SEED_COUNT = 100
#: Most frames per second of a video: one frame per control tick.
MAX_FPS = 1000.0
#: Frame sizes, pixels (even, for H.264's yuv420p): 16 up to 4096 (4K, H.264 level 5.1).
MIN_PIXELS, MAX_PIXELS = 16, 4096


@dataclasses.dataclass(frozen=True)
class IntRange:
    """An option type: an integer from ``minimum`` to ``maximum`` (``even``: even only).

    ``low`` and ``high`` say why the bounds are what they are, ``kind`` what the value is
    (all shown in the message)."""

    minimum: int
    maximum: int
    unit: str = ""
    low: str = ""
    high: str = ""
    even: bool = False
    kind: str = "an integer"

    def __call__(self, text: str) -> int:
        try:
            value = int(str(text).strip())
        except ValueError:
            value = None
        if value is None or not self.minimum <= value <= self.maximum or (self.even and value % 2):
            raise argparse.ArgumentTypeError(self.describe() + f", got {_shown(text)}")
        return value

    def describe(self) -> str:
        """``must be an integer from ... to ...``, with the reasons."""
        return f"must be {self.kind} " + _range(str(self.minimum), str(self.maximum), self.unit, self.low, self.high)


@dataclasses.dataclass(frozen=True)
class FloatRange:
    """An option type: a number from ``minimum`` to ``maximum`` (both included)."""

    minimum: float
    maximum: float
    unit: str = ""
    low: str = ""
    high: str = ""

    def __call__(self, text: str) -> float:
        try:
            value = float(str(text).strip())
        except ValueError:
            value = math.nan
        if not self.minimum <= value <= self.maximum:  # NaN fails too
            raise argparse.ArgumentTypeError(self.describe() + f", got {_shown(text)}")
        return value

    def describe(self) -> str:
        return "must be a number " + _range(_num(self.minimum), _num(self.maximum), self.unit, self.low, self.high)


@dataclasses.dataclass(frozen=True)
class FloatRangeOrNone(FloatRange):
    """An option type: ``none`` (returned as ``math.inf``: no limit) or a number from
    ``minimum`` to ``maximum``."""

    def __call__(self, text: str) -> float:
        if str(text).strip().lower() == "none":
            return math.inf
        return super().__call__(text)

    def describe(self) -> str:
        return "must be none or a number " + _range(_num(self.minimum), _num(self.maximum), self.unit, self.low,
                                                     self.high)


@dataclasses.dataclass(frozen=True)
class ChannelNumbers:
    """An option type: one number for every state channel, or four comma-separated ones
    (theta, theta_dot, x, x_dot), each from 0 to ``maximum`` in the channel's ``units``."""

    maximum: float
    units: str = "rad, rad/s, m, m/s"

    def __call__(self, text: str) -> tuple[float, float, float, float]:
        parts = str(text).split(",")
        values = []
        for part in parts:
            try:
                values.append(float(part.strip()))
            except ValueError:
                values.append(math.nan)
        if len(values) not in (1, 4) or not all(0 <= v <= self.maximum for v in values):
            raise argparse.ArgumentTypeError(self.describe() + f", got {_shown(text)}")
        return tuple(values * 4 if len(values) == 1 else values)  # type: ignore[return-value]

    def describe(self) -> str:
        return (f"must be one number or four comma-separated numbers (theta, theta_dot, x, x_dot; "
                f"{self.units}), each from 0 to {_num(self.maximum)}")


@dataclasses.dataclass(frozen=True)
class WholeTicks(FloatRange):
    """An option type: seconds from ``minimum`` to ``maximum``, a whole number of control ticks."""

    def __call__(self, text: str) -> float:
        value = super().__call__(text)
        n = round(value / CONTROL_TICK)
        if abs(n * CONTROL_TICK - value) > 1e-9 * CONTROL_TICK:
            raise argparse.ArgumentTypeError(self.describe() + f", got {_shown(text)}")
        return value

    def describe(self) -> str:
        return super().describe() + f", a whole number of control ticks of {_num(CONTROL_TICK)} s"


@dataclasses.dataclass(frozen=True)
class TableList:
    """An option type: comma-separated paper tables (``IV,X`` or ``4,10``), at least one;
    returns their roman ids in the order given, each once."""

    def __call__(self, text: str) -> tuple[str, ...]:
        from ipmj.experiments.tables import TABLES, table

        names = [t.strip() for t in str(text).split(",") if t.strip()]
        allowed = f"one or more of {','.join(TABLES)} (or 4..15), comma-separated"
        if not names:
            raise argparse.ArgumentTypeError(f"must name {allowed}, got {_shown(text)}")
        ids = []
        for name in names:
            try:
                ids.append(table(name).id)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"must name {allowed}; {_shown(name)} is not a table") from None
        return tuple(dict.fromkeys(ids))


@dataclasses.dataclass(frozen=True)
class AxisOption:
    """An option type: a sweep axis ``NAME=START:STOP:COUNT`` (``ipmj.sweep.grid.parse_axis``);
    the message names the axis, the bad part and what is allowed."""

    def __call__(self, text: str):
        from ipmj.sweep.grid import parse_axis

        try:
            return parse_axis(str(text))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None


@dataclasses.dataclass(frozen=True)
class PathWithSuffix:
    """An option type: a file path ending in ``suffix`` (case-insensitive), as a ``Path``."""

    suffix: str
    what: str

    def __call__(self, text: str) -> Path:
        text = str(text)
        if "\x00" in text or not text.lower().endswith(self.suffix) or Path(text).name.lower() == self.suffix:
            raise argparse.ArgumentTypeError(
                f"must be a file name ending in {self.suffix} ({self.what}), got {_shown(text)}")
        return Path(text)


@dataclasses.dataclass(frozen=True)
class TunedGainsFile:
    """An option type: a readable tuned-gains file (what ``ipmj tune`` writes) whose every
    gain set is valid; returns its absolute path."""

    def __call__(self, text: str) -> Path:
        from ipmj.gains.sets import parse_tuned_gains

        text = str(text)
        try:
            if "\x00" in text or not text:
                raise ValueError("not a file name")
            path = Path(text).absolute()
            parse_tuned_gains(json.loads(path.read_text()), str(path))
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise argparse.ArgumentTypeError(
                f"must be a tuned-gains JSON file (as ipmj tune writes), got {_shown(text)}: "
                f"{one_line(why)[:200]}") from None
        return path


DURATION = FloatRange(
    CONTROL_TICK, MAX_DURATION, "s", "one control tick",
    f"a run keeps {RUN_BYTES_PER_SECOND // 1000} kB per simulated second in memory, "
    f"{RUN_BYTES_PER_SECOND * MAX_DURATION / 1e6:.0f} MB at the maximum")
JOBS = IntRange(1, MAX_JOBS, "", "", "4 worker processes per CPU core here: more only cost memory")
BUDGET = IntRange(2, MAX_BUDGET, "evaluations", "a CMA-ES population has at least two",
                  "hours per search at the maximum")
RESTARTS = IntRange(2, MAX_RESTARTS, "", "two restarts must agree", "each may use the whole budget left")
SEED = IntRange(0, MAX_SEED, "", "", "a signed 64-bit integer")
SEED_COUNT = IntRange(1, MAX_SEED_COUNT, "", "", "the runs grow in proportion")
FPS = FloatRange(1.0, MAX_FPS, "frames per second", "", "one frame per control tick")
SCENE_RATE = FloatRange(0.0, MAX_FPS, "frames per simulated second", "none", "one frame per control tick")
PORT = IntRange(0, 65535, "", "any free port", "")
SPEED = FloatRange(0.01, 1000.0, "times real time", "", "")
WAIT = FloatRange(0.0, 3600.0, "s", "", "")
TUNE = IntRange(0, 99, "", "ipmj's tuned-gains file", "")
PIXELS = IntRange(MIN_PIXELS, MAX_PIXELS, "", "", "4K; even for H.264", even=True, kind="an even number of pixels")
# The plant options (ipmj.plant.parameters.CartPoleParams). The damping bounds keep the decay time
# constants ((M + m) / b for the cart, 1.4 kg; I / c for the hinge, 0.026 kg m^2) at ten
# physics steps or more, where RK4 at 1 ms still resolves them.
PLANT_OPTION_TYPES: dict[str, FloatRange] = {o.name: FloatRange(o.low, o.high, o.unit, "", o.why_high)
                                             for o in PLANT_OPTIONS}
CART_DAMPING = PLANT_OPTION_TYPES["cart_damping"]
PIVOT_DAMPING = PLANT_OPTION_TYPES["pivot_damping"]
CART_COULOMB = PLANT_OPTION_TYPES["cart_coulomb"]
ROD_FRACTION = PLANT_OPTION_TYPES["rod_fraction"]
FORCE_LIMIT = FloatRangeOrNone(0.01, 10_000.0, "N", "", "")
# The sensor options (ipmj.plant.sensors): bounds far beyond any encoder's, finite so the text is checked.
SENSOR_NOISE = ChannelNumbers(1000.0)
QUANTIZATION = ChannelNumbers(1000.0)
DELAY = WholeTicks(0.0, 1.0, "s", "", "a second of dead time")
TABLES = TableList()
AXIS = AxisOption()
MP4_PATH = PathWithSuffix(".mp4", "an H.264 video")
JSON_PATH = PathWithSuffix(".json", "a JSON data file")
LAYOUT_PATH = PathWithSuffix(".json", "a Foxglove layout")
TUNED_GAINS = TunedGainsFile()


def output_folder(path: str | os.PathLike) -> Path:
    """``path`` as a folder to write into, made if missing; ``CliError`` if it cannot be written."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _probe(folder)
    except OSError as exc:
        raise CliError(f"cannot write to {one_line(str(folder))}: {exc.strerror or exc}") from None
    return folder


def _probe(folder: Path) -> None:
    # Creating a file proves we may write (os.access says yes to root on a read-only mount).
    fd, probe = tempfile.mkstemp(dir=folder, prefix=".ipmj-probe-", suffix=".partial")
    os.close(fd)
    os.unlink(probe)


def writable_file(path: Path) -> Path:
    """Check that a file can be written at ``path`` (its folder exists and takes files);
    creates nothing. ``CliError`` saying why not."""
    shown = one_line(str(path))
    if path.is_dir():
        raise CliError(f"cannot write {shown}: it is a folder")
    if not path.parent.is_dir():
        raise CliError(f"cannot write {shown}: folder {one_line(str(path.parent))} does not exist")
    try:
        _probe(path.parent)
    except OSError as exc:
        raise CliError(f"cannot write {shown}: {exc.strerror or exc}") from None
    return path


def use_tuned_gains(path: Path | None):
    """Within the block (and in the worker processes started in it) the ``tuned`` gain sets
    come from ``path`` (``ipmj.gains.sets.gains_file``); None: no change."""
    from ipmj.gains.sets import gains_file

    return gains_file(path)


@contextlib.contextmanager
def use_plant_file(path: str | None) -> Iterator[None]:
    """``--plant FILE``: within the block (and its worker processes) every run meets that
    file's plant (``ipmj.plant.files.plant_file``); None: no change. A file that fails
    validation is a ``CliError`` (one line), raised before the block runs."""
    from ipmj.plant.files import plant_file

    stack = contextlib.ExitStack()
    try:
        stack.enter_context(plant_file(path))  # the file is validated on entering
    except (OSError, ValueError) as exc:
        raise CliError(str(exc)) from None
    with stack:
        yield


def add_plant_options(p: argparse.ArgumentParser) -> None:
    """One flag per plant option (``ipmj.plant.parameters.PLANT_OPTIONS``): ``--cart-damping B``
    and the rest, each with its unit, range and help, default 0."""
    for o in PLANT_OPTIONS:
        kind = PLANT_OPTION_TYPES[o.name]
        unit = f", {o.unit}" if o.unit else ""
        p.add_argument(o.flag, type=kind, default=o.default, metavar=o.metavar,
                       help=f"{o.help}{unit}, {kind.minimum:g} to {kind.maximum:g} (default {o.default:g})")


def plant_options_of(args: argparse.Namespace) -> dict[str, float]:
    """The plant options a command was given, by field name (``add_plant_options``)."""
    return {o.name: getattr(args, o.name) for o in PLANT_OPTIONS}


#: ``--band``'s type: the settling band, a fraction (``ipmj.settings.check_band``'s range).
BAND = FloatRange(0.001, 0.5, "", "", "half the step")


def add_band_option(p: argparse.ArgumentParser) -> None:
    """``--band B``: the job's settling band (``ipmj.settings.JobSettings.band``)."""
    p.add_argument("--band", type=BAND, default=SETTLING_BAND, metavar="B",
                   help=f"the settling band, a fraction of the step, {BAND.minimum:g} to {BAND.maximum:g} "
                        f"(default {SETTLING_BAND:g}: the paper's 2%%)")


def add_reference_option(p: argparse.ArgumentParser) -> None:
    """``--reference R``: the task's reference signal (``ipmj.problem.tasks.reference_signal``)."""
    p.add_argument("--reference", default="step", metavar="R",
                   help="the task's reference: step (default), ramp (a constant-speed move to the step's value "
                        "over 1 s, then a hold) or ramp:T (over T s)")


def job_settings_of(args: argparse.Namespace) -> JobSettings:
    """The job settings a command starts with: the environment's (``ipmj.settings.from_environment``)
    and its ``--band`` (2% for a command without)."""
    from ipmj.settings import current

    return current().replace(band=getattr(args, "band", SETTLING_BAND))

"""The paper's Tables IV-XV and its claims, as data.

Each ``TableDef`` says what one table of section VI measures (task, signal, condition), on
which configuration the reproduction judges it (docs/design.md, "What the paper's equations really
describe"), and what the paper printed (``paper_tables.json``, a copy of the transcription
shipped inside the package so that nothing outside it is read at run time). Tables that the
paper fills from one simulation (VI.B: X/XI, XII/XIII, XIV/XV) share the run: ``run_group``.

``ClaimDef`` turns each claim of the paper into comparisons that can be checked on our numbers.
"""

from __future__ import annotations

import dataclasses
import json
from functools import lru_cache
from importlib import resources
from typing import Any

from ipmj.plant.parameters import ACTUATOR_LIMIT
from ipmj.problem.tasks import task as get_task
from ipmj.runs.scenario import Scenario

__all__ = [
    "DEFAULT_SEEDS", "QUICK_SEEDS", "QUICK_HORIZON", "FORCE_LIMIT", "BASELINES", "GAIN_CONTROLLERS", "LOG_RULES", "LOG_CHOICES", "CONTROLLERS", "CONFIGURATIONS", "GAINS", "INDEX_KEYS", "SECTION_CONFIGURATION",
    "TableDef", "ClaimDef", "Comparison", "TABLES", "CLAIMS", "SUMMARIES", "paper_data", "table",
    "table_ids", "other_configuration",
]

#: Noise seeds K of the full reproduction: paired differences over K seeds decide the noisy
#: claims (``ipmj.experiments.verdicts``).
DEFAULT_SEEDS = 20
#: Noise seeds K under ``--quick``.
QUICK_SEEDS = 3
#: The plant's force limit in every run of the reproduction, N: the hard actuator limit the
#: tuned gains are tuned under (``ipmj.plant.parameters.ACTUATOR_LIMIT``).
FORCE_LIMIT = ACTUATOR_LIMIT
#: Horizon of every run under ``--quick``, s (a smoke test, not the paper's protocol).
QUICK_HORIZON = 6.0
#: ``--logs``: which runs of a reproduction keep their full-rate MCAP log
#: (``benchmarks/bench_logging.py`` prints a log's size per simulated second). The other noise
#: seeds repeat seed 0's cell with another realisation, and a cell's runs that did not complete
#: mostly fail alike: one of them stands for the rest.
LOG_RULES = {
    "default": "noise seed 0 of every table cell and, in a cell whose runs did not all complete, "
               "the lowest noise seed that did not complete (at most two logs a cell); the runs of the "
               "independent tunes only with --logs all",
    "all": "every run",
    "none": "no run",
}
LOG_CHOICES = tuple(LOG_RULES)

#: Controllers every table compares, in the paper's column order.
CONTROLLERS = ("hybrid", "lqr", "pid")
#: Both configurations of the MJCF (docs/design.md).
CONFIGURATIONS = ("hanging", "upright")
#: Gain sets, the fair comparison (tuned) first; ``design`` is the paper's LQR procedure on the
#: correct model, which only LQR has (``ipmj.gains.sets``).
GAINS = ("tuned", "design", "paper")
#: The controllers each gain set has in the tables.
GAIN_CONTROLLERS = {"tuned": CONTROLLERS, "design": ("lqr",), "paper": CONTROLLERS}
#: The baselines a claim is judged against: which gain set each controller of a comparison
#: has. ``tuned`` is the fair comparison; ``design_lqr`` keeps the tuned hybrid and PID and puts
#: the paper's own LQR design on the correct model in place of the tuned LQR; ``paper`` is
#: every controller with the paper's printed gains.
BASELINES: dict[str, dict[str, str]] = {
    "tuned": {"hybrid": "tuned", "lqr": "tuned", "pid": "tuned"},
    "design_lqr": {"hybrid": "tuned", "lqr": "design", "pid": "tuned"},
    "paper": {"hybrid": "paper", "lqr": "paper", "pid": "paper"},
}
#: The paper's index names (paper_tables.json) -> ours (``ipmj.indices.evaluation``).
INDEX_KEYS = {"settling_s": "settling_time", "overshoot_pct": "overshoot_pct", "sse": "steady_state_error"}

#: Where each section runs and why (docs/design.md, "What the paper's equations really describe").
SECTION_CONFIGURATION: dict[str, tuple[str, str]] = {
    "VI.A": (
        "hanging",
        "Section VI.A controls the cart with a PID on the cart alone (Fig. 3, Table II), which "
        "only works when the pendulum hangs; the paper's equations (1)-(7) and its reported LQR "
        "gain also describe the hanging pendulum (errata 1, 4 and 6).",
    ),
    "VI.B": (
        "upright",
        "Section VI.B holds the pendulum vertically upright while the cart moves to 0.3 m: the "
        "inverted pendulum of the title. The paper's own gains are expected to fail there "
        "(errata 4 and 5); the tuned gains carry the comparison.",
    ),
}


def other_configuration(configuration: str) -> str:
    """The configuration a table is not judged on (reported in a section of its own)."""
    return "upright" if configuration == "hanging" else "hanging"


@lru_cache(maxsize=1)
def paper_data() -> dict[str, Any]:
    """The paper's transcribed tables and claims (``ipmj/experiments/paper_tables.json``)."""
    text = resources.files("ipmj.experiments").joinpath("paper_tables.json").read_text()
    return json.loads(text)


@dataclasses.dataclass(frozen=True)
class TableDef:
    """One of the paper's result tables.

    Attributes:
        id: roman numeral, ``"IV"`` ... ``"XV"``.
        number: the same as an integer (scripts are ``experiments/table_NN.py``).
        section: ``"VI.A"`` or ``"VI.B"``.
        task: ``position``, ``velocity`` or ``balance`` (``ipmj.problem.tasks.TASKS``).
        measure: ``cart position``, ``cart velocity`` or ``pendulum angle`` (``ipmj.indices.evaluation``).
        condition: a key of ``ipmj.problem.conditions.CONDITIONS``.
        paper_figure: the paper's response figure of this table.
        title: what the table shows, in words.
    """

    id: str
    number: int
    section: str
    task: str
    measure: str
    condition: str
    paper_figure: str
    title: str
    controllers: tuple[str, ...] = CONTROLLERS

    @property
    def primary_configuration(self) -> str:
        return SECTION_CONFIGURATION[self.section][0]

    @property
    def configuration_reason(self) -> str:
        return SECTION_CONFIGURATION[self.section][1]

    @property
    def run_group(self) -> tuple[str, str]:
        """(task, condition): tables with the same group are served by the same runs."""
        return (self.task, self.condition)

    @property
    def unit(self) -> str:
        return {"cart position": "m", "cart velocity": "m/s", "pendulum angle": "rad"}[self.measure]

    @property
    def reference(self) -> dict[str, Any]:
        """The reference of the measured signal: a step (m, m/s), or 0 rad for the angle."""
        step = get_task(self.task).reference
        if self.measure == "pendulum angle":
            return {"kind": "regulation", "value": 0.0, "unit": "rad",
                    "text": f"0 rad (upright held) while the cart steps to {step.amplitude:g} m"}
        return {"kind": "step", "value": step.amplitude, "start_s": step.start, "unit": self.unit,
                "text": f"step to {step.amplitude:g} {self.unit} at t = {step.start:g} s"}

    @property
    def paper_indices(self) -> tuple[str, ...]:
        """The indices the paper reports for this table (paper_tables.json's names)."""
        values = self.paper["hybrid"]
        return tuple(k for k in INDEX_KEYS if k in values)

    @property
    def paper(self) -> dict[str, dict[str, Any]]:
        """The paper's values per controller, exactly as transcribed (may hold 'not stable')."""
        entry = paper_data()["tables"][self.id]
        return {c: dict(entry[c]) for c in self.controllers}

    @property
    def caption_as_printed(self) -> str:
        return paper_data()["tables"][self.id]["caption_as_printed"]

    @property
    def noisy(self) -> bool:
        """Whether the condition is random: reported over several seeds too."""
        return self.condition == "disturbance"

    def scenario(self, controller: str, configuration: str, gains: str, seed: int = 0,
                 duration: float | None = None, tune: int = 0) -> Scenario:
        """The run behind one cell of this table (``duration``: s, None for the task's horizon;
        ``tune``: which independent tune the tuned gains come from), with the actuator limit
        ``FORCE_LIMIT``; its ``key`` is how the reproduction's results are looked up."""
        return Scenario(controller=controller, task=self.task, condition=self.condition,
                        configuration=configuration, gains=gains, seed=seed, duration=duration,
                        force_limit=FORCE_LIMIT, tune=tune)

    def controllers_for(self, gains: str) -> tuple[str, ...]:
        """The controllers of this table that gain set ``gains`` has (``GAIN_CONTROLLERS``)."""
        return tuple(c for c in self.controllers if c in GAIN_CONTROLLERS[gains])

    def describe(self) -> dict[str, Any]:
        return {
            "id": self.id, "number": self.number, "section": self.section, "task": self.task,
            "measure": self.measure, "unit": self.unit, "condition": self.condition,
            "reference": self.reference, "primary_configuration": self.primary_configuration,
            "configuration_reason": self.configuration_reason, "controllers": list(self.controllers),
            "paper_figure": self.paper_figure, "title": self.title,
            "caption_as_printed": self.caption_as_printed,
        }


TABLES: dict[str, TableDef] = {
    t.id: t
    for t in (
        TableDef("IV", 4, "VI.A", "position", "cart position", "nominal", "Fig. 7", "Cart position control, no disturbance"),
        TableDef("V", 5, "VI.A", "velocity", "cart velocity", "nominal", "Fig. 8", "Cart velocity response, no disturbance"),
        TableDef("VI", 6, "VI.A", "position", "cart position", "disturbance", "Fig. 9", "Cart position control, input noise"),
        TableDef("VII", 7, "VI.A", "velocity", "cart velocity", "disturbance", "Fig. 10", "Cart velocity response, input noise"),
        TableDef("VIII", 8, "VI.A", "position", "cart position", "mass_variation", "Fig. 11", "Cart position control, cart mass +20%"),
        TableDef("IX", 9, "VI.A", "velocity", "cart velocity", "mass_variation", "Fig. 12", "Cart velocity response, cart mass +20%"),
        TableDef("X", 10, "VI.B", "balance", "cart position", "nominal", "Fig. 17", "Simultaneous control: cart position, no disturbance"),
        TableDef("XI", 11, "VI.B", "balance", "pendulum angle", "nominal", "Fig. 18", "Simultaneous control: pendulum angle, no disturbance"),
        TableDef("XII", 12, "VI.B", "balance", "cart position", "disturbance", "Fig. 19", "Simultaneous control: cart position, input noise"),
        TableDef("XIII", 13, "VI.B", "balance", "pendulum angle", "disturbance", "Fig. 20", "Simultaneous control: pendulum angle, input noise"),
        TableDef("XIV", 14, "VI.B", "balance", "cart position", "mass_length_variation", "Fig. 21", "Simultaneous control: cart position, length +5% and cart mass +15%"),
        TableDef("XV", 15, "VI.B", "balance", "pendulum angle", "mass_length_variation", "Fig. 22", "Simultaneous control: pendulum angle, length +5% and cart mass +15%"),
    )
}


def table_ids() -> tuple[str, ...]:
    return tuple(TABLES)


def table(table_id: str) -> TableDef:
    """The table ``table_id`` (roman, e.g. ``"IV"``, or its number, ``"4"``)."""
    key = str(table_id).strip().upper()
    for t in TABLES.values():
        if key in (t.id, str(t.number), f"{t.number:02d}"):
            return t
    raise ValueError(f"table must be one of {', '.join(TABLES)} (or 4..15); got {table_id!r}")


#: The paper's summary figures (Figs. 13-16 and 23-26): one bar chart per group of tables.
SUMMARIES: dict[str, dict[str, Any]] = {
    "A_position": {"title": "VI.A cart position control", "tables": ("IV", "VI", "VIII"), "paper_figures": "Figs. 13-14"},
    "A_velocity": {"title": "VI.A cart velocity response", "tables": ("V", "VII", "IX"), "paper_figures": "Figs. 15-16"},
    "B_position": {"title": "VI.B cart position (simultaneous control)", "tables": ("X", "XII", "XIV"), "paper_figures": "Figs. 23-24"},
    "B_angle": {"title": "VI.B pendulum angle (simultaneous control)", "tables": ("XI", "XIII", "XV"), "paper_figures": "Figs. 25-26"},
}


@dataclasses.dataclass(frozen=True)
class Comparison:
    """``a`` is better than ``b`` in ``index`` on ``table``: ratio a/b < 1.

    Attributes:
        table: roman id.
        index: our index name (``settling_time`` or ``overshoot_pct``).
        a, b: controllers.
        paper_pct: a/b in percent as the paper's text states it (None where it states none).
    """

    table: str
    index: str
    a: str
    b: str
    paper_pct: float | None = None


@dataclasses.dataclass(frozen=True)
class ClaimDef:
    """A claim of the paper made checkable.

    ``kind``: ``ratios`` (holds if every comparison holds, ``ipmj.experiments.verdicts``) or
    ``fails_vs_stabilises`` (holds if ``failing`` falls or does not settle while ``stabilising``
    settles, on ``table``).
    """

    id: str
    kind: str
    comparisons: tuple[Comparison, ...] = ()
    table: str = ""
    failing: str = ""
    stabilising: str = ""

    @property
    def text(self) -> str:
        return self._paper()["text"]

    @property
    def tables_text(self) -> str:
        return self._paper()["table"]

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers the claim compares."""
        if self.kind == "ratios":
            return tuple(dict.fromkeys(x for c in self.comparisons for x in (c.a, c.b)))
        return (self.failing, self.stabilising)

    @property
    def tables(self) -> tuple[str, ...]:
        if self.kind == "ratios":
            return tuple(dict.fromkeys(c.table for c in self.comparisons))
        return (self.table,)

    def _paper(self) -> dict[str, Any]:
        for c in paper_data()["claims"]:
            if c["id"] == self.id:
                return c
        raise KeyError(f"claim {self.id} is not in paper_tables.json")


_S, _O = "settling_time", "overshoot_pct"

CLAIMS: tuple[ClaimDef, ...] = (
    ClaimDef("A-nominal-settling", "ratios", (Comparison("IV", _S, "hybrid", "pid", 54), Comparison("IV", _S, "hybrid", "lqr", 56))),
    ClaimDef("A-nominal-overshoot", "ratios", (Comparison("IV", _O, "hybrid", "pid", 3.45), Comparison("IV", _O, "hybrid", "lqr", 18.8))),
    ClaimDef("A-disturbance-settling", "ratios", (Comparison("VI", _S, "hybrid", "pid", 53), Comparison("VI", _S, "hybrid", "lqr", 49))),
    ClaimDef("A-disturbance-overshoot", "ratios", (Comparison("VI", _O, "hybrid", "pid", 4.2), Comparison("VI", _O, "hybrid", "lqr", 23.1))),
    ClaimDef("A-mass-variation", "fails_vs_stabilises", table="VIII", failing="lqr", stabilising="hybrid"),
    ClaimDef("B-nominal", "ratios", (
        Comparison("X", _S, "hybrid", "lqr", 67), Comparison("X", _S, "hybrid", "pid", 83),
        Comparison("X", _O, "hybrid", "lqr", 97.07), Comparison("X", _O, "hybrid", "pid", 10.5),
    )),
    ClaimDef("B-disturbance", "ratios", (Comparison("XII", _S, "hybrid", "lqr", 73), Comparison("XII", _S, "hybrid", "pid", 88.2))),
    # "Fastest, then PID, then LQR": hybrid < PID and PID < LQR in each condition's angle table.
    ClaimDef("B-angle", "ratios", tuple(
        Comparison(t, _S, a, b) for t in ("XI", "XIII", "XV") for a, b in (("hybrid", "pid"), ("pid", "lqr"))
    )),
)

"""Plug-in controllers (issue 22): the spec, the contract's keywords, every bad spec as one line
with status 2 before any run, a plug-in failing mid-run in a sweep, the log's record of the
spec and its replay, and the tuning search of a declared space."""

from __future__ import annotations

import csv
import itertools
import json
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ipmj import log

from ipmj.gains import plugins
from ipmj.cli import main
from ipmj.gains.plugins import PluginError, Tunable
from ipmj.runs.scenario import Scenario, replay, run_scenario

_names = itertools.count()

#: A controller of the contract: state feedback with one gain, and a tunable space.
GOOD = '''
class Damped:
    name = "damped"
    signal_names = ("last_force",)
    tunable_parameters = [{"name": "k", "lower": 0.1, "upper": 100.0, "default": 10.0}]

    def __init__(self, *, gains):
        self.k = gains.get("k", 10.0)
        self.u = 0.0

    def reset(self):
        self.u = 0.0

    def __call__(self, t, state, reference):
        self.u = self.k * (reference - state[3])
        return self.u

    def signals(self):
        return (self.u,)
'''


def plugin_module(tmp_path: Path, monkeypatch, source: str) -> str:
    """A fresh module (a new name each call: ``plugins.load`` caches per spec) holding
    ``source``, importable from ``tmp_path``; returns its name."""
    name = f"plugin_under_test_{next(_names)}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def one_line_error(capsys, argv: list[str]) -> str:
    """Run ``ipmj argv``; assert status 2 and one line on stderr; return that line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


# --- the spec and the contract --------------------------------------------------------------

BAD_SPECS = [
    # (module source, NAME, what the line says)
    ("raise RuntimeError('boom at import')\n", "Anything", "does not import (RuntimeError: boom at import)"),
    ("x = 1\n", "Nothing", "has no Nothing"),
    ("THING = 3\n", "THING", "names a int, not a class or factory"),
    ("def make():\n    return 3\n", "make", "returned a int, not a controller (missing name, signal_names"),
    ("def make(*, gains):\n    raise ValueError('no such gain set')\n", "make",
     "its factory raised ValueError: no such gain set"),
    ("class C:\n    tunable_parameters = [{'name': 'k', 'lower': 2.0, 'upper': 1.0}]\n", "C",
     "malformed tunable parameter: k: needs lower < upper"),
    ("class C:\n    tunable_parameters = [{'name': 'k', 'lower': 0.0, 'upper': 1.0}]\n", "C",
     "malformed tunable parameter: k: a log scale needs lower > 0"),
    ("class C:\n    tunable_parameters = [{'name': 'k', 'lower': 1.0, 'upper': 2.0, 'scale': 'cubic'}]\n", "C",
     "scale must be one of log, linear, got 'cubic'"),
    ("class C:\n    tunable_parameters = [Tunable('k', 1, 2), Tunable('k', 3, 4)]\n", "C",
     "tunable parameter 'k' is declared twice"),
    ("class C:\n    tunable_parameters = {'k': (1, 2)}\n", "C", "tunable_parameters must be a sequence"),
    ("class C:\n    @staticmethod\n    def tunable_parameters(task):\n        raise KeyError(task)\n", "C",
     "tunable_parameters raised KeyError"),
]


@pytest.mark.parametrize("source, attr, says", BAD_SPECS, ids=[s for _, _, s in BAD_SPECS])
def test_a_bad_spec_is_one_line_naming_it_with_status_2_before_any_run(source, attr, says, tmp_path, monkeypatch,
                                                                         capsys):
    name = plugin_module(tmp_path, monkeypatch, "from ipmj.gains.plugins import Tunable\n" + source)
    spec = f"{name}:{attr}"
    out = tmp_path / "out"
    line = one_line_error(capsys, ["run", "--controller", spec, "--out", str(out)])
    assert line.startswith("ipmj run: error: ") and spec in line and says in line, line
    assert not out.exists() or not any(out.iterdir())  # refused before any run
    sweep_out = tmp_path / "sweep"
    line = one_line_error(capsys, ["sweep", "--controller", "lqr", spec, "--axis", "M=1:1.2:2", "--duration", "0.1",
                                   "--out", str(sweep_out), "--no-progress"])
    assert spec in line and says in line
    assert not (sweep_out / "results.csv").exists()


@pytest.mark.parametrize("spec, says", [
    ("a.b:", "expected module.path:NAME"),
    ("a-b:C", "expected module.path:NAME"),
    ("not_a_family", "is neither one of hybrid, lqr, pid, mrac, fuzzy, nor module.path:NAME"),
    ("no_such_module_anywhere:C", "module no_such_module_anywhere does not import (ModuleNotFoundError"),
])
def test_a_malformed_or_unknown_spec_is_one_line(spec, says, capsys, tmp_path):
    line = one_line_error(capsys, ["run", "--controller", spec, "--out", str(tmp_path)])
    assert says in line and repr(spec) in line


def test_bad_specs_are_refused_by_tune_and_reproduce_before_any_run(tmp_path, monkeypatch, capsys):
    name = plugin_module(tmp_path, monkeypatch, GOOD + "\nclass Fixed(Damped):\n    tunable_parameters = ()\n")
    line = one_line_error(capsys, ["tune", "--controller", f"{name}:Fixed", "--budget", "4",
                                   "--out", str(tmp_path / "t.json")])
    assert "declares no tunable parameters" in line and not (tmp_path / "t.json").exists()
    broken = plugin_module(tmp_path, monkeypatch, "def make(*, task):\n    raise ValueError(f'no {task}')\n")
    line = one_line_error(capsys, ["reproduce", "--quick", "--tables", "VI", "--controller", f"{broken}:make",
                                   "--out", str(tmp_path / "rep"), "--no-progress"])
    assert "its factory raised ValueError: no position" in line
    assert not (tmp_path / "rep" / "REPORT.md").exists()
    shipped = str(Path(plugins.__file__).parents[1] / "tuned_gains.json")
    line = one_line_error(capsys, ["reproduce", "--quick", "--tables", "VI", "--gains", shipped,
                                   "--out", str(tmp_path / "rep")])
    assert line == "ipmj reproduce: error: --gains FILE is the gains of --controller SPEC; pass --controller too"


def test_the_factory_gets_only_the_keywords_it_accepts(tmp_path, monkeypatch):
    name = plugin_module(tmp_path, monkeypatch, GOOD + '''
SEEN = []

def only_task(*, task):
    SEEN.append(("only_task", task))
    return Damped(gains={})

def everything(**kwargs):
    SEEN.append(("everything", tuple(sorted(kwargs))))
    return Damped(gains=kwargs["gains"])
''')
    for attr in ("only_task", "everything"):
        plugins.build(f"{name}:{attr}", task="velocity", configuration="upright", params=None, control_period=0.001,
                      gains={})
    assert sys.modules[name].SEEN == [("only_task", "velocity"),
                                      ("everything", ("configuration", "control_period", "force_limit", "gains", "params",
                                                      "task"))]
    assert plugins.load(f"{name}:only_task").keywords == ("task",)


def test_gains_are_checked_against_the_declared_space(tmp_path, monkeypatch):
    spec = plugin_module(tmp_path, monkeypatch, GOOD) + ":Damped"
    assert plugins.check_gains(spec, {"k": 3}, task="position", configuration="upright") == {"k": 3.0}
    with pytest.raises(PluginError, match=r"unknown gain 'kp'; its tunable parameters: k$"):
        plugins.check_gains(spec, {"kp": 3}, task="position", configuration="upright")
    with pytest.raises(PluginError, match=r"gain 'k' must be a finite number, got nan$"):
        plugins.check_gains(spec, {"k": math.nan}, task="position", configuration="upright")


def test_a_tunable_default_is_the_middle_of_its_scale():
    assert Tunable("k", 1.0, 100.0).default == pytest.approx(10.0, rel=1e-15)
    assert Tunable("k", -1.0, 3.0, scale="linear").default == 1.0
    with pytest.raises(ValueError, match="default must be a number from 1.0 to 2.0, got 5"):
        Tunable("k", 1.0, 2.0, default=5)


def test_spec_stem_is_a_file_name_part():
    assert plugins.spec_stem("examples.pole_placement:PolePlacement") == "examples.pole_placement-PolePlacement"
    assert plugins.spec_stem("lqr") == "lqr"


# --- runs, logs, replay ---------------------------------------------------------------------

def test_a_plugin_run_logs_its_spec_gains_and_versions_and_replays_exactly(tmp_path, monkeypatch, capsys):
    spec = plugin_module(tmp_path, monkeypatch, GOOD) + ":Damped"
    out = tmp_path / "run"
    assert main(["run", "--controller", spec, "--task", "velocity", "--configuration", "hanging", "--duration", "1",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert f"{spec} (default gains), task velocity" in printed.out
    assert "has no compiled twin" in printed.err and printed.err.count("\n") == 1  # the one-line note
    (mcap,) = out.glob("*.mcap")
    logged = log.read(mcap)
    assert logged.metadata["scenario"]["controller"] == spec and logged.metadata["gains"] == {}
    assert logged.metadata["plugin"]["spec"] == spec and "ipmj" in logged.metadata["plugin"]
    assert logged.internal_names == ("last_force",)
    assert main(["replay", str(mcap), "--controller", spec]) == 0  # a plug-in module replays only when named
    assert "largest difference from the logged trajectory: 0" in capsys.readouterr().out


def test_replay_of_a_log_whose_spec_no_longer_imports_is_one_line(tmp_path, monkeypatch, capsys):
    name = plugin_module(tmp_path, monkeypatch, GOOD)
    run = run_scenario(Scenario(controller=f"{name}:Damped", task="velocity", duration=0.05))
    assert run.status == "completed"
    log.write(run, tmp_path / "run.mcap")
    (tmp_path / f"{name}.py").unlink()
    sys.modules.pop(name)
    plugins.load.cache_clear()
    line = one_line_error(capsys, ["replay", str(tmp_path / "run.mcap"), "--controller", f"{name}:Damped"])
    assert line.startswith(f"ipmj replay: error: controller spec '{name}:Damped': module {name} does not import")


def test_a_plugin_with_gains_runs_them_and_replays_them_from_the_log(tmp_path, monkeypatch):
    spec = plugin_module(tmp_path, monkeypatch, GOOD) + ":Damped"
    run = run_scenario(Scenario(controller=spec, task="velocity", duration=0.2), gains={"k": 40.0})
    slower = run_scenario(Scenario(controller=spec, task="velocity", duration=0.2), gains={"k": 4.0})
    assert not (run.force_commanded == slower.force_commanded).all()  # the gain is used
    log.write(run, tmp_path / "run.mcap")
    logged = log.read(tmp_path / "run.mcap")
    assert logged.metadata["gains"] == {"k": 40.0}
    rerun = replay(logged, controller=spec)
    assert (rerun.state == run.state).all() and (rerun.force_commanded == run.force_commanded).all()


def test_a_law_that_ignores_the_reference_completes_without_a_settling_time(tmp_path, monkeypatch):
    name = plugin_module(tmp_path, monkeypatch, GOOD + "\nclass Idle(Damped):\n    def __call__(self, t, s, r):\n"
                                                       "        return 0.0\n")
    from ipmj.indices.evaluation import evaluate
    from ipmj.problem.tasks import task as get_task

    # Upright at rest, no force: the cart stays at exactly 0 (the step size is 0.0: it raised before)
    run = run_scenario(Scenario(controller=f"{name}:Idle", task="velocity", configuration="upright", duration=1.0))
    indices = evaluate(run, get_task("velocity"), "cart velocity")["indices"]
    assert run.status == "completed" and indices["settling_time"] is None and indices["overshoot_pct"] is None
    assert indices["steady_state_error"] > 0  # it never moved towards the reference


FAILING = GOOD + '''

class RaisesLater(Damped):
    def __call__(self, t, state, reference):
        if t >= 0.05:
            raise ZeroDivisionError("the law divided by zero")
        return 0.0


class NotFinite(Damped):
    def __call__(self, t, state, reference):
        return float("nan") if t >= 0.03 else 0.0
'''


def test_a_plugin_failing_mid_run_in_a_sweep_leaves_every_other_row(tmp_path, monkeypatch, capsys):
    name = plugin_module(tmp_path, monkeypatch, FAILING)
    monkeypatch.chdir(tmp_path)  # the workers import the plug-ins from the working folder
    out = tmp_path / "sweep"
    assert main(["sweep", "--controller", "lqr", f"{name}:RaisesLater", f"{name}:NotFinite", f"{name}:Damped",
                 "--task", "velocity", "--configuration", "hanging", "--axis", "M=1:1.2:2", "--duration", "0.2",
                 "--jobs", "2", "--out", str(out), "--no-progress"]) == 0
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8
    by = {}
    for r in rows:
        by.setdefault(r["controller"].split(":")[-1], []).append(r)
    assert all(r["status"] == "completed" for r in by["lqr"] + by["Damped"])
    assert all(r["status"] == "error" and "controller raised ZeroDivisionError: the law divided by zero" in r["reason"]
               and r["end_time"] == "0.05" for r in by["RaisesLater"])
    assert all(r["status"] == "error" and "nan" in r["reason"] for r in by["NotFinite"])
    summary = (out / "SUMMARY.md").read_text()
    assert "- Did not complete: 2 error; 2 with `controller raised ZeroDivisionError: the law divided by zero`." in summary


# --- tuning ---------------------------------------------------------------------------------

def test_tune_searches_the_declared_space_and_run_reads_the_file(tmp_path, monkeypatch, capsys):
    name = plugin_module(tmp_path, monkeypatch, GOOD)
    monkeypatch.chdir(tmp_path)
    spec = f"{name}:Damped"
    gains_file = tmp_path / "gains.json"
    assert main(["tune", "--controller", spec, "--configurations", "hanging", "--tasks", "velocity", "--budget", "6",
                 "--jobs", "1", "--out", str(gains_file)]) == 0
    data = json.loads(gains_file.read_text())
    k = data["gains"][spec]["hanging"]["velocity"]["k"]
    assert 0.1 <= k <= 100.0
    record = data["search"][spec]["hanging"]["velocity"]
    assert record["parameters"] == ["k"] and record["evaluations"] == 6
    out = tmp_path / "run"
    assert main(["run", "--controller", spec, "--task", "velocity", "--configuration", "hanging", "--duration", "0.2",
                 "--gains", "tuned", "--tuned-gains", str(gains_file), "--out", str(out)]) == 0
    (mcap,) = out.glob("*.mcap")
    assert log.read(mcap).metadata["gains"] == {"k": k}
    capsys.readouterr()
    line = one_line_error(capsys, ["run", "--controller", spec, "--task", "position", "--gains", "tuned",
                                   "--tuned-gains", str(gains_file), "--out", str(out)])
    assert spec in line and "position" in line


def test_a_one_parameter_search_runs_cma_on_a_second_coordinate_it_ignores():
    import numpy as np

    from ipmj.tuning.search import search

    seen = []

    def cost(xs):
        seen.extend(x.shape for x in xs)
        return [float((x[0] - 3.0) ** 2) for x in xs]

    result = search(cost, np.array([5.0]), np.random.default_rng(0), evaluations=900)
    assert set(seen) == {(1,)} and result["x"].shape == (1,)
    assert abs(result["x"][0] - 3.0) < 1e-3 and result["best"] < 1e-6


# --- a compiled step ------------------------------------------------------------------------

COMPILED = GOOD + '''
import numba
import numpy as np


def damped_step(parameters, memory, state, t, reference, signals):
    u = parameters[0] * (reference - state[3])
    memory[0] += t
    signals[0] = u
    return u


class Compiled(Damped):
    def __init__(self, *, gains):
        super().__init__(gains=gains)
        self.parameters = np.array([self.k])
        self.memory = np.zeros(1)
        self.compiled_step = STEP

    def reset(self):
        super().reset()
        self.memory[:] = 0.0

    def __call__(self, t, state, reference):
        self.memory[0] += t
        self.u = self.k * (reference - state[3])
        return self.u


STEP = numba.njit(damped_step)
WRONG = numba.njit(lambda parameters, memory, state, t, reference, signals: 1.01 * parameters[0] * (reference - state[3]))


class Wrong(Compiled):
    def __init__(self, *, gains):
        super().__init__(gains=gains)
        self.compiled_step = WRONG


class NotCompiled(Compiled):
    def __init__(self, *, gains):
        super().__init__(gains=gains)
        self.compiled_step = damped_step
'''


def test_a_compiled_step_runs_natively_equal_to_its_python_run(tmp_path, monkeypatch, recwarn):
    import numpy as np

    from ipmj.loop.native.lower import supports
    from ipmj.runs.scenario import run_scenarios

    spec = plugin_module(tmp_path, monkeypatch, COMPILED) + ":Compiled"
    s = Scenario(controller=spec, task="velocity", configuration="hanging", duration=0.5)
    python, native = run_scenario(s, engine="python"), run_scenario(s)
    assert supports(plugins.build(spec, task="velocity", configuration="hanging", params=None, control_period=0.001))
    assert not [w for w in recwarn if "compiled twin" in str(w.message)]  # no Python-engine note
    assert python.status == native.status == "completed" and len(python) == len(native) == 500
    for name in ("state", "force_commanded", "internals"):  # the promise: 1e-12
        a, b = getattr(python, name), getattr(native, name)
        assert np.allclose(a, b, rtol=0, atol=1e-12 * max(1.0, float(np.abs(a).max()))), name
    # The batch path (runs stepped together in one model) gives each the same run.
    together = run_scenarios([s, Scenario(controller=spec, task="velocity", configuration="hanging", duration=0.5,
                                          seed=1)] * 2)
    assert all((r.state == native.state).all() for r in together)


def test_a_compiled_step_that_differs_from_its_object_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    name = plugin_module(tmp_path, monkeypatch, COMPILED)
    line = one_line_error(capsys, ["run", "--controller", f"{name}:Wrong", "--task", "velocity",
                                   "--out", str(tmp_path / "out")])
    assert f"controller spec '{name}:Wrong': its compiled step differs from its Python object (" in line
    assert "state by up to" in line and line.endswith("refused")
    line = one_line_error(capsys, ["run", "--controller", f"{name}:NotCompiled", "--task", "velocity",
                                   "--out", str(tmp_path / "out")])
    assert "compiled_step must be a numba.njit function, got function" in line


def test_a_plugin_failing_mid_run_in_a_reproduction_is_an_error_row_and_the_rest_goes_on(tmp_path, monkeypatch,
                                                                                        capsys):
    name = plugin_module(tmp_path, monkeypatch, FAILING)
    monkeypatch.chdir(tmp_path)
    spec = f"{name}:RaisesLater"
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--tables", "IV", "--controller", spec, "--out", str(out),
                 "--no-progress", "--logs", "none"]) == 0
    doc = json.loads((out / "results.json").read_text())
    for conf in ("upright", "hanging"):
        results = doc["tables"]["IV"]["results"][conf]
        mine = results["plugin"]["controllers"][spec]
        assert mine["status"] == "error", mine
        assert all(entry["status"] != "error" for g in ("paper", "tuned") for entry in results[g]["controllers"].values())
    report = (out / "REPORT.md").read_text()
    row = next(x for x in report.splitlines() if x.startswith(f"| default | `{spec}` |"))
    assert "error" in row
    assert all(c["verdict"] in ("does not hold", "inconclusive") for c in doc["plugin"]["comparisons"])


def test_an_overshoot_comparison_says_each_side_s_overshoot():
    # The plug-in section's "why" cell (issue 32): an overshoot comparison gives overshoots.
    from ipmj.experiments import analysis
    from ipmj.experiments.tables import TABLES

    tdef = TABLES["IV"]
    assert not tdef.noisy
    entry = {"settled": True, "ours": {"settling_time": 0.3114, "overshoot_pct": 0.5234}, "state": "settled"}
    assert analysis.says(tdef, "mine", entry, "overshoot_pct") == "mine overshot 0.523 %"
    assert analysis.says(tdef, "mine", entry, "settling_time") == analysis.says(tdef, "mine", entry) == \
        "mine settled in 0.311 s"


def test_an_integer_tunable_is_searched_as_whole_numbers_within_its_bounds():
    from ipmj.tuning.problems import UNIT, Parameter

    t = Tunable("horizon", 5, 60, scale="linear", integer=True)
    assert t.default == 32.0  # the middle, 32.5, rounded (half to even)
    for bad, message in [(dict(lower=5.5), "whole-number bounds and default, got lower 5.5"),
                         (dict(default=7.25), "got default 7.25"), (dict(integer=1), "integer must be True or False")]:
        with pytest.raises(ValueError, match=message):
            Tunable(**{"name": "n", "lower": 5, "upper": 60, "scale": "linear", "integer": True, **bad})
    p = Parameter(("horizon",), 5, 60, scale="linear", integer=True)
    values = [p.from_unit(u) for u in np.linspace(-1.0, UNIT + 1.0, 241)]
    assert all(type(v) is int and 5 <= v <= 60 for v in values) and set(values) == set(range(5, 61))
    assert p.from_unit(p.to_unit(17)) == 17
    q = Parameter(("n",), 2, 20, integer=True)  # on the log scale too
    assert {q.from_unit(u) for u in np.linspace(0.0, UNIT, 401)} == set(range(2, 21))


def test_an_integer_gain_must_be_a_whole_number():
    # The MPC's horizon and period are whole numbers: a gains file's 30.0 is 30, its 2.5 is refused.
    assert plugins.check_gains("mpc", {"horizon": 30.0, "q_x": 3}, task="position", configuration="hanging") \
        == {"horizon": 30, "q_x": 3.0}
    with pytest.raises(PluginError, match=r"gain 'period_ticks' must be a whole number, got 2.5$"):
        plugins.check_gains("mpc", {"period_ticks": 2.5}, task="position", configuration="hanging")

"""A sweep's folder and its work items (issue 40): one writer per folder (``.sweep.lock``), one
row per cell (``ResultsTable.sort`` drops duplicates, sorting on disk in pieces), ``error``
rows run again on resume, failures of the environment fail the sweep instead of becoming rows,
and each worker runs the gains ``sweep.json`` records, never a lookup of its own."""

from __future__ import annotations

import copy
import csv
import io
import json
import os
import subprocess
import sys
from contextlib import redirect_stderr
from pathlib import Path

import pytest

from ipmj.cli import main
from ipmj.sweep import Grid, parse_axis, sweep
from ipmj.sweep import results as results_module
from ipmj.sweep.results import ResultsTable, columns, format_row
from ipmj.sweep.run import LOCK_NAME, SweepBusy, run_batch, run_cell, sweep_lock

ROOT = Path(__file__).resolve().parents[1]
#: A tiny sweep: 2 controllers x 3 masses, 0.2 s runs (6 rows).
AXIS = "M=1:2:3"
COMMAND = ["sweep", "--controller", "lqr", "pid", "--axis", AXIS, "--duration", "0.2", "--jobs", "1",
           "--no-progress"]


def tiny_grid() -> Grid:
    return Grid(("lqr", "pid"), "balance", "upright", "nominal", "tuned", 1, 0.2, 20.0, (parse_axis(AXIS),))


def table_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def cells_of(rows: list[dict[str, str]]) -> list[tuple[str, str]]:
    return [(r["controller"], r["M"]) for r in rows]


def run_main(argv: list[str]) -> tuple[int, str]:
    """``ipmj ARGV``'s exit status and stderr (argparse's errors exit)."""
    err = io.StringIO()
    with redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as e:
            status = e.code
    return status, err.getvalue()


def unopened(path: Path) -> ResultsTable:
    """A table of the tiny grid at ``path`` (made empty, closed): what is written there next
    is sorted as it is, not repaired by an opening."""
    t = ResultsTable(path, tiny_grid())
    t.close()
    return t


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished tiny sweep (its table is the one every cell's rows are compared with)."""
    out = tmp_path_factory.mktemp("finished")
    r = sweep(tiny_grid(), out, progress=False, maps=False)
    assert r["ran"] == 6
    return out


# --- one writer per folder --------------------------------------------------------------------

_HOLD_LOCK = """
import fcntl, os, sys
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, b"pid %d on a test" % os.getpid())
print("locked", flush=True)
sys.stdin.readline()
"""


def test_a_second_sweep_into_a_busy_folder_is_refused_in_one_line(tmp_path):
    # Another process holds the folder's lock (a sweep at work): the sweep is refused at once,
    # in one line, and writes nothing. Killed, that process leaves no stale lock.
    out = tmp_path / "busy"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(out / LOCK_NAME)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        status, err = run_main([*COMMAND, "--out", str(out)])
        assert status == 2 and err.count("\n") == 1, err
        assert "is busy: another sweep (pid" in err and LOCK_NAME in err and "use another --out" in err
        assert not (out / "results.csv").exists() and not (out / "sweep.json").exists()
        with pytest.raises(SweepBusy):
            sweep(tiny_grid(), out, progress=False, maps=False)
    finally:
        holder.kill()
        holder.wait()
    assert sweep(tiny_grid(), out, progress=False, maps=False)["ran"] == 6  # the OS released the lock


def test_the_lock_is_held_for_the_sweep_s_life_and_released_after(tmp_path):
    seen = []

    def on_rows(n):  # while the sweep appends: a second writer is refused
        with pytest.raises(SweepBusy):
            with sweep_lock(tmp_path):
                pass
        seen.append(n)

    sweep(tiny_grid(), tmp_path, progress=False, maps=False, on_rows=on_rows)
    assert seen
    with sweep_lock(tmp_path):  # released once it ended
        pass


def test_two_writers_of_one_table_leave_one_row_per_cell(finished, tmp_path):
    # The interleaving, replayed (what the lock now prevents): two sweeps open the
    # table with nothing done, both append every cell's row, one sorts. One row per cell.
    g = tiny_grid()
    (tmp_path / "sweep.json").write_text(json.dumps(g.definition(), indent=2) + "\n")
    first, second = ResultsTable(tmp_path / "results.csv", g), ResultsTable(tmp_path / "results.csv", g)
    assert first.done == second.done == set()
    work = (g.spec(), [(c, g.seed_of(c)) for c in g.cells()])
    second.append(run_batch(work))
    first.append(run_batch(work))
    second.close()
    first.sort()
    rows = table_rows(tmp_path / "results.csv")
    assert cells_of(rows) == cells_of(table_rows(finished / "results.csv")) and first.rows == 6
    # A sweep in sequence after that runs nothing and keeps one row per cell.
    assert sweep(g, tmp_path, progress=False, maps=False)["ran"] == 0
    assert len(table_rows(tmp_path / "results.csv")) == 6


def test_creating_the_table_never_replaces_one_already_there(finished, tmp_path):
    # A writer that saw no table a moment ago, and creates it now that another one wrote rows.
    path = tmp_path / "results.csv"
    t = unopened(path)
    path.write_bytes((finished / "results.csv").read_bytes())
    t._create()
    assert path.read_bytes() == (finished / "results.csv").read_bytes()


# --- sort: one row per cell, on disk ----------------------------------------------------------

def _messy_table(finished: Path, path: Path) -> list[dict[str, str]]:
    """``finished``'s rows shuffled, each cell's repeated: for cell 0 an error, two completed
    rows (wall_s 1 then 2) and an error after them; for cell 1 two errors alone."""
    g = tiny_grid()
    rows = table_rows(finished / "results.csv")
    lines = []
    for i, r in enumerate(rows):
        if i == 0:
            lines += [{**r, "status": "error", "reason": "E1"}, {**r, "wall_s": "1.0"}, {**r, "wall_s": "2.0"},
                      {**r, "status": "error", "reason": "E2"}]
        elif i == 1:
            lines += [{**r, "status": "error", "reason": "E3"}, {**r, "status": "error", "reason": "E4"}]
        else:
            lines += [r, r]
    lines = lines[::-1]  # not in the grid's order
    header = columns(g)
    path.write_text(",".join(header) + "\n" + "".join(format_row(r, header) for r in lines))
    return rows


def test_sort_drops_duplicates_keeping_the_last_row_that_is_not_an_error(finished, tmp_path):
    path = tmp_path / "results.csv"
    t = unopened(path)
    rows = _messy_table(finished, path)
    t.sort()
    out = table_rows(path)
    assert cells_of(out) == cells_of(rows) and len(out) == 6
    assert out[0]["status"] != "error" and out[0]["wall_s"] == "1.0"  # the last non-error (reversed order)
    assert out[1]["status"] == "error" and out[1]["reason"] == "E3"  # errors alone: the last of them
    assert out[2:] == rows[2:]
    assert t.rows == 6 and t.failed == sum(r["status"] != "completed" for r in out)


@pytest.mark.parametrize("piece", [1, 2, 5])
def test_sort_in_tiny_pieces_gives_the_in_memory_sort(finished, tmp_path, monkeypatch, piece):
    paths = [tmp_path / "a" / "results.csv", tmp_path / "b" / "results.csv"]
    tables = []
    for p in paths:
        p.parent.mkdir()
        tables.append(unopened(p))
        _messy_table(finished, p)
    whole, pieces = tables
    whole.sort(piece=10_000)  # one piece: sorted in memory
    monkeypatch.setattr(results_module, "SORT_FAN_IN", 2)  # merged two runs at a time: several passes
    pieces.sort(piece=piece)
    assert paths[1].read_bytes() == paths[0].read_bytes()
    assert cells_of(table_rows(paths[1])) == cells_of(table_rows(finished / "results.csv"))
    assert sorted(os.listdir(paths[1].parent)) == ["results.csv"]  # no temporary left
    with pytest.raises(ValueError, match="piece must be a whole number of rows of at least 1, got 0"):
        pieces.sort(piece=0)


# --- error rows run again ---------------------------------------------------------------------

def test_an_error_row_runs_again_on_resume(finished, tmp_path):
    g = tiny_grid()
    for name in ("sweep.json", "results.csv"):
        (tmp_path / name).write_bytes((finished / name).read_bytes())
    rows = table_rows(finished / "results.csv")
    broken = [{**r, "status": "error", "reason": "FileNotFoundError: gone", "held": "0"} if i == 3 else r
              for i, r in enumerate(rows)]
    header = columns(g)
    (tmp_path / "results.csv").write_text(",".join(header) + "\n" + "".join(format_row(r, header) for r in broken))
    with ResultsTable(tmp_path / "results.csv", g) as t:
        assert len(t.done) == 5 and t.rows == 6
    r = sweep(g, tmp_path, progress=False, maps=False)
    assert r["ran"] == 1 and r["failed"] == sum(x["status"] != "completed" for x in rows)
    strip = lambda rs: [{k: v for k, v in x.items() if k != "wall_s"} for x in rs]  # noqa: E731
    assert strip(table_rows(tmp_path / "results.csv")) == strip(rows)
    assert sweep(g, tmp_path, progress=False, maps=False)["ran"] == 0


def test_a_rerun_row_after_its_error_replaces_it_when_the_table_is_opened(finished, tmp_path):
    # Killed after the re-run's row was appended, before the sort: opening keeps the new row.
    g = tiny_grid()
    rows = table_rows(finished / "results.csv")
    header = columns(g)
    lines = [{**rows[0], "status": "error", "reason": "OSError: x"}, *rows]
    path = tmp_path / "results.csv"
    path.write_text(",".join(header) + "\n" + "".join(format_row(r, header) for r in lines))
    with ResultsTable(path, g) as t:
        assert len(t.done) == 6 and t.dropped == 1 and t.rows == 6
    assert table_rows(path) == rows


# --- failures of the environment are not results -----------------------------------------------

def test_a_missing_gains_file_fails_the_sweep_in_one_line_and_writes_no_row(tmp_path, monkeypatch):
    monkeypatch.setenv("IPMJ_TUNED_GAINS", str(tmp_path / "missing.json"))
    status, err = run_main([*COMMAND, "--out", str(tmp_path / "s")])
    assert status == 1 and err.count("\n") == 1 and "No such file or directory" in err and "missing.json" in err
    assert not (tmp_path / "s" / "results.csv").exists()
    monkeypatch.delenv("IPMJ_TUNED_GAINS")
    status, err = run_main([*COMMAND, "--out", str(tmp_path / "s"), "--tuned-gains", str(tmp_path / "missing.json")])
    assert status == 2 and err.count("\n") == 1 and "--tuned-gains" in err
    assert not (tmp_path / "s" / "results.csv").exists()


@pytest.mark.parametrize("exc,words", [
    (FileNotFoundError(2, "No such file or directory", "/gone/tuned_gains.json"),
     "error: No such file or directory: /gone/tuned_gains.json"),
    (MemoryError(), "error: out of memory in a run of the sweep"),
])
def test_an_environment_failure_in_a_run_fails_the_sweep_and_writes_no_row(tmp_path, monkeypatch, exc, words):
    # What a worker meets when its environment fails (a file gone, no memory) ends the sweep
    # in one line (status 1): no "error" row that a resume would count as done.
    import ipmj.runs.scenario

    def fail(*args, **kwargs):
        raise exc

    monkeypatch.setattr(ipmj.runs.scenario, "scenario_run", fail)
    got, err = run_main([*COMMAND, "--out", str(tmp_path)])
    assert got == 1 and err.count("\n") == 1 and words in err, err
    assert table_rows(tmp_path / "results.csv") == []
    g = tiny_grid()
    cell = next(g.cells())
    with pytest.raises(type(exc)):
        run_cell(g.spec(), cell, g.seed_of(cell))


PLUGIN = """
class Damped:
    name = "damped"
    signal_names = ("force",)

    def __init__(self):
        self.u = 0.0

    def reset(self):
        self.u = 0.0

    def __call__(self, t, state, reference):
        self.u = 10.0 * (reference - state[3])
        return self.u

    def signals(self):
        return (self.u,)
"""


def test_a_plugin_a_worker_cannot_import_fails_the_sweep_in_one_line(tmp_path, monkeypatch):
    # The head imports the plug-in; the worker's install lacks it: one line (status 2), no row.
    import importlib

    import ipmj.sweep.run as run
    from ipmj.gains import plugins

    name = "plugin_gone_in_the_worker"
    (tmp_path / f"{name}.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))

    def worker(batch):
        (tmp_path / f"{name}.py").unlink(missing_ok=True)
        sys.modules.pop(name, None)
        importlib.invalidate_caches()
        plugins.load.cache_clear()
        return run_batch(batch)

    monkeypatch.setattr(run, "run_batch", worker)
    status, err = run_main(["sweep", "--controller", f"{name}:Damped", "--task", "velocity", "--configuration",
                            "hanging", "--axis", AXIS, "--duration", "0.2", "--jobs", "1", "--no-progress",
                            "--out", str(tmp_path / "s")])
    errors = [line for line in err.splitlines() if "note:" not in line]  # the Python engine's note aside
    assert status == 2 and len(errors) == 1 and f"module {name} does not import" in errors[0], err
    assert table_rows(tmp_path / "s" / "results.csv") == []


def test_a_plugin_that_refuses_its_options_is_a_row_not_a_failure(tmp_path, monkeypatch):
    # A plug-in that loads but whose factory refuses the cell (a PluginError too) fails that run
    # alone, as a law's ValueError does.
    from ipmj.runs.failures import environment_failure
    from ipmj.gains.plugins import PluginError

    assert environment_failure(PluginError("its factory raised ValueError: no"), "mpc") is False
    assert environment_failure(PluginError("does not import"), "no_such_module_here:X") is True
    assert environment_failure(ValueError("infeasible"), "lqr") is False
    assert environment_failure(PermissionError(13, "denied"), "lqr") is True


def test_the_reproduction_and_the_tuning_raise_an_environment_failure(monkeypatch):
    # The same rule outside the sweeps: a reproduction's job and a tuning candidate's run raise
    # a missing file or an unloadable plug-in; a plug-in's refusal of its gains is still a cost.
    import ipmj.runs.scenario
    from ipmj.experiments.runner import Job, run_job, run_jobs_together
    from ipmj.gains.plugins import PluginError
    from ipmj.runs.scenario import Scenario
    from ipmj.tuning.cost import INFEASIBLE, evaluate_batch

    job = Job(Scenario("lqr", "balance", duration=0.1), ("cart position",))
    mpc = Scenario("mpc", "balance", duration=0.1)
    raised: list[BaseException] = []

    def fail(*args, **kwargs):
        raise raised[0]

    monkeypatch.setattr(ipmj.runs.scenario, "scenario_run", fail)
    raised[:] = [FileNotFoundError(2, "No such file or directory", "/gone/tuned_gains.json")]
    for call in (lambda: run_job(job), lambda: run_jobs_together([job]), lambda: evaluate_batch([(mpc, {})])):
        with pytest.raises(FileNotFoundError):
            call()
    raised[:] = [PluginError("controller spec 'mpc': its factory raised ValueError: no")]
    cost, info = evaluate_batch([(mpc, {})])[0]
    assert cost == INFEASIBLE + 0.1 and info["status"] == "error"  # it loads: its gains refused
    assert run_job(Job(mpc, ("cart position",)))["status"] == "error"

    def unloadable(spec):
        raise PluginError(f"controller spec {spec!r}: module x does not import")

    import ipmj.runs.failures as failures

    monkeypatch.setattr(failures, "load_plugin", unloadable)
    with pytest.raises(PluginError):
        evaluate_batch([(mpc, {})])
    with pytest.raises(PluginError):
        run_job(Job(mpc, ("cart position",)))


# --- the gains travel with the work ------------------------------------------------------------

def test_a_worker_runs_the_gains_handed_to_it(finished, tmp_path, monkeypatch):
    g = tiny_grid()
    spec = g.spec()
    assert spec["gains_data"] == json.loads((finished / "sweep.json").read_text())["gains_data"]
    cell = next(c for c in g.cells() if c.controller == "lqr")
    other = copy.deepcopy(spec)
    other["gains_data"]["lqr"]["R"] *= 4.0
    mine, theirs = run_cell(spec, cell, g.seed_of(cell)), run_cell(other, cell, g.seed_of(cell))
    assert mine["control_effort"] != theirs["control_effort"]  # the handed gains ran
    assert run_batch((other, [(cell, g.seed_of(cell))]))[0]["control_effort"] == theirs["control_effort"]
    with pytest.raises(ValueError, match="must hand over the gains of every controller.*lqr missing"):
        run_batch(({k: v for k, v in spec.items() if k != "gains_data"}, [(cell, g.seed_of(cell))]))
    # A worker whose own tuned-gains file differs (another install) still runs sweep.json's.
    data = json.loads((ROOT / "ipmj" / "tuned_gains.json").read_text())
    data["gains"]["lqr"]["upright"]["balance"]["R"] *= 4.0
    (tmp_path / "other.json").write_text(json.dumps(data))
    import ipmj.sweep.run as run

    def worker(batch):  # the batch runs where the lookup by name would give other gains
        with monkeypatch.context() as m:
            m.setenv("IPMJ_TUNED_GAINS", str(tmp_path / "other.json"))
            return run_batch(batch)

    monkeypatch.setattr(run, "run_batch", worker)
    sweep(g, tmp_path / "s", progress=False, maps=False)
    strip = lambda rs: [{k: v for k, v in x.items() if k != "wall_s"} for x in rs]  # noqa: E731
    assert strip(table_rows(tmp_path / "s" / "results.csv")) == strip(table_rows(finished / "results.csv"))

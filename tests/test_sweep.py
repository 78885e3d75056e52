"""``ipmj sweep`` (issue 13): axes, the grid's rows, resuming, a changed grid, the maps and the
summary, a SIGKILL mid-sweep, and the run's plant parameters."""

from __future__ import annotations

import csv
import io
import math
import os
import select
import signal
import subprocess
import sys
from contextlib import redirect_stderr
from pathlib import Path

import numpy as np
import pytest

from ipmj.cli import main
from ipmj.plant.parameters import TABLE_I
from ipmj.runs.scenario import Scenario, replay, run_scenario
from ipmj.sweep import Axis, Grid, GridChanged, parse_axis, sweep
from ipmj.sweep.grid import AXES, cell_seed
from ipmj.sweep.maps import stable_region, aggregate
from ipmj.sweep.results import ResultsTable, columns

ROOT = Path(__file__).resolve().parents[1]
#: The issue's command, with 1 s runs in place of 4 s (the same grid: 48 rows).
COMMAND = ["sweep", "--controller", "lqr", "hybrid", "--task", "balance", "--configuration", "upright",
           "--axis", "M=0.6:2.4:4", "--axis", "l=0.3:0.45:3", "--seeds", "2", "--duration", "1",
           "--condition", "disturbance", "--no-progress"]


def grid_of(seeds: int = 2) -> Grid:
    return Grid(("lqr", "hybrid"), "balance", "upright", "disturbance", "tuned", seeds, 1.0, 20.0,
                (parse_axis("M=0.6:2.4:4"), parse_axis("l=0.3:0.45:3")))


def rows_of(path: Path) -> list[tuple]:
    """The table's rows without the wall time, sorted: order-independent comparison."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return sorted(tuple((k, v) for k, v in r.items() if k != "wall_s") for r in rows)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "ref"
    assert main([*COMMAND, "--out", str(out), "--jobs", "1"]) == 0
    return out


# --- axes -----------------------------------------------------------------------------------

def test_an_axis_is_evenly_spaced_with_both_ends_included():
    a = parse_axis("M=0.6:2.4:4")
    assert a.values == (0.6, 1.2, 1.8, 2.4) and a.values[0] == 0.6 and a.values[-1] == 2.4
    assert parse_axis("l=0.3:0.45:3").values == pytest.approx((0.3, 0.375, 0.45), abs=1e-15)
    assert parse_axis(" g = 9.8:9.8:1").values == (9.8,)
    assert parse_axis("delay=0:0.004:5").values == pytest.approx((0, 0.001, 0.002, 0.003, 0.004), abs=1e-15)


@pytest.mark.parametrize("text,words", [
    ("M0.6:2.4:4", ["NAME=START:STOP:COUNT", "M, m, l, g"]),
    ("M=0.6:2.4", ["NAME=START:STOP:COUNT"]),
    ("Q=1:2:3", ["'Q' is not a parameter", "cart_damping"]),
    ("M=x:2.4:4", ["START must be a number", "from 0.01 to 100 kg", "'x'"]),
    ("M=0.6:nan:4", ["STOP must be a number"]),
    ("M=0:2.4:4", ["M must be from 0.01 to 100 kg (cart mass)", "START 0"]),
    ("l=0.3:20:4", ["l must be from 0.01 to 10 m", "STOP 20"]),
    ("M=0.6:2.4:0", ["COUNT must be a whole number from 1 to 1000", "0"]),
    ("M=0.6:2.4:2.5", ["COUNT must be a whole number", "'2.5'"]),
    ("M=0.6:2.4:1", ["one value needs START equal to STOP"]),
    ("delay=0:0.0015:2", ["whole number of 0.001 s ticks", "0.0015"]),
    ("pivot_damping=0:2:3", ["from 0 to 1 N m s/rad", "STOP 2"]),
])
def test_a_bad_axis_is_one_line_naming_the_axis_and_what_is_allowed(text, words):
    with pytest.raises(ValueError) as e:
        parse_axis(text)
    msg = str(e.value)
    assert "\n" not in msg and repr(text)[1:6] in msg
    for w in words:
        assert w in msg, (w, msg)
    err = io.StringIO()
    with redirect_stderr(err):
        with pytest.raises(SystemExit) as e:
            main(["sweep", "--controller", "lqr", "--axis", text, "--out", "x"])
    assert e.value.code == 2 and err.getvalue().count("\n") == 1 and words[0] in err.getvalue()


def test_the_axis_bounds_are_those_of_the_run_options():
    from ipmj.cli.options import CART_COULOMB, CART_DAMPING, DELAY, FORCE_LIMIT, PIVOT_DAMPING

    for name, opt in {"cart_damping": CART_DAMPING, "pivot_damping": PIVOT_DAMPING, "cart_coulomb": CART_COULOMB,
                      "force_limit": FORCE_LIMIT, "delay": DELAY}.items():
        assert (AXES[name].minimum, AXES[name].maximum) == (opt.minimum, opt.maximum), name


def test_a_grid_refuses_a_repeated_axis_and_no_axis():
    with pytest.raises(ValueError, match="M is given twice"):
        Grid(("lqr",), "balance", "upright", "nominal", "tuned", 1, 1.0, 20.0, (parse_axis("M=1:2:2"),) * 2)
    with pytest.raises(ValueError, match="at least one axis"):
        Grid(("lqr",), "balance", "upright", "nominal", "tuned", 1, 1.0, 20.0, ())


def test_a_run_seed_depends_on_its_coordinates_only():
    g = grid_of()
    cells = list(g.cells())
    seeds = {c.key: g.seed_of(c) for c in cells}
    assert len(cells) == 48 and len({c.key for c in cells}) == 48
    # The controllers of a cell meet the same noise; different cells, different seeds.
    assert all(seeds[("lqr", c.values, c.seed_index)] == seeds[("hybrid", c.values, c.seed_index)] for c in cells)
    assert len(set(seeds.values())) == 24
    assert all(0 <= s < 2**63 for s in seeds.values())
    assert cell_seed((("M", 0.6), ("l", 0.3)), 1) == cell_seed((("M", 0.6), ("l", 0.3)), 1)
    assert cell_seed((("M", 0.6), ("l", 0.3)), 1) != cell_seed((("M", 0.6), ("m", 0.3)), 1)


# --- the plant a run meets --------------------------------------------------------------------

def test_params_vary_the_plant_not_the_design():
    s = Scenario("lqr", "balance", duration=0.3)
    run = run_scenario(s, params={"M": 2.0, "l": 0.4})
    assert run.metadata["params"]["M"] == 2.0 and run.metadata["params"]["l"] == 0.4
    assert run.metadata["design_params"]["M"] == TABLE_I.M and run.metadata["plant_params"] == {"M": 2.0, "l": 0.4}
    nominal = run_scenario(s)
    assert nominal.metadata["params"]["M"] == TABLE_I.M and "plant_params" not in nominal.metadata
    assert not np.array_equal(run.state, nominal.state)
    # The condition's variation scales the swept value (mass_variation: M x 1.2).
    varied = run_scenario(Scenario("lqr", "balance", "mass_variation", duration=0.1), params={"M": 2.0})
    assert varied.metadata["params"]["M"] == pytest.approx(2.4, rel=1e-15)
    again = replay(run)
    assert np.array_equal(again.state, run.state) and again.metadata["params"] == run.metadata["params"]
    with pytest.raises(ValueError, match="plant options"):
        run_scenario(s, params={"force_limit": 3.0})


def test_a_batch_of_cells_stepped_together_gives_the_rows_of_each_cell_alone(tmp_path):
    # run_batch steps a batch's runs in one model (ipmj.loop.simulation.simulate_batch): its rows are
    # run_cell's, wall times aside, with gravity and dry friction on axes (cells of another g
    # batch apart; dry friction runs alone) and a cell that cannot be built (MRAC handed gains
    # its law refuses: a row, not a crash).
    from ipmj.sweep.run import run_batch, run_cell

    g = Grid(("lqr", "hybrid", "mrac"), "balance", "upright", "disturbance", "tuned", 2, 0.5, 20.0,
             (parse_axis("M=0.6:2.4:2"), parse_axis("g=9.8:10.8:2"), parse_axis("cart_coulomb=0:0.2:2")))
    spec, cells = g.spec(), [(c, g.seed_of(c)) for c in g.cells()]
    spec["gains_data"]["mrac"]["channels"]["angle"]["reference_frequency"] = -1.0
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    together = run_batch((spec, cells))
    assert [strip(r) for r in together] == [strip(run_cell(spec, c, seed)) for c, seed in cells]
    statuses = {r["controller"]: r["status"] for r in together}
    assert statuses["mrac"] == "error" and statuses["lqr"] != "error" and len(together) == 48
    assert "reference_frequency must be positive" in next(r["reason"] for r in together if r["controller"] == "mrac")


# --- the table, resumed -----------------------------------------------------------------------

def test_the_issue_command_writes_48_rows_maps_and_a_summary(reference):
    with open(reference / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 48 and list(rows[0]) == columns(grid_of())
    assert len({(r["controller"], r["M"], r["l"], r["seed_index"]) for r in rows}) == 48
    assert {r["controller"] for r in rows} == {"lqr", "hybrid"} and {r["M"] for r in rows} == {"0.6", "1.2", "1.8", "2.4"}
    assert all(r["status"] in ("completed", "fell", "diverged") and r["task"] == "balance" for r in rows)
    for name in ("lqr.png", "hybrid.png"):
        assert (reference / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # A held run completed with a settled cart; the others did not.
    for r in rows:
        assert (r["held"] == "1") == (r["status"] == "completed" and r["x_settling_time"] != "")


def test_the_summary_bounds_are_those_of_the_table(reference):
    with open(reference / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    text = (reference / "SUMMARY.md").read_text()
    for c in ("lqr", "hybrid"):
        held: dict[tuple, list[bool]] = {}
        for r in rows:
            if r["controller"] == c:
                held.setdefault((float(r["M"]), float(r["l"])), []).append(r["held"] == "1")
        stable = [p for p, h in held.items() if all(h)]
        section = text.split(f"## {c}\n")[1].split("##")[0]
        assert f"{sum(map(sum, held.values()))} of 24 runs held; every seed held in {len(stable)} of 12 cells" in section
        if stable:
            assert f"- M: {min(p[0] for p in stable):g} to {max(p[0] for p in stable):g} kg" in section
            assert f"- l: {min(p[1] for p in stable):g} to {max(p[1] for p in stable):g} m" in section
        region = stable_region(grid_of(), aggregate(grid_of(), reference)[c])
        assert region["cells"] == len(stable)


def test_deleted_and_cut_rows_run_again_into_the_same_table(reference, tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    for name in ("sweep.json", "results.csv"):
        (out / name).write_bytes((reference / name).read_bytes())
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    kept = [lines[0]] + [ln for i, ln in enumerate(lines[1:]) if i % 5 != 2]
    kept[-1] = kept[-1][: len(kept[-1]) // 2]  # a last line cut short by a kill
    (out / "results.csv").write_text("".join(kept))
    result = sweep(grid_of(), out, jobs=1, progress=False, maps=False)
    assert result["dropped"] == 1 and result["ran"] == 48 - (len(kept) - 2)
    assert rows_of(out / "results.csv") == rows_of(reference / "results.csv")
    # Finished: running again runs nothing.
    assert sweep(grid_of(), out, jobs=1, progress=False, maps=False)["ran"] == 0


def test_a_cut_header_and_duplicate_rows_are_dropped(tmp_path):
    g = Grid(("lqr",), "balance", "upright", "nominal", "tuned", 1, 0.2, 20.0, (parse_axis("M=1:2:2"),))
    cut = tmp_path / "cut.csv"
    cut.write_text("M,l,contr")
    with ResultsTable(cut, g) as t:
        assert t.done == set() and cut.read_text() == ",".join(columns(g)) + "\n"
    sweep(g, tmp_path / "s", progress=False, maps=False)
    path = tmp_path / "s" / "results.csv"
    text = path.read_text()
    path.write_text(text + text.splitlines(keepends=True)[1] + "not,a,row\n")
    with ResultsTable(path, g) as t:
        assert t.dropped == 2 and len(t.done) == 2
    assert path.read_text() == text


def test_a_changed_grid_is_refused(reference, tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "sweep.json").write_bytes((reference / "sweep.json").read_bytes())
    with pytest.raises(GridChanged, match="seeds differ"):
        sweep(grid_of(seeds=3), out, progress=False)
    err = io.StringIO()
    with redirect_stderr(err):
        status = main([*[("M=0.6:2.4:5" if a == "M=0.6:2.4:4" else a) for a in COMMAND], "--out", str(out)])
    assert status == 2 and "holds a sweep of another grid (axes differ" in err.getvalue()
    assert err.getvalue().count("\n") == 1 and not (out / "results.csv").exists()


#: ``ipmj sweep`` (argv) whose second batch waits before it runs, the first one's rows in the
#: table, until the test signals it: a kill part-way that no machine's speed or load moves (a
#: sweep watched from outside could write its last batch, or end, before the signal came).
_PAUSED_SWEEP = """
import sys
from ipmj.cli import gl, main
with gl.gl_off():  # as main would: no OpenGL for mujoco, imported here
    import ipmj.sweep.run as run
real, calls = run.run_batch, []
def run_batch(batch):
    calls.append(batch)
    if len(calls) == 2:
        print("second batch", flush=True)
        sys.stdin.readline()  # until killed
    return real(batch)
run.run_batch = run_batch
sys.exit(main(sys.argv[1:]))
"""


def _paused_sweep(out: Path) -> subprocess.Popen:
    """The issue's sweep into ``out`` (one worker: the batches run in that process), once it
    waits in its second batch (or the test fails)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", _PAUSED_SWEEP, *COMMAND, "--out", str(out), "--jobs", "1"],
                            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 300)  # the bound only guards against a hang
    if not ready or proc.stdout.readline() != "second batch\n":
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"the sweep did not wait in its second batch ({proc.returncode}): {err[-2000:]}")
    return proc


def test_a_sigkilled_sweep_resumes_into_the_same_table(reference, tmp_path):
    out = tmp_path / "killed"
    proc = _paused_sweep(out)
    table = out / "results.csv"
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    before = table.read_text().count("\n") - 1
    assert 5 <= before < 48, before
    assert sweep(grid_of(), out, jobs=1, progress=False, maps=False)["ran"] == 48 - before
    assert rows_of(table) == rows_of(reference / "results.csv")


def test_a_local_pool_gives_the_same_rows(reference, tmp_path):
    result = sweep(grid_of(), tmp_path, jobs=2, progress=False, maps=False)
    assert result["ran"] == 48 and rows_of(tmp_path / "results.csv") == rows_of(reference / "results.csv")
    assert (tmp_path / "results.csv").read_text().splitlines()[1].split(",")[:3] == ["0.6", "0.3", "lqr"]


def test_address_needs_the_ray_backend(tmp_path):
    err = io.StringIO()
    with redirect_stderr(err):
        status = main([*COMMAND, "--out", str(tmp_path), "--address", "auto"])
    assert status == 2 and "--address ('auto') needs --backend ray" in err.getvalue()


def test_no_ray_is_one_line_naming_the_extra(monkeypatch):
    from ipmj.runs.backends import RAY_MISSING, BackendUnavailable, open_pool

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(BackendUnavailable) as e:
        open_pool("ray", jobs=2)
    assert str(e.value) == RAY_MISSING == "--backend ray needs the ray extra: pip install 'ipmj[ray]'"
    with pytest.raises(ValueError, match="backend must be one of local, ray"):
        open_pool("dask")
    assert math.isfinite(TABLE_I.M)


def test_sigterm_ends_a_sweep_with_one_line_and_whole_rows(tmp_path):
    out = tmp_path / "termed"
    proc = _paused_sweep(out)
    table = out / "results.csv"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143 and err.strip().splitlines()[-1] == "ipmj sweep: terminated"
    text = table.read_text()
    assert text.endswith("\n") and 3 <= text.count("\n") - 1 < 48
    assert not [p for p in out.iterdir() if p.name.endswith(".partial")]


def test_tune_passes_the_backend_to_the_tuning(monkeypatch, tmp_path):
    from ipmj import tuning

    calls = []

    def tune_all(**kw):
        calls.append({k: kw.get(k, "default") for k in ("backend", "address", "jobs")})
        return {"gains": {}}

    monkeypatch.setattr(tuning, "tune_all", tune_all)
    monkeypatch.setattr(tuning, "write", lambda data, path: Path(path).write_text("{}"))
    base = ["tune", "--controllers", "lqr", "--out", str(tmp_path / "g.json"), "--force", "--jobs", "2"]
    assert main(base) == 0 and calls[-1] == {"backend": "default", "address": "default", "jobs": 2}
    assert main([*base, "--backend", "ray", "--address", "auto"]) == 0
    assert calls[-1] == {"backend": "ray", "address": "auto", "jobs": 2}
    err = io.StringIO()
    with redirect_stderr(err):  # an address is for Ray alone: refused before any tuning
        assert main([*base, "--address", "auto"]) == 2
    assert len(calls) == 2 and "address" in err.getvalue()


def test_reproduce_takes_the_backend_and_refuses_an_address_without_ray(monkeypatch, tmp_path):
    import ipmj.experiments.reproduce as rep

    seen = {}

    def fake(out, **kw):
        seen.update(kw)
        return {"claims": {}, "meta": {"runs": 0, "wall_s": 0.0}}

    monkeypatch.setattr(rep, "reproduce", fake)
    assert main(["reproduce", "--out", str(tmp_path), "--backend", "ray", "--address", "auto", "--quick"]) == 0
    assert seen["backend"] == "ray" and seen["address"] == "auto" and "--backend ray --address auto" in seen["command"]
    err = io.StringIO()
    with redirect_stderr(err):
        assert main(["reproduce", "--out", str(tmp_path), "--address", "auto"]) == 2
    assert "needs --backend ray" in err.getvalue()


def test_changed_tuned_gains_are_a_changed_grid(reference, tmp_path):
    import json

    from ipmj.cli.options import use_tuned_gains
    from ipmj.gains.sets import tuned_gains_path

    out = tmp_path / "s"
    out.mkdir()
    (out / "sweep.json").write_bytes((reference / "sweep.json").read_bytes())
    data = json.loads((ROOT / "ipmj" / "tuned_gains.json").read_text())
    assert tuned_gains_path() is None and "lqr" in data["gains"]
    data["gains"]["lqr"]["upright"]["balance"]["R"] *= 2.0  # another tuning of LQR
    other = tmp_path / "other.json"
    other.write_text(json.dumps(data))
    with use_tuned_gains(other), pytest.raises(GridChanged, match="gains_data differ"):
        sweep(grid_of(), out, progress=False)


def test_an_unreachable_cluster_is_one_line(tmp_path):
    err = io.StringIO()
    with redirect_stderr(err):
        status = main([*COMMAND, "--out", str(tmp_path), "--backend", "ray", "--address", "127.0.0.1:1"])
    assert status == 2 and err.getvalue().count("\n") == 1
    assert "ipmj sweep: error: --backend ray could not reach a Ray cluster at 127.0.0.1:1" in err.getvalue()

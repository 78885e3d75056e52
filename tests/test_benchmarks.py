"""Every benchmark's ``--quick`` mode runs to the end and prints its ratios (no timing is
asserted: the machine is shared), so a benchmark that no longer runs fails here."""

import importlib.util
import pathlib
import re
import shlex


BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def load(name):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_benchmark_has_a_quick_mode_that_a_test_runs():
    # A benchmark without a test of its quick mode can rot unseen (one did: it crashed on gains
    # a tune had changed), so each script in benchmarks/ must be named by a test here.
    scripts = sorted(p.stem for p in BENCH.glob("bench_*.py"))
    source = pathlib.Path(__file__).read_text()
    assert scripts and [s for s in scripts if f'load("{s}").main(["--quick"' not in source] == []
    assert all("--quick" in (BENCH / f"{s}.py").read_text() for s in scripts)
    # And each can write its own results page (results_page.py): the option, the capture, the usage.
    marks = ("results_page.add_option(", "with results_page.recorded(__file__, __doc__, argv, args.write_docs",
             "[--write-docs [DIR]]")
    assert [s for s in scripts if not all(m in (BENCH / f"{s}.py").read_text() for m in marks)] == []


def test_closed_loop_benchmark_prints_a_ratio_per_family_and_the_set_up_in_bare_steps(capsys):
    from ipmj.gains.sets import FAMILIES

    # The same 20 s runs as the measurement, once: each family's own shipped gains hold the
    # pendulum to the end on both engines (closed() asserts it), or this fails.
    result = load("bench_closed_loop").main(["--quick"])
    out = capsys.readouterr().out
    assert "bare mj_step(nstep=20000):" in out
    spec = "examples.sliding_mode:SlidingMode"  # a plug-in's compiled step (issue 22), beside the families
    for family in (*FAMILIES, spec, "mpc", "trajectory"):  # one line each: native ratio, Python engine's beside it
        assert f"ratio {family}: " in out and result["ratios"][family] > 0 and result["python_ratios"][family] > 0
    for compiled in (spec, "mpc", "trajectory"):  # they did run natively (the MPC's QP every 10 ms, issue 34)
        assert result["python_ratios"][compiled] > result["ratios"][compiled]
    assert "ratio mpc at its tuned horizon " in out and "(goal <= 1.3)" in out  # issue 34's goal, said
    assert "ratio trajectory at its gains " in out and "(goal <= 1.1)" in out  # issue 46's goal, said
    assert "run_scenario set-up per run, in bare steps: " in out
    assert set(result["setup_steps"]) == {*FAMILIES, spec, "mpc", "trajectory"} and all(v > 0 for v in result["setup_steps"].values())


def test_logging_benchmark_prints_ratio(capsys):
    result = load("bench_logging").main(["--quick"])
    out = capsys.readouterr().out
    assert "ratio (with log / without)" in out and "ratio size (with /scene / without)" in out
    assert result["ticks"] == 1000 and result["ratio"] > 1 and result["bytes"] > result["bytes_without_scene"] > 0
    # the goal (at most 1.10) is for a default run of 5-30 s: test_foxglove checks a 10 s one


def test_logging_benchmark_writes_its_results_page_with_write_docs(capsys, tmp_path):
    # The cheapest quick mode: its page holds the command, commit, machine, the quick warning
    # and what it printed (which is still printed).
    load("bench_logging").main(["--quick", "--write-docs", str(tmp_path)])
    out = capsys.readouterr().out
    assert "ratio (with log / without)" in out
    assert [p.name for p in tmp_path.iterdir()] == ["bench_logging.md"]  # no temporary file left
    page = (tmp_path / "bench_logging.md").read_text()
    assert page.startswith("# Benchmark: bench_logging\n\nCost of logging a run to MCAP")
    command = shlex.join(["python", "benchmarks/bench_logging.py", "--quick", "--write-docs", str(tmp_path)])
    assert f"- Command: `{command}`" in page
    assert re.search(r"^- Commit: ([0-9a-f]{7,}( \+ local changes)?|unknown)$", page, re.M)
    assert re.search(r"^- Date \(UTC\): \d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00$", page, re.M)
    assert re.search(r"^- Machine: .+, \d+ CPUs; Python 3\.\S+, mujoco \d\S*, numpy \d\S*$", page, re.M)
    assert "Smoke test, not a measurement" in page
    line = next(x for x in out.splitlines() if x.startswith("ratio (with log / without)"))
    assert f"```text\n{out.rstrip()}\n```" in page and line in page


def test_fuzzy_benchmark_prints_speed_up(capsys):
    result = load("bench_fuzzy").main(["--quick"])
    out = capsys.readouterr().out
    assert "speed-up of the native evaluator: " in out and result["speed_up"] > 1


def test_reproduce_benchmark_times_the_quick_reproduction(capsys):
    # Two tables (one of VI.A, with the independent tunes; one of VI.B): every path of the job
    # (the whole quick reproduction is tests/test_experiments.py's fixture).
    result = load("bench_reproduce").main(["--quick", "--jobs", "2", "--tables", "VI,XII"])
    out = capsys.readouterr().out
    assert set(result) == {"quick"} and "quick:" in out and "efficiency" in out and "tables VI,XII only" in out
    r = result["quick"]
    assert r["runs"] > 0 and r["ticks"] > 0 and r["efficiency"] > 0


def test_sweep_benchmark_prints_throughput_memory_and_the_resumed_table(capsys):
    result = load("bench_sweep").main(["--quick"])  # a sweep that ends before it is killed is redone, longer
    out = capsys.readouterr().out
    assert "parallel efficiency" in out and "ray / local" in out and "resumed sweep:" in out
    t = result["throughput"]
    assert t["local1"] > 0 and t["local2"] > 0 and t["ray2"] > 0
    m = result["memory"]
    assert m["complete"] and 0 < m["killed_at"] < m["runs"] and m["runs"] % 1000 == 0
    assert m["resumed"]["at90_mb"] > 0


def test_batch_benchmark_prints_ratios_of_the_same_runs(capsys):
    result = load("bench_batch").main(["--quick"])
    out = capsys.readouterr().out
    assert out.count(": ratio ") == 4 and "bit for bit: True" in out and "the same costs: True" in out
    for part in ("in_process", "workers"):
        assert len(result[part]) == 2
        assert all(r["same"] and r["single"] > 0 and r["batched"] > 0 for r in result[part].values())


def test_envs_benchmark_prints_steps_per_second_and_the_ratio_to_gymnasium(capsys):
    result = load("bench_envs").main(["--quick", "--envs", "8"])
    out = capsys.readouterr().out
    assert "ratio vector/gymnasium: " in out and "InvertedPendulum-v5 in a SyncVectorEnv of 8" in out
    assert all(result[k] > 0 for k in ("single", "vector", "gymnasium", "ratio"))
    # The reset cost at two sizes, its ratio, and the throughput of short and long episodes.
    assert len(result["reset_per_copy"]) >= 2 and all(c > 0 for c in result["reset_per_copy"].values())
    assert "ratio reset per copy " in out and "3-step episodes" in out and "20 s episodes" in out
    assert all(result[k] > 0 for k in ("short", "long", "equal_physics", "reset_ratio"))
    assert "EnvPool CartpoleBalance-v1" in out  # measured, or why not


def test_bound_benchmark_prints_the_time_of_a_bound_and_its_ratio(capsys):
    result = load("bench_bound").main(["--quick"])
    out = capsys.readouterr().out
    assert "ratio bound/goal: " in out and "time-optimal settling time 0.018 s" in out
    assert result["ticks"] == {"velocity": 18} and result["ratio"] > 0


def test_identify_benchmark_prints_its_time_and_ratio(capsys):
    result = load("bench_identify").main(["--quick"])
    assert "ratio identify/goal: " in capsys.readouterr().out
    assert result["ratio"] > 0 and max(result["errors"].values()) < 0.05

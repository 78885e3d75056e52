"""The benchmark scripts run and print their ratios (no timing is asserted: the machine is shared)."""

import importlib.util
import pathlib


BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def load(name):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_closed_loop_benchmark_prints_ratio(capsys):
    from ipmj.gainsets import FAMILIES

    result = load("bench_closed_loop").main(["--duration", "0.3", "--repeats", "1"])
    out = capsys.readouterr().out
    assert "bare mj_step(nstep=300):" in out
    for family in FAMILIES:  # one line per family: native ratio, Python engine's beside it
        assert f"ratio {family}: " in out and result["ratios"][family] > 0 and result["python_ratios"][family] > 0
    assert "run_scenario set-up per run:" in out and all(v > 0 for v in result["setup_ms"].values())


def test_logging_benchmark_prints_ratio(capsys):
    assert load("bench_logging").main(["--repeats", "1", "--duration", "0.5"]) == 0
    assert "ratio" in capsys.readouterr().out


def test_fuzzy_benchmark_prints_speed_up(capsys, monkeypatch):
    module = load("bench_fuzzy")
    monkeypatch.setattr(module, "SKFUZZY_CALLS", 3)
    monkeypatch.setattr(module, "COMPILED_CALLS", 500)
    module.main()
    out = capsys.readouterr().out.lower()
    assert "speed-up" in out or "ratio" in out


def test_sweep_benchmark_prints_throughput_memory_and_the_resumed_table(capsys):
    result = load("bench_sweep").main(["--quick", "--runs", "2000"])  # long enough to be killed part-way (0.1 s polls)
    out = capsys.readouterr().out
    assert "parallel efficiency" in out and "ray / local" in out and "resumed sweep:" in out
    t = result["throughput"]
    assert t["local1"] > 0 and t["local2"] > 0 and t["ray2"] > 0
    m = result["memory"]
    assert m["complete"] and 0 < m["killed_at"] < m["runs"] == 2000
    assert m["resumed"]["at90_mb"] > 0


def test_batch_benchmark_prints_ratios_of_the_same_runs(capsys):
    result = load("bench_batch").main(["--quick"])
    out = capsys.readouterr().out
    assert out.count(": ratio ") == 4 and "bit for bit: True" in out and "the same costs: True" in out
    for part in ("in_process", "workers"):
        assert len(result[part]) == 2
        assert all(r["same"] and r["single"] > 0 and r["batched"] > 0 for r in result[part].values())

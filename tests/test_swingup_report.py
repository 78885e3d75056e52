"""The report's section "Beyond the paper: swing-up" (issue 47, item 6), built from real runs:
its table's rows and columns, the figure of the nominal energy run with its switches, the
bound's row (and "—" with the reason where the bound cannot be had), a row whose runs err."""

from __future__ import annotations

import numpy as np
import pytest

from ipmj.experiments import swingup_section as section
from ipmj.experiments.figures import make_figure
from ipmj.experiments.runner import run_job
from ipmj.runs.scenario import Scenario, run_scenario

SEEDS = 2
HEADER = ("| controller | gains | swing-up time, nominal (s) | mean under noise, 2 seeds (s) | VI.B's variation (s) "
          "| peak cart travel (m) | peak force (N) | nominal / bound |")


@pytest.fixture(scope="module")
def results():
    """The energy controller's runs of the section (nominal, 2 noise seeds, VI.B's variation),
    run as the reproduction runs them (``runner.run_job``)."""
    out = {}
    for job in section.jobs(seeds=SEEDS, log_dir=None, specs=("energy",)):
        r = run_job(job)
        out[Scenario.from_dict(r["scenario"]).key] = r
    return out


def _bound(monkeypatch, settling_time: float = 1.0, lower: float = 0.2) -> dict:
    """``bound_job``'s result where ``ipmj.bounds.cache.bound`` gives a made-up entry (the real
    one computes for minutes): 100 ticks of no force."""
    from ipmj.bounds import cache

    monkeypatch.setattr(cache, "read", lambda path: {})
    monkeypatch.setattr(cache, "bound", lambda spec, *a, **k: {
        "key": spec.key(), "settling_time": settling_time, "lower": lower, "lower_argument": "made up",
        "forces": [0.0] * 100})
    return section.bound_job((None, True))


def test_the_section_s_table_has_a_row_per_controller_and_the_bound(results, monkeypatch):
    found = _bound(monkeypatch)
    assert found["bound"]["settling_time"] == 1.0 and found["bound"]["peak_force"] == 0.0
    doc = section.summarise(results, seeds=SEEDS, bound=found["bound"], figure=section.FIGURE)
    lines = section.render({"swingup": doc})
    assert lines[0] == "## Beyond the paper: swing-up"
    table = lines[lines.index(HEADER):]
    assert table[1] == "|---|---|---|---|---|---|---|---|"
    body = table[2:2 + len(section.ROWS) + 1]
    assert [line.split(" | ")[0] for line in body] == [f"| {label}" for _, label in section.ROWS] + [
        "| time-optimal bound"]
    assert all(line.count("|") == 9 for line in body)
    # The energy row: the runs' own numbers.
    nominal = results[section.scenario("energy", "nominal").key]["measures"]["swing-up"]
    noisy = [results[section.scenario("energy", "disturbance", k).key]["measures"]["swing-up"]["swingup_time"]
             for k in range(SEEDS)]
    varied = results[section.scenario("energy", "mass_length_variation").key]["measures"]["swing-up"]
    ts = nominal["swingup_time"]
    assert ts is not None and all(t is not None for t in noisy)  # Table I's pendulum swings up
    cells = body[0].strip("| ").split(" | ")
    assert cells[2] == f"{ts:.3f}" and cells[3].startswith(f"{np.mean(noisy):.3f} ({SEEDS} of {SEEDS} swung up")
    assert cells[4] == (f"{varied['swingup_time']:.3f}" if varied["swingup_time"] is not None else "not swung up")
    assert cells[5] == f"{nominal['peak_travel']:.3f}" and cells[6] == f"{nominal['peak_force']:.1f}"
    assert cells[7] == f"{ts / 1.0:.2f}"
    # Rows not run say so, in place of numbers; the bound's row has its floor and lower bound.
    assert body[1].split(" | ")[2] == "error: not run" and body[2].split(" | ")[2] == "error: not run"
    assert body[3] == "| time-optimal bound | — | 1.000 (lower bound 0.200) | — | — | 0.000 | 0.0 | 1.00 |"
    assert f"![The nominal energy run: angle, cart, force and energy error]({section.FIGURE})" in lines
    assert "Conclusion:" in lines and any(line.startswith("- `energy` swings up nominal in") for line in lines)
    assert any("eq. 20" in line for line in lines) and any("hysteresis" in line for line in lines)


def test_the_figure_marks_the_switches_of_the_nominal_run(results, tmp_path):
    r = results[section.scenario("energy", "nominal").key]
    tr = r["trajectory"]
    assert {"t", "theta", "x", "force_applied", "pendulum_energy_error"} <= set(tr)
    # The switches, at full rate: where the run's own mode signal changes.
    run = run_scenario(section.scenario("energy", "nominal"))
    mode = run.signal(section.MODE)
    changed = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    assert tr["events"][section.MODE] == [[float(run.time[k]), float(mode[k])] for k in changed]
    assert tr["events"][section.MODE] and tr["events"][section.MODE][0][1] == 1.0  # it caught the pendulum
    spec = section.figure_spec(r, str(tmp_path / section.FIGURE))
    path = make_figure(spec)
    assert (tmp_path / section.FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path == spec["path"]


def test_a_bound_that_cannot_be_had_is_a_dash_with_its_reason(results, monkeypatch):
    from ipmj.bounds import cache

    def fails(spec, *a, **k):
        raise RuntimeError("no trajectory found that settles within 3 s")

    monkeypatch.setattr(cache, "read", lambda path: {})
    monkeypatch.setattr(cache, "bound", fails)
    found = section.bound_job((None, True))
    assert found == {"bound": {"error": "RuntimeError: no trajectory found that settles within 3 s"}}
    lines = section.render({"swingup": section.summarise(results, seeds=SEEDS, bound=found["bound"], figure=None)})
    why = "RuntimeError: no trajectory found that settles within 3 s"
    assert f"| time-optimal bound | — | — ({why}) | — | — | — | — | — |" in lines
    assert not any(line.startswith("![") for line in lines)  # no figure drawn: none referenced
    # --quick looks the bound up and never computes it.
    monkeypatch.setattr(cache, "bound", lambda *a, **k: pytest.fail("--quick computed the bound"))
    assert "not in ipmj's bound file" in section.bound_job((None, False))["bound"]["error"]


def test_a_row_whose_runs_err_shows_its_status_and_reason(results):
    from ipmj.experiments.runner import short_reason

    reason = "controller spec 'trajectory': its factory raised PlanError: no plan for swingup upright at 19 N"
    bad = dict(results)
    for condition, seeds in (("nominal", 1), ("disturbance", SEEDS), ("mass_length_variation", 1)):
        for k in range(seeds):
            s = section.scenario("trajectory", condition, k)
            bad[s.key] = {"scenario": s.as_dict(), "status": "error", "end_time": 0.0, "measures": {"swing-up": None},
                          "reason": "controller spec 'trajectory': its factory raised PlanError: no plan"}
    doc = section.summarise(bad, seeds=SEEDS, bound={"error": "not looked up"}, figure=None)
    row = next(r for r in doc["rows"] if r["spec"] == "trajectory")
    assert row["nominal"]["status"] == "error" and row["noise"]["errors"] == SEEDS and row["ratio"] is None
    line = next(x for x in section.render({"swingup": doc}) if x.startswith("| trajectory |"))
    cells = line.strip("| ").split(" | ")
    assert cells[2] == cells[4] == f"error: {short_reason(reason)}" and cells[5:] == ["—", "—", "—"]
    assert cells[3] == f"error: {short_reason(reason)} (0 of {SEEDS} swung up; {SEEDS} erred)"


def test_a_noisy_time_below_the_lower_bound_is_counted_never_averaged(results):
    doc = section.summarise(results, seeds=SEEDS, bound={"settling_time": 1e3, "lower": 1e3}, figure=None)
    noise = next(r for r in doc["rows"] if r["spec"] == "energy")["noise"]
    assert noise["swung"] == 0 and noise["below_floor"] == SEEDS and noise["mean"] is None


def test_a_whole_reproduction_has_the_section_and_a_subset_of_tables_not(monkeypatch, tmp_path):
    from ipmj.experiments import reproduce

    seen = {}

    def into(stage, tdefs, t_start, **settings):
        seen[len(seen)] = settings["swingup"]
        return {}

    monkeypatch.setattr(reproduce, "_reproduce_into", into)
    reproduce.reproduce(tmp_path / "a", quick=True, progress=False)
    reproduce.reproduce(tmp_path / "b", tables=["IV"], quick=True, progress=False)
    reproduce.reproduce(tmp_path / "c", tables=["IV"], quick=True, progress=False, swingup=True)
    assert seen == {0: True, 1: False, 2: True}
    # The section is one of the report's, after the physical limit's.
    doc = {"swingup": section.summarise({}, seeds=1, bound={"error": "not looked up"}, figure=None)}
    made = [f(doc, tmp_path) for f in reproduce.REPORT_SECTIONS]
    assert section.render(doc) in made and section.render(doc)[0] == "## Beyond the paper: swing-up"
    assert made.index(section.render(doc)) == [f.__name__ for f in reproduce.REPORT_SECTIONS].index(
        "_limit_section") + 1


def test_a_band_the_noise_widened_is_named_in_its_cell(results):
    from ipmj.problem.tasks import SWINGUP

    wide = {}
    for k, r in results.items():
        r = {**r, "measures": {"swing-up": dict(r["measures"]["swing-up"] or {})}}
        if r["scenario"]["condition"] == "disturbance" and r["measures"]["swing-up"]:
            r["measures"]["swing-up"]["cart_band"] = 10 * SWINGUP.bands.cart
        wide[k] = r
    doc = section.summarise(wide, seeds=SEEDS, bound=None, figure=None)
    noise = next(r for r in doc["rows"] if r["spec"] == "energy")["noise"]
    wider = f"cart band up to {10 * SWINGUP.bands.cart * 1000:.0f} mm"
    assert noise["widest_bands"]["cart"] == 10 * SWINGUP.bands.cart and noise["text"].endswith(f"{wider})")
    conclusion = next(line for line in section.render({"swingup": doc}) if line.startswith("- `energy` "))
    assert f"in bands the noise rule widened ({wider})" in conclusion


def test_a_row_that_cannot_load_here_is_not_run_and_says_why(monkeypatch, results):
    rows = (*section.ROWS, ("no_such_module:Controller", "yours"))
    monkeypatch.setattr(section, "ROWS", rows)
    why = section.loadable("no_such_module:Controller")
    assert why and "no_such_module" in why
    assert {j.scenario.controller for j in section.jobs(seeds=1, log_dir=None)} == {
        spec for spec, _ in rows if section.loadable(spec) is None}
    doc = section.summarise(results, seeds=SEEDS, bound=None, figure=None)
    row = doc["rows"][-1]
    assert row["label"] == "yours" and row["nominal"]["reason"] == why and row["noise"]["errors"] == SEEDS

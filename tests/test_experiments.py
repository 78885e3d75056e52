"""The paper's protocol: ``ipmj reproduce``, the per-table scripts, the report's contents.

One quick reproduction (short horizons, three seeds) is shared by the tests of this module.
"""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ipmj.experiments import analysis, readings_section as readings
from ipmj.experiments.runner import Executor, Job, run_job, run_jobs
from ipmj.experiments.tables import (
    BASELINES, CLAIMS, CONFIGURATIONS, CONTROLLERS, GAIN_CONTROLLERS, GAINS, LOG_RULES, QUICK_HORIZON, QUICK_SEEDS,
    TABLES, paper_data, table,
)
from ipmj.experiments.verdict_text import final_verdict
from ipmj.gains.sets import BEYOND_PAPER
from ipmj.experiments.verdicts import DEPENDS
from ipmj.runs.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
SHARED_TABLES = Path(__file__).resolve().parents[2] / "shared" / "paper" / "tables.json"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
STATUS_TEXT = re.compile(r"^(not settled|(fell|diverged) at \d+\.\d+ s|error: .+)$")


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> tuple[Path, dict]:
    """``ipmj reproduce --quick`` once, in a temporary folder: (folder, results.json)."""
    from ipmj.cli import main

    out = tmp_path_factory.mktemp("reproduction")
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_the_report_says_how_the_tuned_gains_were_found_and_draws_their_convergence(quick):
    from ipmj.gains import sets as gainsets
    from ipmj.experiments.convergence import searches

    out, doc = quick
    report = (out / "REPORT.md").read_text()
    section = report[report.index("## Tuning"):]
    section = section[:section.index("\n## ", 3)]
    found = searches(gainsets.tuned_gains())
    if not found:  # a gains file not written by ipmj tune (no search records) is said to be one
        assert "record no search" in section
        return
    converged = sum(1 for _, r in found if gainsets.search_ending(r) == "converged")  # a beaten check: not
    assert f"{converged} of {len(found)} searches converged" in section
    for name, record in found:  # one row per search, how it ended said as the file says it
        ended = gainsets.search_ending(record)
        cell = {"converged": "converged", "not converged": "**not converged**"}.get(ended)
        if cell is None:  # a spike, with its neighbours' cost ratios
            ratios = record["spike"]["ratios"]
            cell = f"spike (neighbours x{min(ratios):.2f}-x{max(ratios):.2f} its cost)"
        assert f"| {name} | {cell} | {record['evaluations']} |" in section
    spikes = sum(1 for _, r in found if gainsets.search_ending(r) == "spike")
    assert (f"; {spikes} ended at an isolated spike" in section) == (spikes > 0)
    for merge in gainsets.tuned_gains().get("merges", []):  # every later merge, with its command
        assert f": `{merge['command']}`" in section
    assert (out / "figures" / "tuning_convergence.png").stat().st_size > 10_000
    assert doc["tuning_figure"] == "figures/tuning_convergence.png"  # drawn on a worker, beside the runs
    assert report.index("## Conclusion") < report.index("## Tuning")


def test_the_report_draws_the_convergence_itself_where_no_worker_drew_it(tmp_path):
    from ipmj.experiments.tuning_report import FIGURE, tuning_section

    lines = tuning_section({"tuning_figure": None}, tmp_path)
    assert f"]({FIGURE})" in lines[-1] and (tmp_path / FIGURE).read_bytes().startswith(PNG_SIGNATURE)
    (tmp_path / FIGURE).write_bytes(b"drawn beside the runs")  # named in the document: not drawn again
    tuning_section({"tuning_figure": FIGURE}, tmp_path)
    assert (tmp_path / FIGURE).read_bytes() == b"drawn beside the runs"


def test_every_table_has_three_controllers_with_numbers_or_a_status(quick):
    out, doc = quick
    assert list(doc["tables"]) == list(TABLES)
    report = (out / "REPORT.md").read_text()
    for tid, tj in doc["tables"].items():
        assert f"### Table {tid}:" in report and f"### Table {tid} on " in report
        assert (out / tj["files"]["csv"]).is_file() and (out / tj["files"]["json"]).is_file()
        for conf in CONFIGURATIONS:
            for gains in GAINS:
                cells = tj["results"][conf][gains]["controllers"]
                assert list(cells) == list(GAIN_CONTROLLERS[gains])
                for c, e in cells.items():
                    ts = e["ours"]["settling_time"]
                    if ts is None:
                        assert STATUS_TEXT.match(e["text"]["settling_time"]), (tid, conf, gains, c, e["text"])
                    else:
                        assert e["status"] == "completed" and ts > 0
                        assert e["text"]["settling_time"] == f"{ts:.4f}"
                    if e["status"] != "completed":  # a failed run carries no numbers at all
                        assert all(v is None for v in e["ours"].values())
                    if TABLES[tid].noisy:
                        assert e["seeds"]["k"] == QUICK_SEEDS == 3


def test_every_claim_has_a_verdict(quick):
    out, doc = quick
    ids = [c.id for c in CLAIMS]
    assert {c["id"] for c in paper_data()["claims"]} == set(ids)
    assert set(doc["claims"]) == {f"{b}_{w}" for b in BASELINES for w in ("primary", "other")}
    for which in doc["claims"]:
        got = doc["claims"][which]
        assert [j["id"] for j in got] == ids
        for j in got:
            assert j["verdict"] in analysis.VERDICTS
            assert j["why"]
    report = (out / "REPORT.md").read_text()
    for cid in ids:
        assert f"**{cid}**" in report


def test_figures_are_pngs_and_report_links_resolve(quick):
    import matplotlib.image

    out, doc = quick
    figures = sorted((out / "figures").glob("*.png"))
    # both configurations per table, four summaries, the tuning's convergence curves
    assert len(figures) == 2 * len(TABLES) + 4 + 1
    for f in figures:
        assert f.read_bytes()[:8] == PNG_SIGNATURE, f
        img = matplotlib.image.imread(f)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    report = (out / "REPORT.md").read_text()
    links = re.findall(r"\]\(([^)#\s]+)\)", report)
    assert any(link.startswith("figures/") for link in links)
    for link in links:
        assert (out / link).exists(), link
    for tj in doc["tables"].values():
        assert (out / tj["figure"]).is_file()


def _check_paper_numbers(doc: dict, reference: dict) -> None:
    for tid, tj in doc["tables"].items():
        expected = {c: reference["tables"][tid][c] for c in CONTROLLERS}
        assert tj["paper"] == expected, tid
        for conf in CONFIGURATIONS:
            for gains in GAINS:
                for c, e in tj["results"][conf][gains]["controllers"].items():
                    assert e["paper"] == expected[c], (tid, conf, gains, c)


def test_paper_numbers_equal_the_package_copy(quick):
    out, doc = quick
    _check_paper_numbers(doc, paper_data())
    per_table = json.loads((out / "tables" / "table_08.json").read_text())
    assert per_table["paper"]["lqr"]["sse"] == "not stable"
    assert per_table["paper"] == {c: paper_data()["tables"]["VIII"][c] for c in CONTROLLERS}


@pytest.mark.skipif(not SHARED_TABLES.is_file(), reason=f"{SHARED_TABLES} (the shared transcription) does not exist")
def test_paper_numbers_equal_the_shared_transcription(quick):
    _out, doc = quick
    shared = json.loads(SHARED_TABLES.read_text())
    _check_paper_numbers(doc, shared)
    assert shared == paper_data()


def _small_jobs() -> list[Job]:
    # The reproduction's own runs (with its actuator limit), so that they can be looked up in it.
    return [Job(TABLES["VI"].scenario(c, "hanging", "paper", seed, 6.0), ("cart position",))
            for c in ("hybrid", "pid") for seed in (0, 1)]


def test_same_seeds_same_numbers(quick):
    _out, doc = quick
    with Executor(1) as ex:
        first = run_jobs(_small_jobs(), ex, progress=False)
        second = run_jobs(_small_jobs(), ex, progress=False)
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    assert {k: strip(v) for k, v in first.items()} == {k: strip(v) for k, v in second.items()}
    # The same runs inside the pool of the reproduction (a reused plant per worker): identical.
    pooled = {r["key"]: r for r in doc["runs"]}
    s0 = _small_jobs()[0].scenario
    assert first[s0.key]["measures"] == pooled[s0.key_text]["measures"]
    # A different noise seed is a different realisation.
    a, b = (first[j.scenario.key] for j in _small_jobs()[:2])
    assert a["measures"] != b["measures"]


def test_missing_tuned_gains_is_a_status_not_a_crash(monkeypatch):
    import ipmj.gains.sets

    monkeypatch.setattr(ipmj.gains.sets, "tuned_gain_sets", lambda: {})
    r = run_job(Job(Scenario("pid", "position", duration=0.5, configuration="hanging"), ("cart position",)),
                reuse_plant=False)
    assert r["status"] == "error" and analysis.status_text(r) == "error: no tuned gains"
    e = analysis.cell(TABLES["IV"], "pid", r)
    assert e["text"]["settling_time"] == "error: no tuned gains" and e["ours"]["settling_time"] is None


def test_report_opens_with_its_conclusion(quick):
    out, doc = quick
    report = (out / "REPORT.md").read_text()
    sections = re.findall(r"^## (.+)$", report, flags=re.M)
    assert sections[0] == "Conclusion" and sections[1] == "Protocol"
    conclusion = report.split("## Conclusion", 1)[1].split("\n## ", 1)[0]
    claims = doc["claims"]
    for baseline, text in (("tuned", "every controller tuned"),
                           ("design_lqr", "the paper's LQR design on the correct model"),
                           ("paper", "the paper's printed gains")):
        judged = claims[f"{baseline}_primary"]
        # each claim counted by its verdict as the report gives it (over the tunes that count for it)
        n = {v: sum(final_verdict(j) == v for j in judged) for v in (*analysis.VERDICTS, DEPENDS)}
        assert text in conclusion
        for v, k in n.items():
            words = {"holds": "holds?", "does not hold": "do(es)? not hold", "inconclusive": "(is|are) inconclusive",
                     DEPENDS: "depends? on the tune"}[v]
            if k or v != DEPENDS:  # a verdict no claim got is said as 0, but for depends on the tune
                assert re.search(rf"\b{k} {words}\b", conclusion), (baseline, v, k)
    assert "20 N" in conclusion and "3 paired noise seeds" in conclusion
    assert all(w not in report for w in ("not comparable",))


def test_the_design_lqr_is_beside_the_other_gain_sets(quick):
    out, doc = quick
    report = (out / "REPORT.md").read_text()
    for tid, tj in doc["tables"].items():
        for conf in CONFIGURATIONS:
            assert list(tj["results"][conf]["design"]["controllers"]) == ["lqr"]
        assert any(r.startswith("design,") or ",design,lqr," in r for r in (out / tj["files"]["csv"]).read_text().splitlines())
    assert report.count("| design | lqr |") == 2 * len(TABLES)
    for j in doc["claims"]["design_lqr_primary"]:
        assert j["gains"]["lqr"] == "design" and j["gains"]["hybrid"] == "tuned"
        for c in j["comparisons"]:
            if "lqr" in (c["a"], c["b"]):
                assert "lqr (design)" in report
    # Every run of the reproduction has the hard actuator limit.
    assert {r["scenario"]["force_limit"] for r in doc["runs"]} == {20.0}


_NUMBER = re.compile(r"^-?\d+(\.\d+)?( \[.*\])?( \(n=\d+\))?$")


def test_not_settled_is_never_a_number(quick):
    out, doc = quick
    unsettled = 0
    for tid, tj in doc["tables"].items():
        rows = (out / tj["files"]["csv"]).read_text().splitlines()
        header = rows[0].split(",")
        for conf, by_gains in tj["results"].items():
            for gains, tr in by_gains.items():
                for c, e in tr["controllers"].items():
                    if e["state"] != "not settled":
                        continue
                    unsettled += 1
                    assert all(t == "not settled" for t in e["text"].values())
                    assert all(v is None for v in e["ours"].values())
                    # The CSV's gains column: the row's gain set (an extra row's key, e.g. mpc, is not one).
                    row = next(r.split(",") for r in rows[1:] if r.split(",")[1:4] == [conf, tr["gains"], c])
                    for k in ("settling_time", "overshoot_pct", "steady_state_error"):
                        if f"{k}_ours" in header:
                            assert row[header.index(f"{k}_ours")] == "not settled"
                            assert row[header.index(f"{k}_ratio")] == ""
    assert unsettled > 0  # the quick run has responses that do not settle (the paper's gains, 6 s)
    # In REPORT.md: the "ours" cells of a not-settled row hold the words, no number.
    report = (out / "REPORT.md").read_text()
    for line in report.splitlines():
        if line.startswith("| ") and "not settled" in line and "| fell of" not in line:
            cells = [x.strip() for x in line.strip("|").split("|")]
            idx = [i for i, x in enumerate(cells) if x == "not settled"]
            for i in idx:  # the ratio beside it is no number either
                assert cells[i + 1] == "—", line


def test_table_lookup_and_shared_runs():
    assert table("4") is table("iv") is table("04") is TABLES["IV"]
    with pytest.raises(ValueError, match="table must be one of"):
        table("XVI")
    groups = {t.run_group for t in TABLES.values() if t.section == "VI.B"}
    assert len(groups) == 3  # X-XV: three simulations serve six tables
    assert {t.primary_configuration for t in TABLES.values() if t.section == "VI.A"} == {"hanging"}
    assert {t.primary_configuration for t in TABLES.values() if t.section == "VI.B"} == {"upright"}


def _script(n: int) -> Path:
    return ROOT / "experiments" / f"table_{n:02d}.py"


def test_every_script_parses_help(capsys):
    for t in TABLES.values():
        spec = importlib.util.spec_from_file_location(f"table_{t.number:02d}", _script(t.number))
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        with pytest.raises(SystemExit) as exc:
            mod.main(["--help"])
        assert exc.value.code == 0
        assert f"Table {t.id} of the paper" in capsys.readouterr().out


@pytest.mark.parametrize("number", [4, 11])
def test_script_runs_its_table_alone(number, tmp_path):
    t = table(str(number))
    proc = subprocess.run([sys.executable, str(_script(number)), "--quick", "--out", str(tmp_path), "--jobs", "1",
                           "--no-progress", "--no-logs"], capture_output=True, text=True,
                          timeout=600)  # only against a hang: about 12 s here, a slow loaded machine several times that
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"Table {t.id} ({t.section})" in proc.stdout
    assert f"{t.primary_configuration} configuration (primary)" in proc.stdout
    for c in CONTROLLERS:
        assert f"| tuned | {c} |" in proc.stdout and f"| paper | {c} |" in proc.stdout
    assert f"{t.paper['hybrid']['settling_s']:.4f}" in proc.stdout  # the paper's value beside ours
    doc = json.loads((tmp_path / "results.json").read_text())
    assert list(doc["tables"]) == [t.id]
    assert "| design | lqr |" in proc.stdout
    # The table's cells, and the runs of the readings of the paper that can change them.
    extra = len(readings.scenarios([t], seeds=1, duration=QUICK_HORIZON))
    assert extra == {"position": 3}.get(t.task, 1)  # velocity loop: hybrid, pid; normaliser: hybrid
    # and each extra tune's tuned controllers on the primary configuration of a claim's table,
    # where the tune counts for that claim
    from ipmj.experiments.tunes import extra_tunes, tune_tables

    tunes = sum(len(CONTROLLERS) * len(tune_tables([t], tune)) for tune in extra_tunes())
    # and ipmj's MPC, a row of every table on both configurations (these two tables are noise-free)
    mpc = len(BEYOND_PAPER) * len(CONFIGURATIONS)
    assert doc["meta"]["runs"] == sum(len(GAIN_CONTROLLERS[g]) for g in GAINS) * len(CONFIGURATIONS) + extra + tunes + mpc
    assert " | `mpc` | " in proc.stdout


def test_bad_options_exit_with_one_line(tmp_path):
    from ipmj.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--jobs", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:  # --tables is checked by its option type (issue 11)
        main(["reproduce", "--tables", "IV,XX", "--out", str(tmp_path)])
    assert exc.value.code == 2


# --- Written whole (issue 11): a rerun replaces the reproduction only once it is finished ---


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path below ``folder``: file -> its bytes, folder -> None."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def test_an_interrupted_rerun_leaves_the_old_reproduction_as_it_was(quick, tmp_path, monkeypatch):
    import shutil

    from ipmj.experiments import report, reproduce

    old, _doc = quick
    out = tmp_path / "repro"
    shutil.copytree(old, out)
    before = _tree(out)
    assert {"REPORT.md", "results.json", "tables", "figures", "logs"} <= set(before)
    staged = {}
    real = report.write_report

    def interrupted(stage, doc, **kwargs):  # the last step, once every other file is written
        real(stage, doc, **kwargs)
        staged.update(_tree(stage))
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_report", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reproduce.reproduce(out, tables=["IV"], quick=True, jobs=1, progress=False)
    assert {"REPORT.md", "results.json", "logs", "figures/table_04_hanging.png"} <= set(staged)
    assert _tree(out) == before  # byte for byte, and no staging folder or temporary left


def test_a_completed_rerun_replaces_everything_consistently(quick, tmp_path):
    import shutil

    from ipmj.cli import main

    old, _doc = quick
    out = tmp_path / "repro"
    shutil.copytree(old, out)
    (out / "notes.txt").write_text("the user's own")
    assert main(["reproduce", "--quick", "--tables", "IV", "--jobs", "1", "--logs", "none", "--out", str(out),
                 "--no-progress"]) == 0
    # Only what this job made: Table IV's files, no logs; the user's file untouched.
    assert sorted(p.name for p in out.iterdir()) == ["REPORT.md", "bounds.json", "figures", "notes.txt", "results.json",
                                                     "tables"]
    assert sorted(p.name for p in (out / "tables").iterdir()) == ["table_04.csv", "table_04.json"]
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "summary_A_position.png", "table_04_hanging.png", "table_04_upright.png", "tuning_convergence.png"]
    doc = json.loads((out / "results.json").read_text())
    assert list(doc["tables"]) == ["IV"] and doc["logs"]["dir"] is None and all(not r["log"] for r in doc["runs"])
    assert " --logs none" in doc["meta"]["command"]  # the options as given, for the report
    assert doc["logs"]["all_command"] == doc["meta"]["command"].replace(" --logs none", "") + " --logs all"
    report = (out / "REPORT.md").read_text()
    assert "### Table IV:" in report and "### Table V:" not in report and "No run logs were written" in report
    for link in re.findall(r"\]\(([^)#\s]+)\)", report):
        assert (out / link).exists(), link
    assert (out / "notes.txt").read_text() == "the user's own"


def test_someone_elses_files_are_never_replaced(tmp_path, capsys):
    from ipmj.cli import main

    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "mine.txt").write_text("not a reproduction's")
    assert main(["reproduce", "--quick", "--tables", "IV", "--jobs", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds logs but no reproduction's results.json" in err
    assert _tree(tmp_path) == {"logs": None, "logs/mine.txt": b"not a reproduction's"}


# --- Logs sized for use (issue 11) ------------------------------------------------------------


def _cell_of(r: dict) -> tuple:
    from ipmj.experiments.reproduce import cell_key

    return cell_key(Scenario.from_dict(r["scenario"]))


def _logged_as_the_rule_says(doc: dict) -> tuple[set, set]:
    """(the keys of the runs logged, the keys the default rule keeps): seed 0 of every cell and
    the lowest seed of those that did not complete."""
    cells: dict[tuple, list[dict]] = {}
    for r in doc["runs"]:
        cells.setdefault(_cell_of(r), []).append(r)
    expected = set()
    for cell, runs in cells.items():
        if any(r["scenario"].get("tune") for r in runs):
            continue  # an independent tune's runs: logged only with --logs all
        expected |= {r["key"] for r in runs if r["scenario"]["seed"] == 0}
        failed = [r for r in runs if r["status"] != "completed"]
        if failed:
            expected.add(min(failed, key=lambda r: r["scenario"]["seed"])["key"])
    return {r["key"] for r in doc["runs"] if r["log"]}, expected


def test_the_reproduction_writes_a_foxglove_layout_per_controller_that_resolves_in_each_of_its_logs(
        quick, unresolved_paths):
    out, doc = quick
    layouts = doc["logs"]["layouts"]
    group = lambda sc: f"{sc['controller']}_{sc['configuration']}_{sc['task']}"  # noqa: E731
    assert set(layouts) == {group(r["scenario"]) for r in doc["runs"] if r["log"]}
    from ipmj.experiments import swingup_section

    swingup = {spec for spec, _ in swingup_section.ROWS} if doc.get("swingup") else set()
    assert {g.split("_")[0] for g in layouts} == {"hybrid", "lqr", "pid", *BEYOND_PAPER, *swingup}
    for g, name in layouts.items():
        lay = json.loads((out / name).read_text())
        for r in doc["runs"]:
            if r["log"] and group(r["scenario"]) == g:
                assert unresolved_paths(lay, out / r["log"]) == [], r["log"]
    section = (out / "REPORT.md").read_text().split("## Run logs", 1)[1]
    assert all(f"[{c}]({p})" in section for c, p in layouts.items())


def test_a_default_quick_reproduction_keeps_at_most_two_logs_a_table_cell(quick):
    from ipmj.experiments.reproduce import with_all_logs

    out, doc = quick
    assert doc["logs"]["policy"] == "default"
    logged, expected = _logged_as_the_rule_says(doc)
    assert logged == expected
    files_ = sorted(p.relative_to(out).as_posix() for p in (out / "logs").iterdir() if p.suffix != ".json")
    assert files_ == sorted(r["log"] for r in doc["runs"] if r["log"]) and all(f.endswith(".mcap") for f in files_)
    layouts = sorted(p.relative_to(out).as_posix() for p in (out / "logs").glob("*.json"))
    assert layouts == sorted(doc["logs"]["layouts"].values())
    # Counted per table cell (every table, configuration, gain set and controller, over its seeds).
    runs = {r["key"]: r for r in doc["runs"]}
    per_cell = []
    for t in TABLES.values():
        for conf in CONFIGURATIONS:
            for g in GAINS:
                for c in t.controllers_for(g):
                    cell = [runs[t.scenario(c, conf, g, seed, QUICK_HORIZON).key_text]
                            for seed in range(QUICK_SEEDS if t.noisy else 1)]
                    per_cell.append(sum((out / r["log"]).is_file() for r in cell if r["log"]))
    assert max(per_cell) <= 2 and min(per_cell) == 1
    # The rule left logs out: cells (readings' included) whose seeds all fell keep seed 0's only.
    unlogged = [r for r in doc["runs"] if r["status"] != "completed" and not r["log"]]
    assert unlogged and {r["scenario"]["seed"] for r in unlogged} <= set(range(1, QUICK_SEEDS))
    assert any(r["scenario"].get("reading", "as-built") != "as-built" for r in unlogged)
    not_completed = [r for r in doc["runs"] if r["status"] != "completed"]
    assert doc["logs"] == {"dir": "logs", "policy": "default", "rule": LOG_RULES["default"], "logged": len(logged),
                           "of": len(doc["runs"]), "bytes": sum((out / f).stat().st_size for f in files_),
                           "not_completed": len(not_completed),
                           "not_completed_logged": len(not_completed) - len(unlogged),
                           "errors": [], "all_command": with_all_logs(doc["meta"]["command"]),
                           "layouts": doc["logs"]["layouts"]}
    report = (out / "REPORT.md").read_text()
    section = report.split("## Run logs", 1)[1]
    assert "[logs/](logs/)" in section and f"`{doc['logs']['all_command']}`" in section
    assert f"logs of {len(logged)} of the {len(doc['runs'])} runs ({doc['logs']['bytes'] / 1e6:.1f} MB in all)" in section
    assert LOG_RULES["default"] in section
    assert f"{len(unlogged)} of the {len(not_completed)} runs that did not complete have no log" in section


def _fall_from_seed_1(monkeypatch, cell: Scenario) -> None:
    """Runs of ``cell`` from noise seed 1 on fall (a track limit of 5 cm), seed 0 completes."""
    import dataclasses

    import ipmj.runs.scenario

    real = ipmj.runs.scenario.scenario_run

    def scenario_run(s, **kw):
        spec = real(s, **kw)
        if s.seed >= 1 and dataclasses.replace(s, seed=0) == cell:
            spec = dataclasses.replace(spec, track_limit=0.05)
        return spec

    monkeypatch.setattr(ipmj.runs.scenario, "scenario_run", scenario_run)


def test_the_extra_log_of_a_cell_is_its_lowest_seed_that_did_not_complete(tmp_path, monkeypatch):
    import numpy as np

    from ipmj import log
    from ipmj.indices.evaluation import evaluate
    from ipmj.experiments.reproduce import reproduce
    from ipmj.problem.tasks import task as get_task
    from ipmj.runs.scenario import run_scenario

    t = TABLES["VI"]
    cell = t.scenario("hybrid", "hanging", "tuned", 0, QUICK_HORIZON)
    _fall_from_seed_1(monkeypatch, cell)
    doc = reproduce(tmp_path, tables=["VI"], quick=True, seeds=3, jobs=1, figures=False, progress=False)
    runs = {r["key"]: r for r in doc["runs"]}
    r0, r1, r2 = (runs[t.scenario("hybrid", "hanging", "tuned", seed, QUICK_HORIZON).key_text] for seed in range(3))
    assert r0["status"] == "completed" and r1["status"] == r2["status"] == "fell"
    made = {p.relative_to(tmp_path).as_posix() for p in (tmp_path / "logs").glob("*.mcap")}
    assert made == {r["log"] for r in doc["runs"] if r["log"]}
    assert r0["log"] and r1["log"] and r2["log"] is None
    assert not (tmp_path / "logs" / f"{Scenario.from_dict(r2['scenario']).stem}.mcap").exists()
    logged, expected = _logged_as_the_rule_says(doc)
    assert logged == expected
    # Seed 1's log is the very run of the results, full rate, bit for bit (the runs are deterministic).
    kept = log.read(tmp_path / r1["log"])
    s1 = Scenario.from_dict(r1["scenario"])
    again = run_scenario(s1)
    assert (kept.status, kept.reason, kept.end_time) == (r1["status"], r1["reason"], r1["end_time"]) == \
        (again.status, again.reason, again.end_time)
    assert len(kept) == round(r1["end_time"] / 0.001) + 1
    for name in ("time", "state", "force_commanded", "force_applied", "disturbance", "internals"):
        a, b = np.asarray(getattr(kept, name)), np.asarray(getattr(again, name))
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name  # bit for bit, NaNs and all
    assert evaluate(kept, get_task(s1.task), t.measure)["indices"] == r1["measures"][t.measure]


def test_failure_logs_keep_the_lowest_seed_of_a_cell_whatever_the_order(tmp_path):
    from ipmj.experiments.reproduce import FailureLogs

    def result(controller: str, seed: int, status: str, logged: bool = True) -> dict:
        s = TABLES["VI"].scenario(controller, "hanging", "paper", seed, QUICK_HORIZON)
        r = {"scenario": s.as_dict(), "status": status, "log": f"logs/{s.stem}.mcap" if logged else None}
        if logged:
            (tmp_path / r["log"]).parent.mkdir(exist_ok=True)
            (tmp_path / r["log"]).write_bytes(b"log")
        return r

    keeper = FailureLogs(tmp_path)
    pid = {seed: result("pid", seed, status) for seed, status in
           ((3, "fell"), (0, "completed"), (4, "diverged"), (1, "fell"), (2, "fell"))}
    lqr = {seed: result("lqr", seed, "fell") for seed in (2, 0, 1)}
    hybrid = {1: result("hybrid", 1, "fell", logged=False), 3: result("hybrid", 3, "fell"),
              2: result("hybrid", 2, "error"), 0: result("hybrid", 0, "completed")}
    for r in [*pid.values(), *lqr.values(), *hybrid.values()]:
        keeper.see(r)
    kept = {(c, seed) for c, rs in (("pid", pid), ("lqr", lqr), ("hybrid", hybrid)) for seed, r in rs.items()
            if r["log"]}
    # pid: seed 0 and seed 1 (the lowest that fell); lqr: seed 0 only (it fell itself); hybrid:
    # seed 1's log could not be written, so seed 2's stands for the cell.
    assert kept == {("pid", 0), ("pid", 1), ("lqr", 0), ("hybrid", 0), ("hybrid", 2)}
    on_disk = {p.name for p in (tmp_path / "logs").glob("*.mcap")}
    assert on_disk == {Path(r["log"]).name for rs in (pid, lqr, hybrid) for r in rs.values() if r["log"]}


@pytest.mark.parametrize("logs", ["all", "none"])
def test_logs_all_and_none(tmp_path, monkeypatch, logs):
    from ipmj.experiments.reproduce import reproduce

    # Table VI with two seeds, its tuned hybrid falling from seed 1 on: "all" keeps every log,
    # those of the runs that did not complete at every seed too.
    _fall_from_seed_1(monkeypatch, TABLES["VI"].scenario("hybrid", "hanging", "tuned", 0, QUICK_HORIZON))
    doc = reproduce(tmp_path, tables=["VI"], quick=True, seeds=2, jobs=1, logs=logs, figures=False, progress=False)
    made = sorted(p.name for p in (tmp_path / "logs").glob("*.mcap")) if (tmp_path / "logs").exists() else []
    assert len(made) == (len(doc["runs"]) if logs == "all" else 0)
    assert doc["logs"]["logged"] == len(made) and doc["logs"]["policy"] == logs
    assert any(r["status"] != "completed" and r["scenario"]["seed"] == 1 for r in doc["runs"])


def test_the_log_options_of_the_command_line():
    from ipmj.cli.command import build_parser
    from ipmj.experiments.reproduce import with_all_logs

    parse = build_parser().parse_args
    assert parse(["reproduce"]).logs == "default" and parse(["reproduce", "--logs", "all"]).logs == "all"
    assert parse(["reproduce", "--no-logs"]).logs == "none" == parse(["reproduce", "--logs", "none"]).logs
    with pytest.raises(SystemExit) as exc:
        parse(["reproduce", "--logs", "some"])
    assert exc.value.code == 2
    assert with_all_logs("ipmj reproduce --out 'a b' --logs none --quick") == "ipmj reproduce --out 'a b' --quick --logs all"
    assert with_all_logs("python experiments/table_04.py --no-logs") == "python experiments/table_04.py --logs all"


def test_the_report_runs_each_reading_and_says_whether_a_verdict_changes(quick):
    out, doc = quick
    sec = doc["readings"]
    assert [r["name"] for r in sec["readings"]] == list(readings.other_readings())
    runs = {r["key"]: r for r in doc["runs"]}
    for s in readings.scenarios(list(TABLES.values()), seeds=1, duration=QUICK_HORIZON):
        assert s.key_text in runs  # every extra run was made
    by_name = {r["name"]: r for r in sec["readings"]}
    claim_ids = {c["id"] for c in by_name["table2-velocity-loop"]["claims"]}
    assert claim_ids == {c.id for c in CLAIMS if set(c.tables) & {"IV", "VI", "VIII"}}
    assert {c["id"] for c in by_name["mit-unnormalised"]["claims"]} == {c.id for c in CLAIMS}
    before = {c["id"]: c["verdict"] for c in doc["claims"]["paper_primary"]}
    for r in sec["readings"]:  # "before" is the report's own verdict with the paper's gains
        assert all(c["before"] == before[c["id"]] and c["changed"] == (c["before"] != c["after"]) for c in r["claims"])
    report = (out / "REPORT.md").read_text()
    assert "## Readings of the paper" in report and "### `table2-velocity-loop`" in report
    assert report.index("## Readings of the paper") < report.index("## Tables (primary configuration)")


def test_jobs_run_together_give_the_results_of_jobs_run_one_by_one(monkeypatch):
    # The reproduction's workers step their jobs together (ipmj.loop.simulation.simulate_batch): every
    # result, indices and trajectories included, is run_job's (wall times aside), and a job
    # that cannot be built is still an error result.
    from ipmj.experiments.runner import run_jobs_together

    jobs = _small_jobs() + [
        Job(Scenario("lqr", "balance", "disturbance", configuration="upright", gains="design", seed=2, duration=2.0),
            ("cart position", "pendulum angle"), trajectory=True),
        Job(Scenario("pid", "position", duration=0.5, configuration="hanging"), ("cart position",)),
    ]
    import ipmj.gains.sets

    monkeypatch.setattr(ipmj.gains.sets, "tuned_gain_sets", lambda: {})  # the last job's tuned gains: none
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    together = run_jobs_together(jobs)
    assert [strip(r) for r in together] == [strip(run_job(j)) for j in jobs]
    assert together[-1]["status"] == "error" and together[-1]["reason"].startswith("no tuned gains")
    assert together[-2]["trajectory"] is not None and all(r["wall_s"] > 0 for r in together)


def test_a_figure_s_time_axis_shows_the_transient():
    from ipmj.experiments.figures import MIN_SPAN, SPAN_FACTOR, time_span

    runs = {"hybrid": {"settling_time": 0.8}, "pid": {"settling_time": 1.3}, "lqr": {"settling_time": None}}
    assert time_span(runs, 30.0) == SPAN_FACTOR * 1.3  # twice the slowest that settled
    assert time_span(runs, 2.0) == 2.0  # never past the horizon
    assert time_span({"a": {"settling_time": 0.01}}, 30.0) == MIN_SPAN
    assert time_span({"a": {"settling_time": None}}, 30.0) == 30.0  # none settled: the whole run


def test_the_tuned_panel_draws_the_design_lqr_beside_the_tuned_controllers(quick):
    from ipmj.experiments.reproduce import _panels
    from ipmj.runs.scenario import Scenario

    out, doc = quick
    results = {Scenario.from_dict(r["scenario"]).key: r for r in doc["runs"]}
    # trajectories are not kept in results.json: the panels name the lines and their outcomes
    panels = _panels(TABLES["IV"], results, "hanging", QUICK_HORIZON)
    assert set(panels["tuned"]) == {"hybrid", "lqr", "pid", "lqr (design)"}
    assert set(panels["paper"]) == {"hybrid", "lqr", "pid"}
    design = next(r for r in doc["runs"] if r["scenario"]["gains"] == "design" and r["scenario"]["seed"] == 0
                  and r["key"] == TABLES["IV"].scenario("lqr", "hanging", "design", 0, QUICK_HORIZON).key_text)
    assert panels["tuned"]["lqr (design)"]["status_text"] == analysis.status_text(design)


def test_every_primary_table_of_a_step_has_a_time_optimal_row_and_a_ratio_column(quick):
    # Issue 33: the bound of the table's task and plant (ipmj.bounds), and each settling time
    # over it; a table of the pendulum angle says why it has none.
    out, doc = quick
    report = (out / "REPORT.md").read_text()
    for tid, tj in doc["tables"].items():
        tdef = TABLES[tid]
        section = report.split(f"### Table {tid}: ", 1)[1].split("\n### ", 1)[0]
        if tdef.measure == "pendulum angle":
            assert "none" in tj["bound"] and "| time-optimal |" not in section
            continue
        bound = tj["bound"]
        assert 0 < bound["lower"] < bound["settling_time"] and "Ts ours/time-optimal" in section
        row = next(line for line in section.splitlines() if line.startswith("| time-optimal |"))
        assert f"{bound['settling_time']:.3f}, lower bound {bound['lower']:.3f}" in row
        hybrid = tj["results"][tdef.primary_configuration]["tuned"]["controllers"]["hybrid"]
        line = next(line for line in section.splitlines() if line.startswith("| tuned | hybrid |"))
        assert f" {hybrid['ours']['settling_time'] / bound['settling_time']:.2f} |" in line
    assert json.loads((out / "bounds.json").read_text())["bounds"]  # the bounds, kept in the output


def test_the_report_opens_with_each_claims_size_ours_and_its_feasibility(quick):
    from ipmj.experiments.physical_limit import FEASIBILITY

    out, doc = quick
    report = (out / "REPORT.md").read_text()
    opening = report.split("## Conclusion", 1)[0]
    assert "| claim | the paper's size | ours over the tunes | feasible under the limit? |" in opening
    for j in doc["claims"]["tuned_primary"]:
        assert f"| {j['id']} |" in opening
        for c in j["comparisons"]:
            if c["index"] == "settling_time" and c.get("paper_pct_text") is not None:
                f = c["feasibility"]
                assert f["verdict"] in FEASIBILITY
                assert f["target_s"] == pytest.approx(c["paper_pct_text"] / 100 * f["rival_s"])
                assert f"{c['table']} Ts {c['a']}/{c['b']}: {f['verdict']}" in opening
    # The conclusion names the sizes physics rules out (the quick run's rivals: hanging position).
    conclusion = report.split("## Conclusion", 1)[1].split("\n## ", 1)[0]
    assert "Physics rules out" in conclusion
    assert "## The physical limit" in report


def test_the_mpc_is_a_row_of_every_table_and_has_its_section(quick):
    # Issue 34, Done-when 4: ipmj's MPC runs every table (both configurations) with its shipped
    # tuned gains, and the report judges it against the tuned hybrid and the time-optimal bound.
    from ipmj.experiments import beyond_paper
    from ipmj.gains.sets import has_plugin_gains

    out, doc = quick
    for tid, tj in doc["tables"].items():
        for conf in CONFIGURATIONS:
            row = tj["results"][conf]["mpc"]
            assert has_plugin_gains("mpc", conf, TABLES[tid].task)  # the shipped file has every one
            assert row["gains"] == "tuned" and list(row["controllers"]) == ["mpc"], (tid, conf)
    assert doc["meta"]["mpc"]["untuned"] == []
    report = (out / "REPORT.md").read_text()
    section = report[report.index("## Beyond the paper: MPC"):report.index("## Tuning")]
    judged = doc["mpc"]
    vs_hybrid = [c for c in judged["comparisons"] if c["rival"] == "hybrid" and c["rival_gains"] == "tuned"]
    # one comparison per index the table reports (settling time, overshoot), on every table that has them
    assert {c["table"] for c in vs_hybrid} == {
        t for t in doc["tables"] if {"settling_s", "overshoot_pct"} & set(TABLES[t].paper_indices)}
    for c in vs_hybrid:
        assert c["verdict"] in ("holds", "does not hold", "inconclusive")
        assert f"| {c['claim']} | **{c['verdict']}** |" in section
    # the MPC's settling over the bound, as the tables' column gives it, and the goal's sentence
    reached = {g["table"]: g for g in beyond_paper.goal(doc)}
    assert set(reached) == {"IV", "X"}
    for tid, g in reached.items():
        tj = doc["tables"][tid]
        mine = tj["results"][TABLES[tid].primary_configuration]["mpc"]["controllers"]["mpc"]
        if mine["settled"]:
            assert g["ratio"] == pytest.approx(mine["ours"]["settling_time"] / tj["bound"]["settling_time"], rel=1e-12)
            assert f"Table {tid}: {g['ratio']:.2f} times the bound" in section
    # and what the MPC reaches tuned for settling alone (the shipped results, in results.json too)
    from ipmj.mpc import settling_floor

    assert doc["mpc_settling_floor"] == settling_floor.load()
    for r in doc["mpc_settling_floor"]["results"]:
        assert f"Table {r['table']}: {r['best_s']:.3f} s, {r['best_ratio']:.2f} times the bound" in section
    plan = beyond_paper.planning("tuned", "hanging", "position")  # Table IV's
    assert isinstance(plan["horizon"], int) and isinstance(plan["period_ticks"], int)
    assert f"| {plan['horizon']} | {plan['period_ticks']} |" in section


def test_the_mpc_row_runs_its_defaults_where_the_tuned_gains_lack_it(tmp_path, monkeypatch, capsys):
    # A tuned-gains file of your own (ipmj reproduce --tuned-gains FILE) without MPC entries: the
    # MPC's row runs its defaults, and says so; --controller mpc sets its gains; a plug-in of
    # yours is a row of its own after it.
    from ipmj.gains import sets as gainsets
    from ipmj.experiments.plugin_rows import ROW, Row, rows_for

    data = gainsets.tuned_gains()
    data["gains"].pop("mpc")
    own = tmp_path / "own.json"
    own.write_text(json.dumps(data))
    problems = [("position", "hanging"), ("velocity", "hanging")]
    assert rows_for(None, "default", problems) == [Row(s, s, "tuned") for s in gainsets.BEYOND_PAPER]  # shipped
    monkeypatch.setenv(gainsets.TUNED_GAINS_ENV, str(own))
    row, *others = rows_for(None, "default", problems)
    assert others == [Row(s, s, "tuned") for s in gainsets.BEYOND_PAPER if s != "mpc"]
    assert row == Row("mpc", "mpc", "tuned", frozenset(problems)) and row.gains_for("position", "hanging") == "default"
    assert capsys.readouterr().err == ("ipmj reproduce: note: the tuned gains have no mpc for hanging position, "
                                       "hanging velocity: it runs its default gains there\n")
    assert rows_for("mpc", "tuned", problems)[0] == Row("mpc", "mpc", "tuned")
    assert rows_for("examples.pole_placement:PolePlacement", "default", problems)[len(gainsets.BEYOND_PAPER):] == [
        Row(ROW, "examples.pole_placement:PolePlacement", "default")]

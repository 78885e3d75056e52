"""Independent tunes (issue 25): how a scenario names one (``ipmj/tunes/tune_S.json``, or a
folder of your own through ``IPMJ_TUNES``), and the reproduction's verdicts over the tunes, on
constructed tunes."""

from __future__ import annotations

import json
import math

import pytest

from ipmj.gains import sets as gainsets
from ipmj.runs.scenario import Scenario, run_scenario


@pytest.fixture
def own_tunes(tmp_path, monkeypatch):
    """A folder of two constructed tunes (``IPMJ_TUNES``) of the claims' searches: tune 1 is
    tune 0's gains with the LQR's hanging position weights doubled (another LQR), tune 2 tune
    0's own gains."""
    base = gainsets.tuned_gains()
    keep = {f: {c: {t: base["gains"][f][c][t] for t in ts} for c, ts in (("hanging", ("position", "velocity")),
                                                                          ("upright", ("balance",)))}
            for f in ("hybrid", "lqr", "pid")}
    one = json.loads(json.dumps(keep))
    lqr = one["lqr"]["hanging"]["position"]
    lqr["Q_diag"] = [2 * q for q in lqr["Q_diag"]]  # another LQR: other gains, another response
    for tune, gains in ((1, one), (2, keep)):
        (tmp_path / f"tune_{tune}.json").write_text(json.dumps({"gains": gains, "command": f"ipmj tune --seed {tune}"}))
    (tmp_path / "notes.txt").write_text("not a tune")
    monkeypatch.setenv(gainsets.TUNES_ENV, str(tmp_path))
    return tmp_path


def test_a_scenario_names_its_tune(own_tunes):
    assert gainsets.available_tunes() == (0, 1, 2)
    base = Scenario(controller="lqr", task="position", configuration="hanging")
    t1 = Scenario(controller="lqr", task="position", configuration="hanging", tune=1)
    assert "tune" not in base.as_dict() and base.key[-1] == base.horizon  # tune 0: what it was before
    assert t1.as_dict()["tune"] == 1 and t1.key[-1] == ("tune", 1) and t1.stem == base.stem + "_t1"
    assert Scenario.from_dict(t1.as_dict()) == t1
    own = json.loads((own_tunes / "tune_1.json").read_text())["gains"]["lqr"]["hanging"]["position"]
    assert gainsets.resolve_gains(t1)["Q_diag"] == own["Q_diag"] != gainsets.resolve_gains(base)["Q_diag"]
    run = run_scenario(dataclass_replace(t1, duration=0.5))
    assert run.metadata["scenario"]["tune"] == 1 and run.metadata["gains"] == gainsets.resolve_gains(t1)
    assert not run.equals(run_scenario(dataclass_replace(base, duration=0.5)))


def dataclass_replace(s, **kw):
    import dataclasses

    return dataclasses.replace(s, **kw)


@pytest.mark.parametrize("kw,match", [
    ({"tune": 99}, "there is no tune 99; the tunes are 0, 1, 2"),
    ({"tune": 1, "gains": "paper"}, "tune 1 applies to the tuned gains only"),
    ({"tune": -1}, "there is no tune -1"),
    ({"tune": True}, "tune must be an integer"),
])
def test_a_bad_tune_is_one_line(own_tunes, kw, match):
    with pytest.raises(ValueError, match=match):
        Scenario(controller="lqr", task="position", configuration="hanging", **kw)


def test_a_tune_without_that_search_says_what_the_tunes_cover(own_tunes):
    with pytest.raises(ValueError, match="tune 1 has no gains for mrac / hanging / position: the independent tunes"):
        gainsets.resolve_gains(Scenario(controller="mrac", task="position", configuration="hanging", tune=1))


def test_ipmj_run_takes_a_tune(own_tunes, tmp_path):
    from ipmj.cli import main

    out = tmp_path / "runs"
    assert main(["run", "--controller", "lqr", "--tune", "2", "--duration", "0.5", "--out", str(out)]) == 0
    (result,) = [json.loads(p.read_text()) for p in out.glob("*_t2.json")]
    assert result["scenario"]["tune"] == 2


def test_the_reproduction_judges_every_tuned_claim_over_the_tunes(own_tunes, tmp_path):
    from ipmj.experiments.reproduce import reproduce
    from ipmj.experiments.verdicts import over_tunes

    doc = reproduce(tmp_path / "repro", tables=["IV"], quick=True, seeds=3, jobs=1, logs="none", figures=False,
                    progress=False)
    tunes = list(gainsets.available_tunes())
    assert tunes == [0, 1, 2]
    assert doc["meta"]["tunes"] == tunes
    judged = doc["claims"]["tuned_primary"]
    assert sorted(j["id"] for j in judged) == ["A-nominal-overshoot", "A-nominal-settling"]  # Table IV's
    report = (tmp_path / "repro" / "REPORT.md").read_text()
    for j in judged:
        ot = j["over_tunes"]
        assert ot["tune_ids"] == tunes and len(ot["verdicts"]) == len(tunes) and ot["verdicts"][0] == j["verdict"]
        assert {k: ot[k] for k in ("verdict", "text", "holds", "tunes")} == \
            {k: over_tunes(ot["verdicts"])[k] for k in ("verdict", "text", "holds", "tunes")}
        for c, spread in zip(j["comparisons"], ot["comparisons"]):
            assert spread["ratios"][0] == c["ratio"] and len(spread["ratios"]) == len(tunes)
        assert f"over {len(tunes)} independent tunes: **{ot['verdict']}** ({ot['text']})" in report
    # each tune's runs are in the results, under its own key
    for tune in tunes[1:]:
        assert sum(r["scenario"].get("tune") == tune for r in doc["runs"]) == 3  # hybrid, LQR, PID of Table IV
    # tune 2 is tune 0's gains: the same verdicts; tune 1's LQR is another: its ratios differ
    for j in judged:
        v = j["over_tunes"]
        assert v["verdicts"][2] == v["verdicts"][0]
        assert [c["ratios"][2] for c in v["comparisons"]] == [c["ratios"][0] for c in v["comparisons"]]
    settling = next(j for j in judged if j["id"] == "A-nominal-settling")["over_tunes"]["comparisons"]
    assert settling[1]["ratios"][1] != settling[1]["ratios"][0]  # hybrid/LQR under the other LQR


def test_a_non_zero_seed_reruns_to_its_shipped_first_restart():
    # Seed 1's PID hanging velocity search (ipmj/tunes/tune_1.json, the smallest of a tune)
    # as `ipmj tune --seed 1` runs it, its first restart alone (restarts=1 under the shipped
    # budget: the same cap of that restart): its start, seed, generations, evaluations and stop
    # exactly, its best and best-so-far history to 1e-9 relative (the file was written on
    # another machine, or may be: tests/test_tuning.py says why the discrete outcomes cannot
    # flip). A whole search's rerun is tests/test_tuning.py's (tune 0's); this one shows the
    # seed reaching the search.
    from pathlib import Path

    from test_tuning import SHIPPED_RTOL, assert_close

    import ipmj
    from ipmj.tuning import tune_one

    data = json.loads((Path(ipmj.__file__).parent / "tunes" / "tune_1.json").read_text())
    assert data["cost"]["seed"] == 1 and "--seed 1" in data["command"]
    shipped = data["search"]["pid"]["hanging"]["velocity"]
    assert shipped["converged"] and len(shipped["restarts"]) == 2
    res = tune_one("pid", "hanging", "velocity", restarts=1, evaluations=shipped["budget_evaluations"], seed=1,
                   jobs=1)
    (first,) = res["restarts"]
    # Fields the record gained since (issue 32): how it started, CMA-ES's step at its stop.
    assert first.pop("kind") == "initial" and 0 < first.pop("step_end") < 2.0
    assert first.pop("min_generations") == 60
    assert_close(first, shipped["restarts"][0], where="first restart")
    assert math.isclose(res["cost"], shipped["restarts"][0]["best"], rel_tol=SHIPPED_RTOL)
    assert not res["converged"]  # one restart cannot agree with another
    # tune 0's search of the same loop, seed 0: another seed, another path
    tune0 = gainsets.tuned_gains()["search"]["pid"]["hanging"]["velocity"]
    assert tune0["restarts"][0]["seed"] != first["seed"]
    assert not math.isclose(tune0["restarts"][0]["best"], first["best"], rel_tol=1e-6)


@pytest.fixture
def partial_tunes(tmp_path, monkeypatch):
    """Two constructed tunes with a gap each: tune 1's hybrid upright balance search did not
    converge (its search record says so), tune 2 has no PID hanging position gains."""
    base = gainsets.tuned_gains()
    keep = {f: {c: {t: base["gains"][f][c][t] for t in ts} for c, ts in (("hanging", ("position", "velocity")),
                                                                          ("upright", ("balance",)))}
            for f in ("hybrid", "lqr", "pid")}
    one = {"gains": keep, "search": {"hybrid": {"upright": {"balance": {"converged": False, "cost": 9.0}},
                                                "hanging": {"position": {"converged": True}}}}}
    two = {"gains": json.loads(json.dumps(keep))}
    del two["gains"]["pid"]["hanging"]["position"]
    for tune, data in ((1, one), (2, two)):
        (tmp_path / f"tune_{tune}.json").write_text(json.dumps(data))
    monkeypatch.setenv(gainsets.TUNES_ENV, str(tmp_path))
    return tmp_path


def test_a_tune_counts_for_a_claim_only_where_its_searches_for_it_converged(partial_tunes):
    from ipmj.experiments.tables import CLAIMS, TABLES
    from ipmj.experiments.tunes import claim_gaps, gap_text, tune_tables

    claims = {c.id: c for c in CLAIMS}
    assert gainsets.tune_search_gap(1, "hybrid", "upright", "balance") == "did not converge"
    assert gainsets.tune_search_gap(1, "hybrid", "hanging", "position") is None  # converged: True
    assert gainsets.tune_search_gap(1, "lqr", "upright", "balance") is None  # no record: as given
    assert gainsets.tune_search_gap(2, "pid", "hanging", "position") == "has no gains for it"
    assert gainsets.tune_search_gap(0, "hybrid", "upright", "balance") is None  # the shipped tune 0
    assert claim_gaps(1, claims["B-nominal"]) == ["hybrid/upright/balance did not converge"]
    assert claim_gaps(1, claims["B-angle"]) == ["hybrid/upright/balance did not converge"]  # XI, XIII, XV: once
    assert claim_gaps(1, claims["A-nominal-settling"]) == []
    assert claim_gaps(2, claims["A-mass-variation"]) == ["pid/hanging/position has no gains for it"]
    assert claim_gaps(2, claims["B-disturbance"]) == []
    assert gap_text(1, claims["B-angle"]) == "hybrid upright balance did not converge"
    (tmp := partial_tunes / "tune_3.json").write_text(json.dumps({"gains": {"hybrid": {"hanging": {}}}}))
    assert gap_text(3, claims["B-nominal"]) == "no gains for hybrid, lqr, pid upright balance"
    tmp.unlink()
    tdefs = [TABLES[t] for t in ("IV", "V", "X", "XI")]
    assert [t.id for t in tune_tables(tdefs, 1)] == ["IV"]  # X, XI: B claims; V: no claim
    assert [t.id for t in tune_tables(tdefs, 2)] == ["X"]  # B-angle needs XIII and XV as well


def test_the_reproduction_leaves_a_tune_out_of_the_claims_it_does_not_count_for(partial_tunes, tmp_path):
    from ipmj.experiments.reproduce import reproduce

    doc = reproduce(tmp_path / "repro", tables=["IV"], quick=True, seeds=1, jobs=1, logs="none", figures=False,
                    progress=False)
    assert doc["meta"]["tunes"] == [0, 1, 2]
    assert sum(r["scenario"].get("tune") == 1 for r in doc["runs"]) == 3  # hybrid, LQR, PID of Table IV
    assert not any(r["scenario"].get("tune") == 2 for r in doc["runs"])  # not made: it counts for no claim here
    report = (tmp_path / "repro" / "REPORT.md").read_text()
    for j in doc["claims"]["tuned_primary"]:
        ot = j["over_tunes"]
        assert ot["tune_ids"] == [0, 1] and ot["tunes"] == 2 and len(ot["verdicts"]) == 2
        assert ot["left_out"] == [{"tune": 2, "why": "no gains for pid hanging position"}]
        assert ot["verdicts"] == [j["verdict"]] * 2  # tune 1's hanging gains are tune 0's
        assert ot["left_out_text"] == "tune 2 left out (no gains for pid hanging position)"
        assert f"({ot['text']}; {ot['left_out_text']})" in report
        assert f"ratios across tunes 0, 1: " in report
    assert "a tune counted for a claim only where its searches for that claim converged" in report


def test_every_shipped_tune_names_its_seed_commands_and_each_search_s_outcome():
    # The data files behind the verdicts over tunes: each is `ipmj tune --seed S` of its name's
    # S, records the commands that wrote it, and per search its cost, evaluations, convergence
    # and wall time, which tune_search_gap reads (a tune is left out of the claims resting on a
    # search that did not converge).
    from ipmj.experiments.tunes import extra_tunes

    assert extra_tunes(), "no independent tune ships"
    for tune in extra_tunes():
        data = gainsets.tune_data(tune)
        assert data["cost"]["seed"] == tune and f"--seed {tune} " in data["command"] + " "
        assert all(f"--seed {tune} " in m["command"] + " " for m in data.get("merges", []))
        for family, by_conf in data["gains"].items():
            for conf, by_task in by_conf.items():
                for task in by_task:
                    record = data["search"][family][conf][task]
                    assert isinstance(record["converged"], bool) and record["wall_s"] > 0 and record["evaluations"] > 0
                    # A search counts where it ended (converged or a spike) and no check beat it.
                    assert (gainsets.tune_search_gap(tune, family, conf, task) is None) == \
                        (gainsets.search_ending(record) != "not converged")


def test_ipmj_run_notes_a_tune_s_search_that_did_not_converge(partial_tunes, tmp_path, capsys):
    from ipmj.cli import main

    base = ["run", "--controller", "hybrid", "--configuration", "upright", "--task", "balance", "--duration", "0.2",
            "--out", str(tmp_path)]
    assert main([*base, "--tune", "1"]) == 0
    assert capsys.readouterr().err == ("ipmj run: note: tune 1's hybrid/upright/balance search did not converge: "
                                       "these gains are its best, not a converged tune\n")
    assert main([*base, "--tune", "2"]) == 0  # no search record: gains as given, nothing to note
    assert capsys.readouterr().err == ""

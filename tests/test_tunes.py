"""Independent tunes (issue 25): how a scenario names one (``ipmj/tunes/tune_S.json``, or a
folder of your own through ``IPMJ_TUNES``), and the reproduction's verdicts over the tunes, on
constructed tunes."""

from __future__ import annotations

import json
import math

import pytest

from ipmj import gainsets
from ipmj.scenario import Scenario, run_scenario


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


def test_a_small_search_of_a_non_zero_seed_reruns_to_its_gains():
    # Seed 1's LQR hanging velocity search (ipmj/tunes/pending/tune_1.json, the smallest of a
    # tune) rerun as `ipmj tune --seed 1` runs it: the same evaluations, restarts and stops
    # exactly, the gains and cost to 1e-9 relative (the file was written on another machine, or
    # may be: tests/test_tuning.py says why the discrete outcomes cannot flip).
    from pathlib import Path

    from test_tuning import SHIPPED_RTOL, assert_close

    import ipmj
    from ipmj.tuning import tune_one

    data = json.loads((Path(ipmj.__file__).parent / "tunes" / "pending" / "tune_1.json").read_text())
    assert data["cost"]["seed"] == 1 and "--seed 1" in data["command"]
    shipped = data["search"]["lqr"]["hanging"]["velocity"]
    res = tune_one("lqr", "hanging", "velocity", restarts=shipped["max_restarts"],
                   evaluations=shipped["budget_evaluations"], seed=1, jobs=2)
    assert (res["evaluations"], res["converged"]) == (shipped["evaluations"], True)
    assert [(r["evaluations"], r["stop"]) for r in res["restarts"]] == [(r["evaluations"], r["stop"])
                                                                      for r in shipped["restarts"]]
    assert_close(res["gains"], data["gains"]["lqr"]["hanging"]["velocity"], where="gains")
    assert math.isclose(res["cost"], shipped["cost"], rel_tol=SHIPPED_RTOL)
    # tune 0's search of the same loop, seed 0: another seed, another path (its restarts differ)
    tune0 = gainsets.tuned_gains()["search"]["lqr"]["hanging"]["velocity"]
    assert [r["seed"] for r in tune0["restarts"]] != [r["seed"] for r in shipped["restarts"]]

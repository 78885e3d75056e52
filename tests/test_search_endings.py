"""How a search ends (issue 32): converged by the rule (with its box restart), at an isolated
spike (``ipmj.tuning.neighbourhood``'s rule), or not at all; what ``ipmj run`` notes of it;
and a default run under the 20 N limit the tuned gains and the reproduction use."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import ipmj

from ipmj.gains import sets as gainsets
from ipmj.cli import main
from ipmj.plant.parameters import ACTUATOR_LIMIT
from ipmj.runs.scenario import Scenario
from ipmj.tuning import neighbourhood as nb
from ipmj.tuning.search import agreeing, confirmed, has_converged, locally_converged

#: Seed 5's LQR hanging position search under the rule of issue 32, as `ipmj tune --seed 5`
#: ran it (ipmj/tunes/pending/README.md): its first three restarts, and the box restart after them.
SEED_5_PLATEAU = [
    {"kind": "initial", "best": 0.632603, "stalled": True, "generations": 60, "stop": "stalled"},
    {"kind": "local", "best": 0.667245, "stalled": True, "generations": 60, "stop": "stalled"},
    {"kind": "local", "best": 0.632571, "stalled": True, "generations": 60, "stop": "stalled"},
]
SEED_5_BOX = {"kind": "box", "best": 0.344319, "stalled": True, "generations": 99, "stop": "stalled"}


def test_the_rule_refuses_seed_5s_lqr_plateau():
    flat = [1.0] * 100  # the search's best-so-far had stalled: the first clause holds
    # Under the rule before issue 32 the plateau converged: two restarts agree within 1%...
    assert locally_converged(SEED_5_PLATEAU, flat)
    # ...but they started on it. No box restart has tested it: not converged.
    assert not confirmed(SEED_5_PLATEAU, dimension=4) and not has_converged(SEED_5_PLATEAU, flat, dimension=4)
    # The box restart found a point 46% lower: the plateau is refuted, and no restart agrees yet.
    after = SEED_5_PLATEAU + [SEED_5_BOX]
    assert confirmed(after, dimension=4) and not agreeing(after) and not has_converged(after, flat, dimension=4)


def test_the_shipped_seed_5_lqr_hanging_searches_are_that_search_under_the_new_rule():
    # ipmj/tunes/tune_5.json: the same first restarts as above, the box restart after them, and
    # convergence where every other seed's LQR lands (0.344 and 0.0414), not on the plateaus.
    data = gainsets.tune_data(5)
    position = data["search"]["lqr"]["hanging"]["position"]
    assert [(r["kind"], round(r["best"], 6)) for r in position["restarts"][:4]] == \
        [(r["kind"], r["best"]) for r in SEED_5_PLATEAU + [SEED_5_BOX]]
    assert position["converged"] and 0.343 < position["cost"] < 0.345
    velocity = data["search"]["lqr"]["hanging"]["velocity"]
    assert velocity["converged"] and 0.0413 < velocity["cost"] < 0.0416
    assert any(r["kind"] == "box" for r in velocity["restarts"])


def _result(ratios_at_spike_step: list[float], best: float = 1.0) -> dict:
    steps = [{"step": s, "costs": [best * r for r in ratios_at_spike_step], "ratios": ratios_at_spike_step,
              "within": sum(1 for r in ratios_at_spike_step if abs(r - 1) <= 0.01)} for s in nb.STEPS]
    return {"best": best, "steps": steps}


def test_the_spike_rule_needs_every_neighbour_at_its_step_above_one_percent():
    assert nb.is_spike(_result([1.02] * 12))
    assert not nb.is_spike(_result([1.02] * 11 + [1.009]))  # one neighbour agrees within 1%
    assert not nb.is_spike(_result([1.02] * 10))  # fewer than 6 lines
    with pytest.raises(ValueError, match="no step of 0.002"):
        nb.is_spike({"best": 1.0, "steps": [{"step": 0.05, "ratios": [2.0] * 12, "within": 0}]})
    record = nb.spike_record(_result([1.5] * 12, best=0.9), lines=6, seed=0, command="cmd")
    assert (record["step"], record["within"], record["median_ratio"], record["best"]) == (0.002, 0, 1.5, 0.9)


def test_mark_spike_marks_only_an_unconverged_search():
    data = {"gains": {}, "search": {"fuzzy": {"upright": {"position": {"converged": False},
                                                          "velocity": {"converged": True}}}}}
    spike = nb.spike_record(_result([1.5] * 12), lines=6, seed=0, command="cmd")
    marked = nb.mark_spike(data, "fuzzy", "upright", "position", spike)
    assert gainsets.search_ending(marked["search"]["fuzzy"]["upright"]["position"]) == "spike"
    assert gainsets.search_ending(data["search"]["fuzzy"]["upright"]["position"]) == "not converged"  # a copy
    with pytest.raises(ValueError, match="converged: it needs no spike"):
        nb.mark_spike(data, "fuzzy", "upright", "velocity", spike)
    with pytest.raises(ValueError, match="no search record of fuzzy/hanging/position"):
        nb.mark_spike(data, "fuzzy", "hanging", "position", spike)


def test_a_spike_counts_as_ended_and_ipmj_run_notes_it(tmp_path, capsys):
    assert gainsets.search_ending(gainsets.search_record(0, "fuzzy", "upright", "position")) == "spike"
    assert gainsets.tune_search_gap(0, "fuzzy", "upright", "position") is None
    assert main(["run", "--controller", "fuzzy", "--configuration", "upright", "--task", "position",
                 "--duration", "0.5", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("ipmj run: note: the tuned gains' fuzzy/upright/position search ended at an isolated "
                          "spike (its neighbours cost x1.074 to x1.691 its best)"), err
    # A converged search: no note.
    assert main(["run", "--controller", "fuzzy", "--configuration", "upright", "--task", "velocity",
                 "--duration", "0.5", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().err == ""


def test_a_default_scenario_is_under_the_actuator_limit():
    assert Scenario(controller="lqr", task="position", configuration="hanging").force_limit == ACTUATOR_LIMIT == 20.0
    assert Scenario(controller="lqr", task="position", configuration="hanging").stem == \
        "position_nominal_hanging_tuned_lqr_s0"  # the default: not named in the stem


@pytest.mark.parametrize("family", gainsets.FAMILIES)
def test_ipmj_run_with_default_options_peaks_at_no_more_than_20_n(family, tmp_path, capsys):
    assert main(["run", "--controller", family, "--configuration", "hanging", "--task", "position",
                 "--out", str(tmp_path)]) == 0
    (result,) = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    assert result["scenario"]["force_limit"] == ACTUATOR_LIMIT
    peak = result["measures"]["cart position"]["peak_force"]
    assert 0 < peak <= ACTUATOR_LIMIT
    assert f"peak force {peak:.4g} N" in capsys.readouterr().out


def test_force_limit_none_lifts_the_limit(tmp_path, capsys):
    assert main(["run", "--controller", "lqr", "--configuration", "hanging", "--task", "position",
                 "--force-limit", "none", "--out", str(tmp_path)]) == 0
    (result,) = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    assert result["scenario"]["force_limit"] is None
    assert result["measures"]["cart position"]["peak_force"] > 100  # the tuned LQR unsaturated


def test_a_check_that_beat_the_best_ends_the_search_not_converged(tmp_path, monkeypatch):
    record = {"converged": True, "ended": "converged", "restarts": []}
    assert gainsets.search_ending(record) == "converged"
    assert gainsets.search_ending({**record, "check": {"verdict": "confirmed"}}) == "converged"
    assert gainsets.search_ending({**record, "check": {"verdict": "beaten"}}) == "not converged"
    # Tune 1's hybrid hanging position search as it was before it was continued: its check beat
    # it, so tune 1 was left out of the claims resting on it, with the reason.
    data = json.loads((Path(ipmj.__file__).parent / "tunes" / "tune_1.json").read_text())
    searched = data["search"]["hybrid"]["hanging"]["position"]
    searched.update(cost=0.3405, converged=True, ended="converged",
                    check={"best": 0.2999, "recorded_best": 0.3405, "verdict": "beaten", "generations": 455})
    (tmp_path / "tune_1.json").write_text(json.dumps(data))
    monkeypatch.setenv(gainsets.TUNES_ENV, str(tmp_path))
    assert gainsets.tune_search_gap(1, "hybrid", "hanging", "position") == \
        "was beaten by a box restart (0.2999 against 0.3405)"
    from ipmj.experiments.tables import CLAIMS
    from ipmj.experiments.tunes import gap_text

    claim = next(c for c in CLAIMS if c.id == "A-nominal-settling")
    assert gap_text(1, claim) == "hybrid hanging position was beaten by a box restart (0.2999 against 0.3405)"


def _small_search(tmp_path, budget: int):
    """A PID hanging velocity search of ``budget`` evaluations on 1 s runs, into a gains file:
    (its path, its data, its search record)."""
    gains_file = tmp_path / "gains.json"
    assert main(["tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "velocity",
                 "--budget", str(budget), "--horizon", "1", "--jobs", "1", "--out", str(gains_file)]) == 0
    data = json.loads(gains_file.read_text())
    return gains_file, data, data["search"]["pid"]["hanging"]["velocity"]


def test_check_runs_one_box_restart_and_records_its_verdict(tmp_path, capsys):
    # A small search of a tiny budget, then its check: one box restart from another stream of
    # the same seed, its cap given (by default at least twice the stagnation horizon: check_cap),
    # its verdict against the recorded best.
    from ipmj.tuning import check

    gains_file, data, record = _small_search(tmp_path, 40)
    assert not check.needs_check(record)  # a search of 40 evaluations did not converge: nothing to check
    assert check.check_cap(record, 3) == 2 * 7 * 174  # popsize 7, the horizon's 174 generations
    assert check.main([str(gains_file), "--searches", "pid/hanging/velocity", "--cap", "20"]) == 0
    entry = json.loads(gains_file.read_text())["search"]["pid"]["hanging"]["velocity"]["check"]
    assert entry["kind"] == "box" and entry["sigma0"] == 2.0 and entry["evaluations"] <= 20
    assert entry["verdict"] == ("confirmed" if entry["best"] >= 0.99 * record["cost"] else "beaten")
    assert entry["recorded_best"] == record["cost"] and entry["command"].endswith("--searches pid/hanging/velocity --cap 20")
    # The same check again: the same restart, bit for bit (its seed is the search's).
    again = check.check_search("pid", "hanging", "velocity", record, seed=0, cap=20)
    assert (again["seed"], again["best"], again["evaluations"]) == (entry["seed"], entry["best"], entry["evaluations"])
    assert "1 searches checked" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        check.main([str(gains_file), "--searches", "pid/hanging/nope"])


def test_a_beaten_search_continues_from_its_checks_point(tmp_path, capsys):
    # A search whose check beat it goes on from the check's point (ipmj.tuning.continuation):
    # the check becomes its box restart, local restarts follow, and the record is replaced. A
    # small search, its recorded best made worse by hand so that its check beats it.
    from ipmj.tuning import check

    gains_file, data, record = _small_search(tmp_path, 200)
    shipped_restarts = [r["seed"] for r in record["restarts"]]
    record["cost"] *= 1.5
    gains_file.write_text(json.dumps(data))
    assert check.main([str(gains_file), "--searches", "pid/hanging/velocity", "--continue", "--cap", "100"]) == 0
    data = json.loads(gains_file.read_text())
    record = data["search"]["pid"]["hanging"]["velocity"]
    assert "check" not in record and record["continued"]["check_best"] < record["continued"]["from_cost"]
    kinds = [r["kind"] for r in record["restarts"]]
    assert [r["seed"] for r in record["restarts"][:len(shipped_restarts)]] == shipped_restarts
    assert kinds[len(shipped_restarts)] == "box" and len(kinds) > len(shipped_restarts) + 1  # then on
    assert record["cost"] <= record["continued"]["check_best"]
    assert record["ended"] == ("converged" if record["converged"] else "not converged")
    assert data["gains"]["pid"]["hanging"]["velocity"]["channels"]["velocity"]["kp"] > 0
    assert "continued from" in capsys.readouterr().out


def test_the_check_table_says_what_decides_each_shipped_search(capsys):
    # ipmj/tunes/README.md's table: a full-horizon check, a check that re-found the best, a
    # search's own box restart, a beaten search continued, and a search nothing decides yet.
    from ipmj.tuning import check_table

    tunes = Path(ipmj.__file__).parent / "tunes"
    assert check_table.main([str(tunes / "tune_2.json"), "--searches", "hybrid/upright/balance",
                             "hybrid/hanging/position", "lqr/hanging/velocity"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 5 and out[0].startswith("| file | search | ended |")
    rows = {line.split(" | ")[1]: line for line in out[2:]}
    assert "check confirmed (2.236, a full test, 613 generations)" in rows["hybrid/upright/balance"]
    assert rows["hybrid/hanging/position"].endswith("| its own box restart |")
    assert "a full test, 200 generations" in rows["lqr/hanging/velocity"]
    record = {"cost": 1.0, "dimension": 3, "restarts": [], "check": {
        "best": 1.5, "recorded_best": 1.0, "generations": 60, "stop": "stalled", "verdict": "confirmed"}}
    assert check_table.how_decided(record).startswith("**not decided**: its check stopped at 60 generations")
    assert check_table.how_decided({"cost": 1.0, "dimension": 3, "restarts": []}) == "**not checked**"


def test_a_check_completes_a_search_that_lacked_only_a_box_restart_after_its_best():
    # Restarts that agree and a stalled history, then the restarts ran out: the rule's one
    # missing piece is a box restart after the best. A check that ran as a full test and did not
    # beat the best completes it; a weak or a beating check does not, nor one of a search whose
    # restarts never agreed.
    from ipmj.tuning import check
    from ipmj.tuning.search import box_generations, decimate

    history = [2.0] * 10 + [1.0] * 990
    restarts = [{"kind": "initial", "best": 1.0, "stalled": True, "generations": 80},
                {"kind": "local", "best": 1.005, "stalled": True, "generations": 60}]

    def record(check_entry):
        return {"cost": 1.0, "dimension": 3, "ended": "not converged", "converged": False, "evaluations": 1000,
                "history": decimate(history), "restarts": [dict(r) for r in restarts], "check": check_entry}

    full = {"best": 1.3, "recorded_best": 1.0, "generations": box_generations(3), "stop": "stalled",
            "verdict": "confirmed"}
    done = record(full)
    assert check.completes(done) and done["ended"] == "converged" and done["converged_by"] == "check"
    assert gainsets.search_ending(done) == "converged"
    assert not check.completes(record({**full, "generations": 60}))  # before the horizon, not re-found
    assert not check.completes(record({**full, "best": 0.9, "verdict": "beaten"}))
    apart = record(full)
    apart["restarts"][1]["best"] = 1.2  # no two restarts agree
    assert not check.completes(apart)
    # Each check of a search runs from its own stream: the count of checks before it.
    assert check.check_index({"restarts": []}) == 0
    assert check.check_index({"check": full, "earlier_checks": [full]}) == 2
    assert check.check_index({"continued": {"earlier_checks": [full]}, "check": full}) == 3


def test_an_unconverged_search_its_check_confirms_continues_from_its_own_best(tmp_path, capsys):
    # A search that ran out of restarts, and a check that did not beat it: with --continue the
    # search goes on from its own best (not the check's point), the check one of its restarts.
    # Its recorded best made better by hand (x0.5) so that the check confirms it.
    from ipmj.tuning import check

    gains_file, data, record = _small_search(tmp_path, 120)
    shipped = len(record["restarts"])
    record.update(cost=record["cost"] * 0.5, ended="not converged", converged=False)
    gains_file.write_text(json.dumps(data))
    assert check.main([str(gains_file), "--searches", "pid/hanging/velocity", "--continue", "--cap", "60"]) == 0
    record = json.loads(gains_file.read_text())["search"]["pid"]["hanging"]["velocity"]
    assert record["continued"]["check_best"] >= 0.99 * record["continued"]["from_cost"]  # it confirmed
    assert [r["kind"] for r in record["restarts"]][shipped] == "box" and len(record["restarts"]) > shipped + 1
    assert "continued from" in capsys.readouterr().out


def test_a_search_whose_own_box_restart_confirmed_it_continues_without_a_check(tmp_path, capsys):
    # Its restarts agree and one of its own box restarts reached its best, but its budget ran out
    # before its history stalled: --continue goes on from its own best with no check, its
    # restarts kept as they were (here a small search's restarts relabelled by hand so that
    # the record is such a search's).
    from ipmj.tuning import check
    from ipmj.tuning.continuation import own_box_confirms

    gains_file, data, record = _small_search(tmp_path, 120)
    best = record["cost"]
    record["restarts"] = [{**record["restarts"][0], "kind": "box", "best": best, "stalled": True},
                          {**record["restarts"][0], "kind": "local", "best": best * 1.005, "stalled": True}]
    record.update(ended="not converged", converged=False)
    assert own_box_confirms(record, 3)
    assert not own_box_confirms({**record, "ended": "converged"}, 3)
    apart = [dict(r) for r in record["restarts"]]
    apart[1]["best"] = best * 1.2  # no two restarts agree: a check is still needed
    assert not own_box_confirms({**record, "restarts": apart}, 3)
    gains_file.write_text(json.dumps(data))
    assert check.main([str(gains_file), "--searches", "pid/hanging/velocity", "--continue"]) == 0
    record = json.loads(gains_file.read_text())["search"]["pid"]["hanging"]["velocity"]
    assert "check" not in record and record["continued"]["budget_only"] is True
    assert record["continued"]["check_best"] is None and record["continued"]["from_cost"] == best
    assert [r["kind"] for r in record["restarts"][:2]] == ["box", "local"] and len(record["restarts"]) > 2
    assert record["cost"] <= best
    from ipmj.tuning.check_table import how_decided

    assert how_decided(record).startswith(f"its own box restart confirmed {best:.4g} before its budget ran out")
    out = capsys.readouterr().out
    assert "continued from" in out and "(its own box restart)" in out

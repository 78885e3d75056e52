"""`ipmj tune`: CMA-ES with restarts, the convergence rule, the robust cost under the actuator
limit, the gains file and its search record (issue 14, item 2); where it writes (issue 11)."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import ipmj
from ipmj import log
from ipmj.cli import main
from ipmj.experiments.convergence import plot_all_convergence, plot_convergence
from ipmj.gains.sets import SWINGUP_TUNED, TUNED_GAINS_ENV, TUNED_GAINS_FILE, GainSet
from ipmj.plant.parameters import ACTUATOR_LIMIT
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.problem.tasks import TASKS
from ipmj.tuning import (
    TUNED_FAMILIES, INFEASIBLE, NOISE_SEEDS, agreeing, default_evaluations, has_converged, merge, order, problem, run_cost, search,
    locally_converged, restart_kind, box_generations, full_test,
    stalled, tune_one, tuning_runs,
)
from ipmj.tuning.cost import evaluate_batch, horizon_for
from ipmj.tuning.driver import problem_key
from ipmj.tuning.problems import UNIT

#: A tiny tune: a one-loop PID, 0.25 s runs (the landscape is still a closed loop's).
TINY = dict(horizon=0.25, seed=3)


# --- the convergence rule, on synthetic histories ---

def _best_so_far(values):
    return list(np.minimum.accumulate(np.asarray(values, dtype=float)))


def test_a_history_still_improving_has_not_stalled():
    improving = _best_so_far(1.0 + np.exp(-np.arange(200) / 40.0))  # 1.0 + a decaying excess
    assert not stalled(improving)
    assert stalled(_best_so_far([5.0] * 50 + [2.0] * 150))  # flat over the last 30%: stalled
    # The edge: the last 30% of 100 evaluations (30) improved the best by 0.2%, then by 0.05%.
    assert not stalled([2.0] * 70 + [1.996] * 30)
    assert stalled([2.0] * 70 + [1.999] * 30)
    assert not stalled([1.0])  # one evaluation says nothing


def test_a_stalled_restart_must_agree_with_the_best_within_one_percent():
    rec = lambda best, st=True: {"best": best, "stalled": st}  # noqa: E731
    assert agreeing([rec(1.000), rec(1.009)])
    assert not agreeing([rec(1.000), rec(1.02)])  # disagreeing restarts
    # The best cut off at a cap: the search's own best-so-far decides (has_converged).
    assert agreeing([rec(1.000, st=False), rec(1.005)])
    assert not agreeing([rec(1.000), rec(1.005, st=False)])  # the other was cut off
    assert not agreeing([rec(1.000, st=False), rec(1.005, st=False)])
    assert agreeing([rec(1.3), rec(1.000), rec(1.004)])  # the best and one other
    assert not agreeing([rec(1.000), rec(1.3), rec(1.3)])  # two agree, but not with the best
    assert not agreeing([rec(1.0)])


def test_a_search_converges_only_when_its_own_best_has_stalled_too():
    rec = lambda best: {"best": best, "stalled": True}  # noqa: E731
    agree = [rec(1.000), rec(1.005)]
    # The local clauses (the box restart is the next test's).
    assert locally_converged(agree, [2.0] * 60 + [1.0] * 40)  # flat over the search's last 30%
    # Two restarts agree, but the search's best still fell 0.5% in its last 30%: go on.
    assert not locally_converged(agree, [2.0] * 60 + [1.005] * 20 + [1.0] * 20)
    assert not locally_converged([rec(1.0), rec(1.05)], [1.0] * 100)  # stalled, but disagreeing
    assert not has_converged(agree + [rec(1.005)], [1.0] * 100, dimension=4)  # no box restart yet


def test_local_agreement_converges_only_after_a_box_restart_did_not_beat_the_best():
    # Issue 32: restarts started near the best re-find a plateau and agree with it. The best
    # must survive a restart from a uniform point of the box (kind "box"), run for CMA-ES's own
    # stagnation horizon (200 generations for 4 parameters).
    assert box_generations(4) == 200 and box_generations(10) == 416 and box_generations(15) == 584
    rec = lambda best, kind, gens=200: {"best": best, "stalled": True, "kind": kind,  # noqa: E731
                                        "generations": gens, "stop": "stalled"}
    flat = [2.0] * 60 + [1.0] * 40
    conv = lambda rs: has_converged(rs, flat, dimension=4)  # noqa: E731
    local = [rec(1.000, "initial"), rec(1.005, "local")]
    assert locally_converged(local, flat) and not conv(local)
    assert conv(local + [rec(1.3, "box")])  # the box restart stalled higher: the best stands
    assert conv(local + [rec(0.995, "box")])  # it found the best itself, within 1%
    assert not conv(local + [rec(0.5, "box")])  # it beat the best: no agreement with it
    # A box restart that stalled higher before its horizon is no test (tunes 1 and 5's hybrid
    # hanging position); one that stopped there by CMA-ES's own stop is, and one that re-found
    # the best is, however soon.
    assert not conv(local + [rec(1.3, "box", gens=199)])
    assert conv(local + [{**rec(1.3, "box", gens=120), "stop": "cma: tolx"}])
    assert conv(local + [rec(0.999, "box", gens=60)])
    assert full_test(rec(1.3, "box", gens=416), 10) and not full_test(rec(1.3, "box", gens=415), 10)
    # A box restart before the search came within 1% of its best confirms nothing; one after
    # which the best improved by less than 1% does.
    assert not conv([rec(1.3, "initial"), rec(1.4, "box"), rec(1.0, "local"), rec(1.004, "local")])
    assert conv([rec(1.0, "initial"), rec(1.2, "box"), rec(0.995, "local"), rec(0.999, "local")])
    assert conv([rec(1.3, "initial"), rec(0.6, "box"), rec(0.598, "local")])  # the box found it
    # Older records say how they started in "start".
    assert [restart_kind({"start": s}) for s in ("initial guess", "best so far + N(0, 0.05^2) per coordinate",
                                                  "uniform over the box")] == ["initial", "local", "box"]


def test_search_converges_on_a_smooth_cost_and_stops():
    calls = []

    def cost(points):
        calls.append(len(points))
        return [1.0 + float(np.sum((p - 3.0) ** 2)) for p in points]

    res = search(cost, np.full(3, 7.0), np.random.default_rng(1), evaluations=4000)
    # The initial restart, a local one that agrees, then a box restart that does not beat them
    # (it runs past the others' 60 generations, to CMA-ES's own stop on the flat optimum).
    assert res["converged"] and len(res["restarts"]) == 3 and all(r["stalled"] for r in res["restarts"][:2])
    assert res["restarts"][2]["generations"] > 60 and res["restarts"][2]["min_generations"] == 174
    assert [r["kind"] for r in res["restarts"]] == ["initial", "local", "box"]
    assert res["restarts"][2]["start"] == "uniform over the box" and res["restarts"][2]["sigma0"] == 2.0
    assert res["best"] == pytest.approx(1.0, abs=1e-3) and np.allclose(res["x"], 3.0, atol=0.05)
    assert res["evaluations"] == sum(calls) == sum(r["evaluations"] for r in res["restarts"]) < 4000
    assert res["restarts"][0]["start"] == "initial guess" and res["restarts"][1]["start"] != "initial guess"
    # The recorded history is the best so far at the evaluations where it improved.
    hist = res["history"]
    assert hist[-1] == [res["evaluations"], res["best"]]
    assert all(b[1] < a[1] for a, b in zip(hist, hist[1:-1]))


def test_restarts_that_disagree_run_to_the_cap_and_say_so():
    offset = [0.0]

    def cost(points):  # each restart finds a minimum 10% above the one before
        return [1.0 + offset[0] + float(np.sum((p - 3.0) ** 2)) for p in points]

    def progress(msg):
        offset[0] += 0.1

    res = search(cost, np.full(2, 5.0), np.random.default_rng(0), evaluations=100000, restarts=3, progress=progress)
    assert not res["converged"] and len(res["restarts"]) == 3
    assert all(r["stalled"] for r in res["restarts"])
    assert [round(r["best"], 2) for r in res["restarts"]] == [1.0, 1.1, 1.2]
    capped = search(cost, np.full(2, 5.0), np.random.default_rng(0), evaluations=60)
    assert not capped["converged"] and capped["evaluations"] <= 60
    assert capped["restarts"][0]["stop"] == "cap" and not capped["restarts"][0]["stalled"]


#: The shipped search that did not converge by the rule, at the default caps nor at 20000
#: evaluations: its best is an isolated spike (ipmj.tuning.neighbourhood), and it ships as the
#: best found, marked so (issue 32). MRAC's upright position search converged at larger caps.
SPIKES = ["fuzzy/upright/position"]


def test_every_shipped_search_converged_within_its_box():
    # Done-when 2 of issues 14 and 21 (and 1 of issue 34: the MPC), on the file ipmj ships: every
    # family, configuration and task (six searches each: the paper's five families, ipmj's MPC and
    # its trajectory tracker) and the swing-up's energy controller (issue 47:
    # upright, its one task), every search converged (no box restart of
    # ipmj.tuning.check beat it) but those SPIKES names, which ended at an isolated spike, and every
    # adaptive gain set's reference model settles within half its search's horizon (the box
    # of ipmj.tuning.problems: a model still moving after the runs let the loop drift unseen).
    data = json.loads((Path(ipmj.__file__).with_name(TUNED_GAINS_FILE)).read_text())
    records = [(f, c, t, rec) for f, per_c in data["search"].items() for c, per_t in per_c.items()
               for t, rec in per_t.items()]
    paper_tasks = [(f, c, t) for f in TUNED_FAMILIES for c in ("upright", "hanging") for t in TASKS]
    swingup = [(f, "upright", "swingup") for f in SWINGUP_TUNED]
    assert sorted((f, c, t) for f, c, t, _ in records) == sorted(paper_tasks + swingup)
    assert len(records) == 6 * len(TUNED_FAMILIES) + len(SWINGUP_TUNED)
    from ipmj.gains.sets import search_ending

    assert {f"{f}/{c}/{t}": search_ending(rec) for f, c, t, rec in records if search_ending(rec) != "converged"} \
        == {name: "spike" for name in SPIKES}
    for f, c, t, rec in records:
        if search_ending(rec) == "spike":  # the neighbourhood's figures, by the rule's numbers
            spike = rec["spike"]
            assert (spike["step"], spike["lines"], spike["within"], len(spike["ratios"])) == (0.002, 6, 0, 12)
            assert min(spike["ratios"]) > 1.01
    for f, c, t, rec in records:
        if f not in ("mrac", "hybrid"):
            continue
        for ch in data["gains"][f][c][t]["channels"].values():
            model = ch.get("adaptive", ch)
            settling = _value({"m": model}, ("m", "reference_settling_time"))
            assert settling <= rec["horizon_s"] / 2 + 1e-9, (f, c, t, settling)


#: Relative tolerance of a shipped number recomputed here (ipmj/tuned_gains.json was written on
#: another machine: numpy's and OpenBLAS's kernels, CMA-ES's eigendecomposition among them,
#: round differently on another CPU, in the last digits; on one machine the rerun is bit for bit).
SHIPPED_RTOL = 1e-9


def assert_close(got, shipped, rtol: float = SHIPPED_RTOL, where: str = ""):
    """``got`` equals ``shipped`` (nested dicts and lists of JSON values): floats to ``rtol``
    relative, everything else (names, counts, flags) exactly."""
    if isinstance(shipped, dict):
        assert isinstance(got, dict) and set(got) == set(shipped), where
        for k in shipped:
            assert_close(got[k], shipped[k], rtol, f"{where}/{k}")
    elif isinstance(shipped, list):
        assert isinstance(got, list) and len(got) == len(shipped), where
        for i, (a, b) in enumerate(zip(got, shipped)):
            assert_close(a, b, rtol, f"{where}[{i}]")
    elif isinstance(shipped, float):
        assert isinstance(got, float) and math.isclose(got, shipped, rel_tol=rtol, abs_tol=0.0), (where, got, shipped)
    else:
        assert got == shipped, (where, got, shipped)


def test_a_shipped_search_reruns_to_the_same_gains(monkeypatch):
    # The shipped file is data regenerated by a command: one of its searches (PID's hanging
    # velocity loop, 840 evaluations) rerun as ``ipmj tune`` runs it gives the same record.
    # The promise across machines: the same discrete outcomes exactly (evaluations, restarts,
    # their stops) and the numbers (gains, cost, every restart's best) to a relative
    # SHIPPED_RTOL. The discrete outcomes cannot flip with last-digit differences here, and the
    # test checks why: every decision the search took on the rerun had a margin far wider than
    # the differences between CPUs (5e-15 relative in the gains on the slower CPU of issue 21,
    # where evaluations and restarts were the same): CMA-ES ranks each generation, and no two
    # different costs were closer than 1e-11 relative; each stall test's improvement was at
    # least 1e-7 relative away from its 0.1% threshold, every restart's best 1e-7 away from the
    # agreement's 1% bound. Those margins are the shipped restarts' (the promise's). The box
    # restart the rule adds after them is not rerun here (below).
    import importlib

    driver = importlib.import_module("ipmj.tuning.driver")  # the modules: ipmj.tuning exports functions
    search_module = importlib.import_module("ipmj.tuning.search")  # of the same names

    margins = {"rank": [], "stall": []}
    real_stalled, real_population_cost = search_module.stalled, driver.population_cost
    data = json.loads((Path(ipmj.__file__).with_name(TUNED_GAINS_FILE)).read_text())
    shipped = data["search"]["pid"]["hanging"]["velocity"]
    seen = [0]  # evaluations so far

    def watched_stalled(history, **kw):
        n = len(history)
        m = math.ceil(search_module.STALL_WINDOW * n)
        if n >= 2 and m < n and n <= shipped["evaluations"]:
            before, end = float(history[n - m - 1]), float(history[-1])
            margins["stall"].append(abs((before - end) - search_module.STALL_TOLERANCE * abs(before)) / abs(before))
        return real_stalled(history, **kw)

    def watched_population_cost(*args):
        cost = real_population_cost(*args)

        def ranked(points):
            fs = cost(points)
            seen[0] += len(fs)
            if seen[0] <= shipped["evaluations"]:  # a generation of the shipped restarts
                distinct = sorted(set(fs))
                margins["rank"] += [(b - a) / abs(b) for a, b in zip(distinct, distinct[1:])]
            return fs

        return ranked

    monkeypatch.setattr(search_module, "stalled", watched_stalled)
    monkeypatch.setattr(driver, "population_cost", watched_population_cost)
    # The budget ends where the shipped restarts ended: the rerun is the shipped search itself,
    # not the box restart issue 32's rule adds after it (tests/test_search_endings.py runs one:
    # its cost here would double this test's).
    res = tune_one("pid", "hanging", "velocity", restarts=shipped["max_restarts"],
                   evaluations=shipped["evaluations"], seed=data["cost"]["seed"], jobs=1)
    n = len(shipped["restarts"])
    assert res["evaluations"] == shipped["evaluations"]
    assert [(r["evaluations"], r["generations"], r["stop"], r["stalled"]) for r in res["restarts"][:n]] == \
        [(r["evaluations"], r["generations"], r["stop"], r["stalled"]) for r in shipped["restarts"]]
    shipped_gains = data["gains"]["pid"]["hanging"]["velocity"]
    for key in ("kp", "ki", "kd"):
        got, want = res["gains"]["channels"]["velocity"][key], shipped_gains["channels"]["velocity"][key]
        assert math.isclose(got, want, rel_tol=1e-6, abs_tol=1e-9), (key, got, want)
    assert math.isclose(res["cost"], min(r["best"] for r in shipped["restarts"]), rel_tol=SHIPPED_RTOL)
    assert_close([r["best"] for r in res["restarts"][:n]], [r["best"] for r in shipped["restarts"]], where="bests")
    assert margins["rank"] and margins["stall"]
    assert min(margins["rank"]) > 1e-11 and min(margins["stall"]) > 1e-7, (min(margins["rank"]), min(margins["stall"]))
    best = min(r["best"] for r in res["restarts"][:n])
    assert all(abs(abs(r["best"] - best) - search_module.AGREEMENT * best) > 1e-7 * best for r in res["restarts"][:n])


def test_the_shipped_number_comparison_is_relative_and_exact_elsewhere():
    assert_close({"k": [1.0, "a", 3]}, {"k": [1.0 + 1e-12, "a", 3]})
    for got, shipped in (({"k": [1.0001]}, {"k": [1.0]}), ({"k": [1.0, "b"]}, {"k": [1.0, "a"]}),
                         ({"k": [1.0]}, {"k": [1.0, 2.0]}), ({"j": 1.0}, {"k": 1.0})):
        with pytest.raises(AssertionError):
            assert_close(got, shipped)


def test_the_cap_grows_with_the_dimension_squared_beyond_six_parameters():
    # 500 generations of CMA-ES's default population up to six parameters (LQR's 4, PID's 3
    # or 6), then as the dimension squared (CMA-ES's covariance learning): the hybrid's 10 and
    # 15 get (10/6)^2 and (15/6)^2 times, room for the 24504 evaluations its upright velocity
    # search took to converge.
    assert [default_evaluations(n) for n in (3, 4, 6)] == [7 * 500, 8 * 500, 9 * 500]
    assert default_evaluations(10) == int(10 * 500 * 100 / 36) == 13888
    assert default_evaluations(15) == 12 * 500 * 225 // 36 == 37500 > 24504


# --- the problems: every free parameter, in a box ---

@pytest.mark.parametrize("family,configuration,task,n", [
    ("pid", "hanging", "position", 3), ("pid", "upright", "balance", 6), ("lqr", "upright", "velocity", 4),
    ("fuzzy", "hanging", "velocity", 4), ("mrac", "hanging", "position", 9), ("mrac", "upright", "balance", 13),
    ("hybrid", "hanging", "position", 10), ("hybrid", "upright", "balance", 15)])
def test_every_free_parameter_is_searched(family, configuration, task, n):
    prob = problem(family, configuration, task)
    assert prob.dimension == n
    names = prob.names
    if family in ("mrac", "hybrid"):
        assert {"channels.position." + ("adaptive." if family == "hybrid" else "") + k
                for k in ("gamma_p", "gamma_i", "gamma_d", "gamma_feedback", "reference_damping",
                          "reference_settling_time")} <= set(names)
    low, high = prob.gains(np.zeros(n)), prob.gains(np.full(n, UNIT))
    for p in prob.parameters:  # the box's corners are the bounds
        assert _value(low, p.path) == pytest.approx(p.lower) and _value(high, p.path) == pytest.approx(p.upper)
    g = GainSet.from_dict(prob.gains(prob.initial()))  # a valid gain set at the initial guess
    if family == "hybrid":
        for ch in g.channels.values():  # eq. (20): one set of PID gains, input scales tied
            assert (ch.adaptive.kp, ch.adaptive.ki, ch.adaptive.kd) == (ch.fuzzy.kp, ch.fuzzy.ki, ch.fuzzy.kd)
            assert ch.fuzzy.pi_scale == ch.fuzzy.de_scale == 1.0 / ch.fuzzy.output_scale


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def _value(gains, path):
    """The value of a search coordinate in gain data: the reference model's settling time from
    the closed form of its slowest pole (the data hold its natural frequency)."""
    if path[-1] == "reference_settling_time":
        model = _get(gains, path[:-1])
        z, w = model["reference_damping"], model["reference_frequency"]
        return 4.0 / (w * (z if z <= 1 else z - math.sqrt(z * z - 1)))
    return _get(gains, path)


@pytest.mark.parametrize("configuration,task", [("upright", "position"), ("hanging", "velocity"),
                                                ("upright", "balance")])
@pytest.mark.parametrize("family", ("mrac", "hybrid"))
def test_the_reference_model_settles_within_half_the_tuning_horizon(family, configuration, task):
    # Everywhere in the box: its slowest pole, from the model's own poles (np.roots), decays
    # to 2% (4 time constants) by mid-run, in every channel alike (one G_m per controller).
    horizon = horizon_for(task, configuration)
    prob = problem(family, configuration, task)
    rng = np.random.default_rng(3)
    corners = [np.zeros(prob.dimension), np.full(prob.dimension, UNIT)]
    for u in corners + [rng.uniform(0, UNIT, prob.dimension) for _ in range(50)]:
        models = {(ch.get("adaptive", ch)["reference_damping"], ch.get("adaptive", ch)["reference_frequency"])
                  for ch in prob.gains(u)["channels"].values()}
        assert len(models) == 1
        (z, w), = models
        slowest = max(np.roots([1.0, 2 * z * w, w * w]).real)
        assert 0.1 - 1e-9 <= 4.0 / -slowest <= horizon / 2 + 1e-9
    # The initial guess's model maps to a point and back to the same model (to 1e-12).
    g = prob.gains(prob.initial())
    again = prob.gains(prob.point(g))
    for ch, again_ch in zip(g["channels"].values(), again["channels"].values()):
        a, b = ch.get("adaptive", ch), again_ch.get("adaptive", again_ch)
        assert b["reference_frequency"] == pytest.approx(a["reference_frequency"], rel=1e-12)


# --- the cost: the paper's conditions, under the actuator limit ---

def test_every_tuning_run_has_the_actuator_limit_and_the_task_conditions():
    runs = tuning_runs("pid", "upright", "balance")
    assert [s.condition for s, _ in runs] == ["nominal"] + ["disturbance"] * len(NOISE_SEEDS) + \
        ["mass_length_variation"]
    assert [s.seed for s, _ in runs if s.condition == "disturbance"] == list(NOISE_SEEDS)
    assert math.fsum(w for _, w in runs) == pytest.approx(1.0)
    assert {s.force_limit for s, _ in runs} == {ACTUATOR_LIMIT}
    assert [s.condition for s, _ in tuning_runs("lqr", "hanging", "velocity")][-1] == "mass_variation"
    # Gains that command far more than 20 N: the plant applies at most the limit.
    prob = problem("pid", "hanging", "position")
    gains = prob.gains(np.full(prob.dimension, UNIT))
    s = tuning_runs("pid", "hanging", "position", horizon=0.5)[0][0]
    (cost, info), = evaluate_batch([(s, gains)])
    assert info["peak_force"] == pytest.approx(ACTUATOR_LIMIT)
    free = run_scenario(Scenario("pid", "position", configuration="hanging", duration=0.5, force_limit=math.inf),
                        gains=gains)
    assert np.abs(free.force_applied).max() > 10 * ACTUATOR_LIMIT


def test_a_fall_is_infeasible_and_lasting_longer_ranks_better():
    prob = problem("pid", "upright", "balance")
    costs = []
    for kp in (1.0, 12.0):  # both far below (M+m) g = 13.7 N/rad: the pendulum falls, the second later
        gains = prob.gains(prob.initial())
        gains["channels"]["angle"]["kp"] = kp
        run = run_scenario(Scenario(controller="pid", task="balance", configuration="upright", duration=5.0),
                           gains=gains)
        assert run.status == "fell"
        cost, info = run_cost(run, "balance")
        assert cost > INFEASIBLE and info["status"] == "fell"
        costs.append((run.end_time, cost))
    (t1, c1), (t2, c2) = costs
    assert (t2 > t1) == (c2 < c1)


def test_upright_position_and_balance_are_different_searches_now():
    # VI.A's conditions (cart mass +20%) and VI.B's (length +5%, mass +15%), and the angle in
    # the balance cost: no two tasks share a search.
    assert problem_key("lqr", "upright", "position") != problem_key("lqr", "upright", "balance")
    assert order(["pid", "hybrid", "mrac", "lqr"], ["upright", "hanging"], ["position", "velocity", "balance"])[:9] \
        == [(f, c, t) for f in ("pid", "hybrid", "lqr") for c, t in
            (("upright", "balance"), ("hanging", "position"), ("hanging", "velocity"))]


# --- a small tune, end to end ---

def test_a_small_tune_converges():
    a = tune_one("pid", "hanging", "velocity", evaluations=3000, **TINY)
    assert a["converged"] and len(a["restarts"]) >= 2 and a["evaluations"] < 3000
    assert a["cost"] <= a["initial_cost"] and a["runs"] == a["evaluations"] * (2 + len(NOISE_SEEDS))
    bests = sorted(r["best"] for r in a["restarts"] if r["stalled"])
    assert bests[1] - bests[0] <= 0.01 * bests[0] and a["cost"] == bests[0]
    for r in a["restarts"]:
        assert r["stalled"] == stalled([p for p in _expand(r["history"])])


def test_the_tunes_workers_run_one_blas_thread_each(monkeypatch):
    # Without it SciPy's OpenBLAS made the reference model's expm 30 times slower in a worker.
    from ipmj.tuning import Evaluations

    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    with Evaluations(jobs=2) as ev:
        assert ev.map(os.getenv, ["OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"]) == ["1", "1"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ and "OMP_NUM_THREADS" not in os.environ


def test_the_same_seed_gives_the_same_search_in_one_process_or_two():
    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_s", "workers")}  # noqa: E731
    a = tune_one("pid", "hanging", "position", evaluations=30, **TINY)
    b = tune_one("pid", "hanging", "position", evaluations=30, jobs=2, **TINY)
    assert strip(a) == strip(b) and b["workers"] == 2
    c = tune_one("pid", "hanging", "position", evaluations=30, horizon=TINY["horizon"], seed=4)
    assert c["restarts"][0]["seed"] != a["restarts"][0]["seed"] and c["gains"] != a["gains"]


def _expand(history):
    """A decimated best-so-far history back to one value per evaluation (it is a step function)."""
    out = []
    for (e, v), nxt in zip(history, history[1:] + [None]):
        out += [v] * ((nxt[0] if nxt else e + 1) - e)
    return out


def test_tune_writes_a_file_with_the_search_records_and_gains_that_run(tmp_path):
    out = tmp_path / "gains.json"
    assert main(["tune", "--controllers", "pid", "mrac", "--configurations", "hanging", "--tasks", "position",
                 "--budget", "30", "--restarts", "2", "--horizon", "0.25", "--jobs", "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["cost"]["actuator_limit_N"] == ACTUATOR_LIMIT and data["cost"]["horizon_s"] == 0.25
    assert data["command"].startswith("ipmj tune --controllers pid mrac")
    for family, n in (("pid", 3), ("mrac", 9)):
        record = data["search"][family]["hanging"]["position"]
        assert record["converged"] is False and record["evaluations"] <= 30 and record["dimension"] == n
        assert record["budget_evaluations"] == 30 and record["max_restarts"] == 2 and record["workers"] == 1
        assert record["history"][-1][0] == record["evaluations"] and record["cost"] <= record["initial_cost"]
        assert len(record["parameters"]) == n and set(record["at_bounds"]) <= set(record["parameters"])
        assert set(record["indices"]) == {"nominal", "mass_variation"} | {f"disturbance/seed {s}" for s in NOISE_SEEDS}
        gains = data["gains"][family]["hanging"]["position"]
        assert GainSet.from_dict(gains).as_dict() == gains
    plot_convergence(data["search"]["pid"]["hanging"]["position"], tmp_path / "one.png")
    plot_all_convergence(data, tmp_path / "all.png")
    assert (tmp_path / "one.png").read_bytes()[:4] == (tmp_path / "all.png").read_bytes()[:4] == b"\x89PNG"


def test_the_shipped_convergence_figure_was_drawn_from_the_shipped_gains_by_this_code():
    # It is copied into every reproduction only under its key; a stale one would be drawn anew
    # each time, silently slower: this says how to draw it again.
    from ipmj.experiments import convergence

    shipped = Path(ipmj.__file__).parent / convergence.SHIPPED_FIGURE
    text = (Path(ipmj.__file__).parent / TUNED_GAINS_FILE).read_text()
    assert convergence.recorded_key(shipped) == convergence.figure_key(text), \
        "ipmj/tuned_gains_convergence.png is stale: run `python -m ipmj.experiments.convergence`"


def test_the_tuned_figure_is_the_shipped_one_copied_or_drawn_under_its_own_key(tmp_path, monkeypatch):
    from ipmj.gains import sets as gainsets
    from ipmj.experiments import convergence

    shipped = Path(ipmj.__file__).parent / convergence.SHIPPED_FIGURE
    assert convergence.tuned_figure(tmp_path / "a" / "shipped.png") == str(tmp_path / "a" / "shipped.png")
    assert (tmp_path / "a" / "shipped.png").read_bytes() == shipped.read_bytes()
    # another gains file (two of the shipped searches): drawn, under that file's key
    data = json.loads(gainsets.tuned_gains_text())
    data["search"] = {"pid": {"hanging": dict(data["search"]["pid"]["hanging"])}}
    text = json.dumps(data)
    (tmp_path / "mine.json").write_text(text)
    monkeypatch.setenv(TUNED_GAINS_ENV, str(tmp_path / "mine.json"))
    drawn = Path(convergence.tuned_figure(tmp_path / "mine.png"))
    assert drawn.read_bytes() != shipped.read_bytes()
    assert convergence.recorded_key(drawn) == convergence.figure_key(text) != convergence.recorded_key(shipped)
    # a damaged key chunk, or no PNG, reads as no key (drawn again, never trusted)
    blob = bytearray(drawn.read_bytes())
    at = blob.index(convergence.KEY_FIELD.encode()) + len(convergence.KEY_FIELD) + 3
    blob[at] ^= 1
    (tmp_path / "damaged.png").write_bytes(bytes(blob))
    assert convergence.recorded_key(tmp_path / "damaged.png") is None
    (tmp_path / "text.png").write_text("not a PNG")
    assert convergence.recorded_key(tmp_path / "text.png") is convergence.recorded_key(tmp_path / "none") is None
    data.pop("search")
    (tmp_path / "mine.json").write_text(json.dumps(data))
    gainsets._tuned_text.cache_clear()
    assert convergence.tuned_figure(tmp_path / "never.png") is None and not (tmp_path / "never.png").exists()


def test_tune_refuses_a_tiny_budget(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["tune", "--budget", "1", "--out", str(tmp_path / "never-written.json")])
    assert exit_.value.code == 2
    assert "argument --budget: must be an integer from 2 evaluations" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# --- where `ipmj tune` writes (issue 11): never into the package, never over a file unasked ---

ONE = ["--controllers", "lqr", "--configurations", "upright", "--tasks", "position", "--budget", "8",
       "--restarts", "2", "--horizon", "0.2", "--jobs", "1"]


def _shipped_bytes() -> bytes:
    return (Path(ipmj.__file__).with_name(TUNED_GAINS_FILE)).read_bytes()


def test_tune_writes_to_the_working_folder_and_replaces_a_file_only_with_force(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    shipped = _shipped_bytes()
    assert main(["tune", *ONE]) == 0
    written = (tmp_path / "tuned_gains.json").read_bytes()
    assert set(json.loads(written)["gains"]) == {"lqr"} and _shipped_bytes() == shipped
    capsys.readouterr()
    assert main(["tune", *ONE]) == 2
    err = capsys.readouterr().err
    assert err == "ipmj tune: error: tuned_gains.json exists; pass --force to replace it or --merge to update only " \
                  "the tuned combinations in it\n"
    assert (tmp_path / "tuned_gains.json").read_bytes() == written
    assert main(["tune", *ONE, "--force"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tuned_gains.json"]  # nothing partial beside it
    with pytest.raises(SystemExit) as exit_:
        main(["tune", *ONE, "--force", "--merge"])
    assert exit_.value.code == 2


def test_a_partial_tune_merged_into_a_file_keeps_every_other_entry(tmp_path):
    copy = tmp_path / "copy.json"
    copy.write_bytes(_shipped_bytes())
    before = json.loads(copy.read_text())
    argv = ["tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "position", "--budget", "7",
            "--restarts", "2", "--horizon", "0.2", "--jobs", "1", "--out", str(copy), "--merge"]
    assert main(argv) == 0
    after = json.loads(copy.read_text())
    tuned = ("pid", "hanging", "position")
    for f, per_conf in before["gains"].items():
        for c, per_task in per_conf.items():
            for t, gains in per_task.items():
                if (f, c, t) != tuned:
                    assert after["gains"][f][c][t] == gains and after["search"][f][c][t] == before["search"][f][c][t]
    record = after["search"]["pid"]["hanging"]["position"]
    assert record["budget_evaluations"] == 7 and record["evaluations"] <= 7
    assert {k: after[k] for k in ("description", "cost", "command")} == {k: before[k] for k in ("description", "cost", "command")}
    assert len(after["merges"]) == len(before.get("merges", [])) + 1
    merged = after["merges"][-1]
    assert {k: merged[k] for k in ("command", "combinations", "workers")} == \
        {"command": "ipmj " + " ".join(argv), "combinations": ["pid/hanging/position"], "workers": 1}
    assert merged["wall_s"] > 0 and merged["cpu_s"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.json"]


def test_merge_refuses_a_file_that_is_not_tuned_gains(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["tune", *ONE, "--out", str(bad), "--merge"]) == 2
    assert "cannot merge into" in capsys.readouterr().err and bad.read_text() == "[1, 2]"


def test_run_uses_the_tuned_gains_file_it_is_given(tmp_path, capsys):
    data = json.loads(_shipped_bytes())
    data["gains"]["pid"]["hanging"]["position"]["channels"]["position"]["kp"] = 12.5
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps(data))
    out = tmp_path / "runs"
    run = ["run", "--controller", "pid", "--task", "position", "--configuration", "hanging", "--duration", "0.2",
           "--out", str(out)]
    assert main([*run, "--tuned-gains", str(mine)]) == 0
    (logged,) = out.glob("*.mcap")
    assert log.read(logged).metadata["gains"] == data["gains"]["pid"]["hanging"]["position"]
    assert TUNED_GAINS_ENV not in os.environ  # the choice ends with the command
    del data["gains"]["pid"]["hanging"]
    other = tmp_path / "other.json"  # another name: a file is read once per process
    other.write_text(json.dumps(data))
    capsys.readouterr()
    assert main([*run, "--tuned-gains", str(other)]) == 2
    assert capsys.readouterr().err == (f"ipmj run: error: no tuned gains for pid / hanging / position in {other}; "
                                       "run `ipmj tune`\n")


def test_merge_replaces_only_what_was_tuned():
    old = {"description": "d", "cost": {"budget_runs": 120}, "command": "c",
           "gains": {"pid": {"hanging": {"position": {"a": 1}, "velocity": {"b": 2}}}},
           "search": {"pid": {"hanging": {"position": {"cost": 1.0}, "velocity": {"cost": 2.0}}}}}
    new = {"description": "n", "cost": {"budget_runs": 4}, "command": "x",
           "gains": {"pid": {"hanging": {"position": {"a": 9}}}, "lqr": {"upright": {"balance": {"K": [1]}}}},
           "search": {"pid": {"hanging": {"position": {"cost": 0.5}}}, "lqr": {"upright": {"balance": {"cost": 3.0}}}}}
    merged = merge(old, new, command="ipmj tune --merge")
    assert merged["gains"] == {"pid": {"hanging": {"position": {"a": 9}, "velocity": {"b": 2}}},
                               "lqr": {"upright": {"balance": {"K": [1]}}}}
    assert merged["search"]["pid"]["hanging"] == {"position": {"cost": 0.5}, "velocity": {"cost": 2.0}}
    assert (merged["description"], merged["cost"], merged["command"]) == ("d", {"budget_runs": 120}, "c")
    assert merged["merges"] == [{"command": "ipmj tune --merge",
                                 "combinations": ["pid/hanging/position", "lqr/upright/balance"]}]
    assert old["gains"]["pid"]["hanging"]["position"] == {"a": 1}  # the input is not changed


def test_the_neighbourhood_of_a_shipped_optimum_recomputes_its_cost_and_refuses_bad_steps(capsys):
    # The cost at the shipped gains is the shipped cost (to SHIPPED_RTOL: another machine's
    # numbers); each step has two neighbours a line, their ratios to the best as computed.
    from ipmj.gains import sets as gainsets
    from ipmj.tuning import neighbourhood as nb

    data = gainsets.tuned_gains()
    shipped = data["search"]["pid"]["hanging"]["velocity"]
    res = nb.neighbourhood("pid", "hanging", "velocity", data["gains"]["pid"]["hanging"]["velocity"],
                           steps=(0.002, 0.05), lines=1)
    assert math.isclose(res["best"], shipped["cost"], rel_tol=SHIPPED_RTOL)
    assert [s["step"] for s in res["steps"]] == [0.002, 0.05] and all(len(s["costs"]) == 2 for s in res["steps"])
    for s in res["steps"]:
        assert s["ratios"] == [c / res["best"] for c in s["costs"]]
        assert s["within"] == sum(abs(r - 1) <= 0.01 for r in s["ratios"])
    assert res["steps"][1]["costs"] != res["steps"][0]["costs"]  # a larger step lands elsewhere
    for bad in ({"steps": ()}, {"steps": (0.0,)}, {"lines": 0}):
        with pytest.raises(ValueError, match="lines must be at least 1"):
            nb.neighbourhood("pid", "hanging", "velocity", {}, **bad)
    assert nb.main(["pid", "hanging", "velocity", "--lines", "1"]) == 0
    printed = capsys.readouterr().out
    assert "cost at the tuned gains: " in printed and printed.count(" within 1%") == len(nb.STEPS)

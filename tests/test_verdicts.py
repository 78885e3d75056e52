"""Verdicts with statistics (issue 14, item 3): the interval rule on synthetic paired samples,
the resolution of noise-free comparisons, and falls counting the same on either side."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ipmj.experiments import analysis
from ipmj.experiments.tables import CLAIMS, TABLES
from ipmj.experiments.verdicts import (
    MIN_ORDER_PAIRS, RESOLUTION, VERDICTS, combine, decide, median_interval, paired_difference, t_interval,
)

INF = math.inf


def test_verdict_words():
    assert VERDICTS == ("holds", "does not hold", "inconclusive")
    assert analysis.VERDICTS == VERDICTS


def test_interval_rule_on_synthetic_paired_samples():
    rng = np.random.default_rng(7)
    base = rng.uniform(2.0, 4.0, 20)  # a shared, seed-dependent part that pairing cancels
    noise = rng.normal(0.0, 0.05, 20)
    faster = list(base - 0.3 + noise)
    d = decide(faster, list(base), index="settling_time", noisy=True)
    mean, lo, hi = np.mean(faster - base), *stats.t.interval(0.95, 19, loc=np.mean(faster - base),
                                                            scale=stats.sem(faster - base))
    assert d["method"] == "t" and d["verdict"] == "holds"
    assert (d["estimate"], d["low"], d["high"]) == pytest.approx((mean, lo, hi), rel=1e-12)
    # The ratio interval is 1 + (interval of the mean difference) / mean(b): below 1 with it.
    assert d["ratio"] == pytest.approx(np.mean(faster) / np.mean(base), rel=1e-12)
    assert d["ratio_high"] == pytest.approx(1 + hi / np.mean(base), rel=1e-12) and d["ratio_high"] < 1
    # The other way round: does not hold; no difference at all but noise: inconclusive.
    assert decide(list(base), faster, index="settling_time", noisy=True)["verdict"] == "does not hold"
    same = list(base + noise - noise.mean())  # mean difference 0: an interval around 0
    assert decide(same, list(base), index="settling_time", noisy=True)["verdict"] == "inconclusive"
    # Unpaired, the shared part would swamp the 0.3 s: the pairing is what decides.
    assert stats.ttest_ind(faster, base).pvalue > 0.05


def test_an_interval_touching_zero_is_inconclusive():
    # d = [-1, -1, 0]: interval (-2.1, 0.77) across 0; d = [-1, -1, -1]: degenerate, below 0.
    assert decide([1.0, 1.0, 2.0], [2.0, 2.0, 2.0], index="settling_time", noisy=True)["verdict"] == "inconclusive"
    assert decide([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], index="settling_time", noisy=True)["verdict"] == "holds"
    one = decide([1.0], [2.0], index="settling_time", noisy=True)
    assert one["verdict"] == "inconclusive" and "one seed" in one["why"]


def test_a_fall_counts_the_same_on_either_side():
    settles = [1.0 + 0.01 * s for s in range(20)]
    falls = [INF] * 20
    rival_falls = decide(settles, falls, index="settling_time", noisy=True)
    hybrid_falls = decide(falls, settles, index="settling_time", noisy=True)
    assert rival_falls["verdict"] == "holds" and hybrid_falls["verdict"] == "does not hold"
    assert rival_falls["method"] == hybrid_falls["method"] == "median"
    assert (rival_falls["low"], rival_falls["high"]) == (-INF, -INF)
    assert (hybrid_falls["low"], hybrid_falls["high"]) == (INF, INF)
    assert rival_falls["never_b"] == hybrid_falls["never_a"] == 20
    # Without noise the same, one run each.
    assert decide([3.0], [INF], index="settling_time", noisy=False)["verdict"] == "holds"
    assert decide([INF], [3.0], index="settling_time", noisy=False)["verdict"] == "does not hold"
    # Overshoot too: a response that never settled has the worst overshoot there is.
    assert decide([5.0], [INF], index="overshoot_pct", noisy=False)["verdict"] == "holds"
    assert decide([INF], [5.0], index="overshoot_pct", noisy=False)["verdict"] == "does not hold"
    # Both never: a tie, decided for neither.
    assert decide([INF], [INF], index="settling_time", noisy=False)["verdict"] == "inconclusive"
    assert paired_difference(INF, INF) == 0.0 and paired_difference(INF, 2.0) == INF
    assert decide([INF] * 20, [INF] * 20, index="settling_time", noisy=True)["verdict"] == "inconclusive"


def test_some_falls_use_the_median_interval_and_need_six_pairs():
    # 16 of 20 pairs the hybrid is 0.5 s faster, in 4 it falls: the median difference is still
    # below 0 with a 95% distribution-free interval; with 10 falls it no longer is.
    a = [1.0] * 16 + [INF] * 4
    b = [1.5] * 20
    assert decide(a, b, index="settling_time", noisy=True)["verdict"] == "holds"
    assert decide([1.0] * 10 + [INF] * 10, b, index="settling_time", noisy=True)["verdict"] == "inconclusive"
    few = decide([1.0] * 5, [INF] * 5, index="settling_time", noisy=True)
    assert MIN_ORDER_PAIRS == 6 and few["verdict"] == "inconclusive" and "needs 6" in few["why"]
    assert decide([1.0] * 6, [INF] * 6, index="settling_time", noisy=True)["verdict"] == "holds"
    # The order-statistic interval: n = 20 gives [v_(6), v_(15)] (coverage 95.9%).
    v = list(range(20))
    assert median_interval(v) == (9.5, 5, 14)
    assert 1 - 2 * stats.binom.cdf(5, 20, 0.5) >= 0.95 > 1 - 2 * stats.binom.cdf(6, 20, 0.5)
    assert median_interval(list(range(5))) is None


def test_noise_free_comparisons_use_the_resolution():
    ts, os_ = RESOLUTION["settling_time"], RESOLUTION["overshoot_pct"]
    assert ts == 0.002 and os_ == 0.1
    assert decide([2.0], [2.0 + ts], index="settling_time", noisy=False)["verdict"] == "inconclusive"
    assert decide([2.0], [2.0 + 2 * ts], index="settling_time", noisy=False)["verdict"] == "holds"
    assert decide([2.0 + 2 * ts], [2.0], index="settling_time", noisy=False)["verdict"] == "does not hold"
    assert decide([1.0], [1.0 + 0.05], index="overshoot_pct", noisy=False)["verdict"] == "inconclusive"
    assert decide([1.0], [1.2], index="overshoot_pct", noisy=False)["verdict"] == "holds"
    missing = decide([None], [1.0], index="settling_time", noisy=False)
    assert missing["verdict"] == "inconclusive" and "could not be made" in missing["why"]


def test_combine():
    assert combine(["holds", "holds"]) == "holds"
    assert combine(["holds", "inconclusive"]) == "inconclusive"
    assert combine(["holds", "does not hold", "inconclusive"]) == "does not hold"


def test_t_interval():
    mean, lo, hi = t_interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and lo == pytest.approx(2.0 - 4.302652729911275 / 3 ** 0.5) and hi == pytest.approx(4 - lo)
    assert t_interval([]) is None


# --- on cells: a rival falling counts for the hybrid ------------------------------------------


def _run(status: str, ts: float | None = None, os_: float | None = None, end: float = 1.0) -> dict:
    return {"status": status, "reason": "no tuned gains ..." if status == "error" else "", "end_time": end,
            "measures": {"cart position": None if status != "completed" else
                         {"settling_time": ts, "overshoot_pct": os_, "steady_state_error": 0.0}}}


def _judge(claim_id: str, tid: str, **runs: dict) -> dict:
    claim = next(c for c in CLAIMS if c.id == claim_id)
    cells = {c: analysis.cell(TABLES[tid], c, r) for c, r in runs.items()}
    return analysis.judge_claim(claim, {tid: {"controllers": cells}})


def test_claim_logic_is_symmetric():
    ok = dict(hybrid=_run("completed", 5.0, 1.0), lqr=_run("completed", 10.0, 3.0), pid=_run("completed", 8.0, 9.0))
    assert _judge("A-nominal-settling", "IV", **ok)["verdict"] == "holds"
    slow = dict(ok, hybrid=_run("completed", 9.0, 1.0))
    assert _judge("A-nominal-settling", "IV", **slow)["verdict"] == "does not hold"
    fell = _judge("A-nominal-settling", "IV", **dict(ok, hybrid=_run("fell", end=0.53)))
    assert fell["verdict"] == "does not hold" and "fell at 0.53 s" in fell["why"]
    # The rivals falling or not settling while the hybrid settles: counts for the hybrid.
    others = dict(ok, pid=_run("fell"), lqr=_run("completed", None, 3.0))
    for claim in ("A-nominal-settling", "A-nominal-overshoot"):
        assert _judge(claim, "IV", **others)["verdict"] == "holds"
    # ... and the hybrid failing to settle while they settle counts against it, the same way.
    unsettled = dict(ok, hybrid=_run("completed", None, 0.5))
    for claim in ("A-nominal-settling", "A-nominal-overshoot"):
        assert _judge(claim, "IV", **unsettled)["verdict"] == "does not hold"
    errors = dict(ok, pid=_run("error"))
    assert _judge("A-nominal-settling", "IV", **errors)["verdict"] == "inconclusive"
    assert _judge("A-mass-variation", "VIII", **dict(ok, lqr=_run("fell")))["verdict"] == "holds"
    assert _judge("A-mass-variation", "VIII", **ok)["verdict"] == "does not hold"
    assert _judge("A-mass-variation", "VIII", **dict(ok, hybrid=_run("error")))["verdict"] == "inconclusive"


def test_a_response_that_did_not_settle_shows_no_index():
    e = analysis.cell(TABLES["IV"], "pid", _run("completed", None, 381.0))
    assert e["text"] == {k: "not settled" for k in ("settling_time", "overshoot_pct", "steady_state_error")}
    assert all(v is None for v in e["ours"].values()) and all(v is None for v in e["ratio"].values())
    assert e["raw_unsettled"]["overshoot_pct"] == 381.0  # kept in the JSON, under its own name
    assert e["outcome"] == {k: INF for k in ("settling_time", "overshoot_pct", "steady_state_error")}


def test_noisy_claims_pair_the_seeds():
    tdef = TABLES["VI"]
    rng = np.random.default_rng(3)
    shared = rng.uniform(2, 4, 20)
    runs = {"hybrid": [_run("completed", t - 0.2, 1.0) for t in shared],
            "lqr": [_run("completed", t, 2.0) for t in shared[:10]] + [_run("fell")] * 10,
            "pid": [_run("completed", t + 0.1 * rng.normal(), 2.0) for t in shared]}
    cells = {}
    for c, rs in runs.items():
        e = analysis.cell(tdef, c, rs[0])
        e["seeds"] = analysis.seed_stats(tdef, rs)
        cells[c] = e
    claim = next(c for c in CLAIMS if c.id == "A-disturbance-settling")
    j = analysis.judge_claim(claim, {"VI": {"controllers": cells}})
    by = {(c["a"], c["b"]): c for c in j["comparisons"]}
    assert by[("hybrid", "lqr")]["verdict"] == "holds" and by[("hybrid", "lqr")]["method"] == "median"
    assert by[("hybrid", "pid")]["method"] == "t"
    assert cells["lqr"]["seeds"]["fell"] == 10 and cells["lqr"]["seeds"]["indices"]["settling_time"]["n"] == 10


# -- magnitude and verdicts over tunes (issue 25) --

from ipmj.experiments.verdicts import (  # noqa: E402
    DEPENDS, MAGNITUDES, combine_magnitudes, decide_magnitude, over_tunes,
)


def test_magnitude_is_the_direction_test_against_the_paper_s_ratio():
    rng = np.random.default_rng(11)
    b = list(rng.uniform(2.0, 4.0, 20))
    # ours is 80% of b (a real improvement), the paper claims 54%: the direction holds, the size not
    ours = [0.8 * y + e for y, e in zip(b, rng.normal(0.0, 0.01, 20))]
    assert decide(ours, b, index="settling_time", noisy=True)["verdict"] == "holds"
    m = decide_magnitude(ours, b, 0.54, index="settling_time", noisy=True)
    diff = np.array(ours) - 0.54 * np.array(b)
    lo, hi = stats.t.interval(0.95, 19, loc=diff.mean(), scale=stats.sem(diff))
    assert m["magnitude"] == "not reached" and (m["low"], m["high"]) == pytest.approx((lo, hi), rel=1e-12)
    assert m["low"] > 0 and m["paper_ratio"] == 0.54
    # at 50% of b, the paper's 54% is reached; at the paper's ratio exactly, noise decides nothing
    half = [0.5 * y + e for y, e in zip(b, rng.normal(0.0, 0.01, 20))]
    assert decide_magnitude(half, b, 0.54, index="settling_time", noisy=True)["magnitude"] == "reached"
    at = [0.54 * y + e for y, e in zip(b, rng.normal(0.0, 0.01, 20))]
    assert decide_magnitude(at, b, 0.54, index="settling_time", noisy=True)["magnitude"] == "inconclusive"
    assert MAGNITUDES == ("reached", "not reached", "inconclusive")


def test_magnitude_without_noise_uses_the_resolution_and_falls_count():
    r = RESOLUTION["settling_time"]
    assert decide_magnitude([1.0], [2.0], 0.56, index="settling_time", noisy=False)["magnitude"] == "reached"
    assert decide_magnitude([1.2], [2.0], 0.56, index="settling_time", noisy=False)["magnitude"] == "not reached"
    # within the resolution of the paper's size: undecided
    assert decide_magnitude([1.12 + r / 2], [2.0], 0.56, index="settling_time",
                            noisy=False)["magnitude"] == "inconclusive"
    # b fell: any settled a reaches any size; a fell: none; both fell: nothing to say
    assert decide_magnitude([3.0], [INF], 0.1, index="settling_time", noisy=False)["magnitude"] == "reached"
    assert decide_magnitude([INF], [2.0], 0.9, index="settling_time", noisy=False)["magnitude"] == "not reached"
    assert decide_magnitude([INF], [INF], 0.9, index="settling_time", noisy=False)["magnitude"] == "inconclusive"
    with pytest.raises(ValueError, match="paper_ratio must be a positive finite number"):
        decide_magnitude([1.0], [2.0], 0.0, index="settling_time", noisy=False)


def test_combine_magnitudes():
    assert combine_magnitudes(["reached", "reached"]) == "reached"
    assert combine_magnitudes(["reached", "not reached", "inconclusive"]) == "not reached"
    assert combine_magnitudes(["reached", "inconclusive"]) == "inconclusive"
    assert combine_magnitudes(["reached", None]) == "reached"  # a comparison the paper gives no ratio
    assert combine_magnitudes([None, None]) is None


@pytest.mark.parametrize("verdicts,expected,text", [
    (["holds"] * 5, "holds", "holds under 5 of 5 tunes"),
    (["does not hold"] * 5, "does not hold", "does not hold under 5 of 5 tunes"),
    (["holds", "holds", "holds", "does not hold", "does not hold"], DEPENDS,
     "holds under 3 of 5 tunes, does not hold under 2 of 5 tunes"),
    (["holds", "holds", "holds", "holds", "inconclusive"], DEPENDS, "holds under 4 of 5 tunes, inconclusive under 1 of 5 tunes"),
    (["inconclusive"] * 5, "inconclusive", "inconclusive under 5 of 5 tunes"),
])
def test_verdicts_over_tunes(verdicts, expected, text):
    out = over_tunes(verdicts)
    assert out["verdict"] == expected and out["text"] == text and out["tunes"] == 5
    assert out["holds"] + out["does_not_hold"] + out["inconclusive"] == 5


def test_over_tunes_refuses_what_is_no_verdict():
    with pytest.raises(ValueError, match="at least one tune"):
        over_tunes([])
    with pytest.raises(ValueError, match="a verdict must be one of"):
        over_tunes(["holds", "reached"])


def test_a_claim_carries_its_magnitude_from_constructed_cells():
    # Table IV noise-free: hybrid settles in 1.0 s, PID in 2.0 s, LQR in 1.5 s. The paper's text:
    # hybrid takes 54% of PID's time (ours 50%: reached) and 56% of LQR's (ours 66.7%: not reached).
    claim = next(c for c in CLAIMS if c.id == "A-nominal-settling")

    def cell(ts):
        return {"outcome": {"settling_time": ts, "overshoot_pct": 0.0}, "paper": {}, "settled": True,
                "ours": {"settling_time": ts}, "state": "settled", "status_text": "completed"}

    tables = {"IV": {"controllers": {"hybrid": cell(1.0), "pid": cell(2.0), "lqr": cell(1.5)}}}
    j = analysis.judge_claim(claim, tables)
    assert j["verdict"] == "holds"
    assert [c["magnitude"] for c in j["comparisons"]] == ["reached", "not reached"]
    assert [c["paper_ratio"] for c in j["comparisons"]] == [0.54, 0.56]
    assert j["magnitude"] == "not reached"

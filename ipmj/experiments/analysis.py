"""From run results to table cells, seed statistics and claim verdicts (pure functions).

Conventions:
- A cell is one (table, configuration, gains, controller) at noise seed 0: our indices, the
  paper's, and their ratio. A run that did not complete has no numbers: its cell says
  ``fell at 0.53 s``, ``diverged at ...`` or ``error: ...``. A completed response that never
  settled has no indices either: settling time, overshoot and steady-state error all say
  ``not settled`` (an overshoot of a growing oscillation is no overshoot); the numbers the
  metrics computed are kept under ``raw_unsettled`` in the JSON, never shown as indices.
- The outcome of a run (``outcome``) is what a comparison uses: the index of a settled run,
  ``math.inf`` ("never") for a run that fell, diverged or did not settle, None for a run that
  could not be made (``ipmj.experiments.verdicts``).
- Seed statistics (disturbance tables): over seeds 0..K-1, the mean and a 95% Student-t
  interval ``mean +- t(0.975, n-1) s / sqrt(n)`` of each index over the runs that settled;
  runs that fell or did not settle are counted, never averaged.
- Claims are judged on every seed of a disturbance table (paired differences, seed s of one
  controller against seed s of the other) and on the one run of a noise-free table against a
  resolution (``ipmj.experiments.verdicts``), for each baseline of ``tables.BASELINES``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from ipmj.experiments.tables import (
    BASELINES, CLAIMS, INDEX_KEYS, TABLES, ClaimDef, Comparison, TableDef, other_configuration,
)
from ipmj.experiments.verdicts import (
    CONFIDENCE, VERDICTS, combine, combine_magnitudes, decide, decide_magnitude, t_interval,
)

__all__ = [
    "cell", "outcome", "status_text", "seed_stats", "table_result", "judge_claim", "judge_claims", "t_interval", "outcomes", "says",
    "VERDICTS", "CONFIDENCE", "NOT_SETTLED",
]

#: What a table shows in place of every index of a response that did not settle.
NOT_SETTLED = "not settled"
#: Overshoots below this (%) are numerical noise of a response that does not overshoot: 0.
OVERSHOOT_ZERO = 1e-6


def status_text(result: dict[str, Any] | None) -> str:
    """``completed``, ``fell at 0.53 s``, ``diverged at ...``, ``error: no tuned gains``."""
    from ipmj.experiments.runner import short_reason

    if result is None:
        return "error: not run"
    st = result["status"]
    if st == "completed":
        return "completed"
    if st == "error":
        return f"error: {short_reason(result.get('reason', ''))}"
    return f"{st} at {result['end_time']:.2f} s"


def _indices(result: dict[str, Any] | None, measure: str) -> dict[str, Any] | None:
    if result is None or result["status"] != "completed":
        return None
    return result["measures"].get(measure)


def outcome(result: dict[str, Any] | None, measure: str) -> tuple[str, dict[str, float | None]]:
    """``(state, {index: value})`` of one run for a comparison.

    ``state``: ``settled``, ``not settled``, ``fell``, ``diverged`` or ``error`` (a run that
    could not be made, or is missing). Values: the index where settled (overshoots below
    ``OVERSHOOT_ZERO`` are 0), ``math.inf`` ("never") in every index where the run fell,
    diverged or did not settle, None where it could not be made.
    """
    keys = INDEX_KEYS.values()
    if result is None or result["status"] == "error":
        return "error", {k: None for k in keys}
    if result["status"] != "completed":
        return result["status"], {k: math.inf for k in keys}
    idx = _indices(result, measure)
    if idx is None:
        return "error", {k: None for k in keys}
    if idx.get("settling_time") is None:
        return NOT_SETTLED, {k: math.inf for k in keys}
    values = {k: idx.get(k) for k in keys}
    if values["overshoot_pct"] is not None and abs(values["overshoot_pct"]) < OVERSHOOT_ZERO:
        values["overshoot_pct"] = 0.0
    return "settled", values


def _ratio(ours: float | None, paper: Any) -> float | None:
    if ours is None or not isinstance(paper, (int, float)) or isinstance(paper, bool) or paper == 0:
        return None
    return ours / paper


def cell(tdef: TableDef, controller: str, result: dict[str, Any] | None) -> dict[str, Any]:
    """Our numbers for one controller of ``tdef`` beside the paper's.

    Returns ``{"controller", "status", "status_text", "state", "settled", "ours": {index: value
    | None}, "text": {index: str}, "outcome": {index: value | inf | None}, "raw_unsettled",
    "paper": {...paper_tables.json...}, "ratio": {index: ours/paper | None}}`` with our index
    names (``settling_time`` s, ``overshoot_pct`` %, ``steady_state_error`` in the signal's
    unit). ``ours`` is None for every index of a response that did not settle, and ``text``
    says ``not settled`` there; ``raw_unsettled`` keeps what the metrics computed for it.
    """
    paper = tdef.paper.get(controller, {})  # a plug-in's row has no paper values
    st = status_text(result)
    state, values = outcome(result, tdef.measure)
    settled = state == "settled"
    idx = _indices(result, tdef.measure) or {}
    ours = {k: (values[k] if settled else None) for k in INDEX_KEYS.values()}
    text: dict[str, str] = {}
    for k in INDEX_KEYS.values():
        v = ours[k]
        if state == NOT_SETTLED:
            text[k] = NOT_SETTLED
        elif not settled:
            text[k] = st
        elif v is None:
            text[k] = "n/a"
        else:
            text[k] = f"{v:.4f}" if f"{v:.4f}" != "-0.0000" else "0.0000"
    return {
        "controller": controller,
        "status": None if result is None else result["status"],
        "status_text": st,
        "state": state,
        "reason": None if result is None else result.get("reason", ""),
        "settled": settled,
        "ours": ours,
        "outcome": values,
        "raw_unsettled": ({k: idx.get(k) for k in INDEX_KEYS.values()} if state == NOT_SETTLED else None),
        "text": text,
        "paper": dict(paper),
        "ratio": {ok: _ratio(ours[ok], paper.get(pk)) for pk, ok in INDEX_KEYS.items()},
        "log": None if result is None else result.get("log"),
    }


def seed_stats(tdef: TableDef, results: list[dict[str, Any] | None]) -> dict[str, Any]:
    """Statistics of one controller of ``tdef`` over its noise seeds (``results``, K of them).

    Returns ``{"k", "seeds", "fell", "errors", "not_settled", "states", "outcomes": {index:
    [K outcomes]}, "indices": {index: {"n", "mean", "low", "high"} | None}, "method"}``;
    ``fell`` counts the runs that fell or diverged; the indices are over the settled runs.
    """
    k = len(results)
    per = [outcome(r, tdef.measure) for r in results]
    states = [st for st, _ in per]
    indices: dict[str, Any] = {}
    for ok in INDEX_KEYS.values():
        vals = [v[ok] for st, v in per if st == "settled" and v[ok] is not None]
        ti = t_interval(vals)
        indices[ok] = None if ti is None else {
            "n": len(vals), "mean": ti[0],
            "low": None if math.isnan(ti[1]) else ti[1], "high": None if math.isnan(ti[2]) else ti[2],
        }
    return {
        "k": k, "seeds": list(range(k)), "fell": sum(st in ("fell", "diverged") for st in states),
        "errors": states.count("error"), "not_settled": states.count(NOT_SETTLED), "states": states,
        "outcomes": {ok: [v[ok] for _, v in per] for ok in INDEX_KEYS.values()},
        "indices": indices,
        "method": f"mean and {CONFIDENCE:.0%} Student-t interval over the seeds that settled",
    }


def table_result(
    tdef: TableDef,
    results: dict[tuple, dict[str, Any]],
    *,
    configuration: str,
    gains: str,
    seeds: int,
    duration: float | None = None,
    controllers: Sequence[str] | None = None,
    tune: int = 0,
) -> dict[str, Any]:
    """The controllers of ``tdef`` that ``gains`` has (``TableDef.controllers_for``; or
    ``controllers``: a plug-in's row), on ``configuration``: cells (seed 0) and, for a
    disturbance table, seed statistics over ``seeds`` seeds. ``results``: by
    ``Scenario.key``; ``duration``: the runs' (s), None for the task's horizon; ``tune``: the
    independent tune of the tuned gains.
    """
    out: dict[str, Any] = {"configuration": configuration, "gains": gains, "controllers": {}}
    for c in (tdef.controllers_for(gains) if controllers is None else controllers):
        entry = cell(tdef, c, results.get(tdef.scenario(c, configuration, gains, 0, duration, tune).key))
        if tdef.noisy:
            entry["seeds"] = seed_stats(tdef, [results.get(tdef.scenario(c, configuration, gains, s, duration, tune).key)
                                               for s in range(seeds)])
        out["controllers"][c] = entry
    return out


# --- claims ----------------------------------------------------------------------------------


def _paper_key(index: str) -> str:
    return {v: k for k, v in INDEX_KEYS.items()}[index]


def outcomes(tdef: TableDef, entry: dict[str, Any], index: str) -> list[float | None]:
    """One controller's outcomes of ``index`` in a table: one per seed (noisy) or the one run."""
    return list(entry["seeds"]["outcomes"][index]) if tdef.noisy else [entry["outcome"][index]]


def says(tdef: TableDef, name: str, entry: dict[str, Any], index: str = "settling_time") -> str:
    """What one side of a comparison did, in words: in the comparison's ``index``
    (``hybrid settled in 1.23 s``, ``hybrid overshot 0.52 %``)."""
    if tdef.noisy:
        s = entry["seeds"]
        parts = [f"{n} {what}" for n, what in ((s["fell"], "fell"), (s["not_settled"], "did not settle"),
                                                 (s["errors"], "could not be made")) if n]
        return f"{name}: " + (", ".join(parts) + f" of {s['k']}" if parts else f"all {s['k']} seeds settled")
    if entry["settled"] and index == "overshoot_pct":
        return f"{name} overshot {entry['ours']['overshoot_pct']:.3g} %"
    if entry["settled"]:
        return f"{name} settled in {entry['ours']['settling_time']:.3f} s"
    return f"{name} {'did not settle' if entry['state'] == NOT_SETTLED else entry['status_text']}"


def _compare(comp: Comparison, cells: dict[str, dict[str, Any]], gains: dict[str, str]) -> dict[str, Any]:
    """``comp.a`` better than ``comp.b`` on our cells (``ipmj.experiments.verdicts.decide``)."""
    tdef = TABLES[comp.table]
    ca, cb = cells[comp.a], cells[comp.b]
    out: dict[str, Any] = {"table": comp.table, "index": comp.index, "a": comp.a, "b": comp.b,
                           "gains_a": gains[comp.a], "gains_b": gains[comp.b], "noisy": tdef.noisy,
                           "paper_pct_text": comp.paper_pct, "paper_ratio_tables": None}
    pa, pb = ca["paper"].get(_paper_key(comp.index)), cb["paper"].get(_paper_key(comp.index))
    if isinstance(pa, (int, float)) and isinstance(pb, (int, float)) and pb:
        out["paper_ratio_tables"] = pa / pb
    a, b = outcomes(tdef, ca, comp.index), outcomes(tdef, cb, comp.index)
    d = decide(a, b, index=comp.index, noisy=tdef.noisy)
    out.update(d)
    # The paper's size of the improvement: its text's percentage, else its tables' ratio.
    ratio = comp.paper_pct / 100 if comp.paper_pct is not None else out["paper_ratio_tables"]
    out.update(paper_ratio=ratio, magnitude=None, magnitude_estimate=None, magnitude_low=None,
               magnitude_high=None, magnitude_why="")
    if ratio is not None and ratio > 0:
        m = decide_magnitude(a, b, ratio, index=comp.index, noisy=tdef.noisy)
        out.update(magnitude=m["magnitude"], magnitude_estimate=m["estimate"], magnitude_low=m["low"],
                   magnitude_high=m["high"], magnitude_why=m["why"])
    out["sides"] = f"{says(tdef, comp.a, ca)}; {says(tdef, comp.b, cb)}"
    return out


def judge_claim(claim: ClaimDef, tables: dict[str, dict[str, Any]],
                gains: dict[str, str] | None = None) -> dict[str, Any]:
    """Verdict of ``claim`` on ``tables`` (roman id -> ``{"controllers": controller -> cell}``,
    each cell from the gain set ``gains`` gives its controller, default all ``tuned``).
    Returns ``{"id", "text", "tables", "verdict", "magnitude", "why", "comparisons": [...]}``:
    ``magnitude`` (``verdicts.combine_magnitudes``) is None where the paper states no ratio."""
    gains = gains or {c: "tuned" for c in claim.controllers}
    out: dict[str, Any] = {"id": claim.id, "text": claim.text, "tables": list(claim.tables)}
    if claim.kind == "fails_vs_stabilises":
        tdef = TABLES[claim.table]
        cells = tables[claim.table]["controllers"]
        f, s = cells[claim.failing], cells[claim.stabilising]
        why = f"{claim.table}: {says(tdef, claim.failing, f)}; {says(tdef, claim.stabilising, s)}"
        if "error" in (f["state"], s["state"]):
            verdict = "inconclusive"
        else:
            verdict = "holds" if (not f["settled"] and s["settled"]) else "does not hold"
        out.update(verdict=verdict, why=why, comparisons=[], magnitude=None)
        return out
    comps = [_compare(c, tables[c.table]["controllers"], gains) for c in claim.comparisons]
    verdict = combine([c["verdict"] for c in comps])
    out["magnitude"] = combine_magnitudes([c["magnitude"] for c in comps])
    decisive = [c for c in comps if c["verdict"] == verdict] or comps
    why = "; ".join(dict.fromkeys(f"{c['table']} {c['sides']}" + (f" ({c['why']})" if c["why"] else "")
                                  for c in decisive))
    out.update(verdict=verdict, why=why, comparisons=comps)
    return out


def judge_claims(
    table_results: dict[str, dict[str, dict[str, dict[str, Any]]]], *, which: str, baseline: str
) -> list[dict[str, Any]]:
    """Every claim whose tables are all in ``table_results``, against ``baseline`` (a key of
    ``tables.BASELINES``: the gain set of each controller).

    ``which``: ``primary`` (each table on the configuration it is judged on) or ``other``.
    ``table_results``: roman id -> {"results": configuration -> gains -> ``table_result``}.
    """
    if which not in ("primary", "other"):
        raise ValueError(f"which must be primary or other, got {which!r}")
    if baseline not in BASELINES:
        raise ValueError(f"baseline must be one of {', '.join(BASELINES)}, got {baseline!r}")
    gains = BASELINES[baseline]
    out = []
    for claim in CLAIMS:
        if not all(t in table_results for t in claim.tables):
            continue
        conf = TABLES[claim.tables[0]].primary_configuration
        if which == "other":
            conf = other_configuration(conf)
        by_table = {}
        for t in claim.tables:
            res = table_results[t]["results"][conf]
            by_table[t] = {"controllers": {c: res[gains[c]]["controllers"][c] for c in claim.controllers}}
        j = judge_claim(claim, by_table, gains)
        j.update(baseline=baseline, gains={c: gains[c] for c in claim.controllers}, configuration=conf)
        out.append(j)
    return out

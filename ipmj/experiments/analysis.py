"""From run results to table cells, seed statistics and claim verdicts (pure functions).

Conventions:
- A cell is one (table, configuration, gains, controller) at noise seed 0: our indices, the
  paper's, and their ratio. A run that did not complete has no numbers: its cell says
  ``fell at 0.53 s``, ``diverged at ...`` or ``error: ...``; a completed step response that
  never settled says ``not settled`` for the settling time (its overshoot and steady-state
  error are still measured, relative to the final value and the reference).
- Seed statistics (disturbance tables): over seeds 0..K-1, the mean and a 95% Student-t
  interval ``mean +- t(0.975, n-1) s / sqrt(n)`` of each index, over the runs that have it
  (settling time: the runs that settled); runs that fell are counted, never averaged.
- Claims are judged on seed 0 (the paper shows one noise realisation).
"""

from __future__ import annotations

import math
from typing import Any

from ipmj.experiments.tables import CLAIMS, INDEX_KEYS, TABLES, ClaimDef, Comparison, TableDef, other_configuration

__all__ = [
    "cell", "status_text", "seed_stats", "table_result", "judge_claim", "judge_claims", "t_interval",
    "VERDICTS", "CONFIDENCE",
]

VERDICTS = ("holds", "does not hold", "not comparable")
#: Overshoots below this (%) are numerical noise of a response that does not overshoot: 0.
OVERSHOOT_ZERO = 1e-6
#: Level of the seed intervals.
CONFIDENCE = 0.95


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


def _ours(result: dict[str, Any] | None, measure: str) -> dict[str, float | None]:
    keys = INDEX_KEYS.values()
    if result is None or result["status"] != "completed" or result["measures"].get(measure) is None:
        return {k: None for k in keys}
    idx = result["measures"][measure]
    return {k: idx.get(k) for k in keys}


def _ratio(ours: float | None, paper: Any) -> float | None:
    if ours is None or not isinstance(paper, (int, float)) or isinstance(paper, bool) or paper == 0:
        return None
    return ours / paper


def cell(tdef: TableDef, controller: str, result: dict[str, Any] | None) -> dict[str, Any]:
    """Our numbers for one controller of ``tdef`` beside the paper's.

    Returns ``{"controller", "status", "status_text", "settled", "ours": {index: value | None},
    "text": {index: str}, "paper": {...paper_tables.json...}, "ratio": {index: ours/paper | None}}``
    with our index names (``settling_time`` s, ``overshoot_pct`` %, ``steady_state_error``
    in the signal's unit).
    """
    paper = tdef.paper[controller]
    ours = _ours(result, tdef.measure)
    st = status_text(result)
    completed = result is not None and result["status"] == "completed"
    text: dict[str, str] = {}
    for pk, ok in INDEX_KEYS.items():
        v = ours[ok]
        if not completed:
            text[ok] = st
        elif v is None:
            text[ok] = "not settled" if ok == "settling_time" else "n/a"
        else:
            text[ok] = f"{v:.4f}" if f"{v:.4f}" != "-0.0000" else "0.0000"
    ratio = {ok: _ratio(ours[ok], paper.get(pk)) for pk, ok in INDEX_KEYS.items()}
    return {
        "controller": controller,
        "status": None if result is None else result["status"],
        "status_text": st,
        "reason": None if result is None else result.get("reason", ""),
        "settled": completed and ours["settling_time"] is not None,
        "ours": ours,
        "text": text,
        "paper": dict(paper),
        "ratio": ratio,
        "log": None if result is None else result.get("log"),
    }


def t_interval(values: list[float], level: float = CONFIDENCE) -> tuple[float, float, float] | None:
    """(mean, low, high) of the Student-t interval of the mean; None for no values.

    One value gives the value as mean and no interval (``low = high = nan``).
    """
    n = len(values)
    if n == 0:
        return None
    mean = sum(values) / n
    if n == 1:
        return mean, math.nan, math.nan
    from scipy import stats

    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def seed_stats(tdef: TableDef, results: list[dict[str, Any] | None]) -> dict[str, Any]:
    """Statistics of one controller of ``tdef`` over its noise seeds (``results``, K of them).

    Returns ``{"k", "fell", "errors", "not_settled", "indices": {index: {"n", "mean", "low",
    "high"} | None}, "method"}``; ``fell`` counts the runs that fell or diverged.
    """
    k = len(results)
    fell = sum(1 for r in results if r is not None and r["status"] in ("fell", "diverged"))
    errors = sum(1 for r in results if r is None or r["status"] == "error")
    completed = [r for r in results if r is not None and r["status"] == "completed"]
    per = [_ours(r, tdef.measure) for r in completed]
    not_settled = sum(1 for o in per if o["settling_time"] is None)
    indices: dict[str, Any] = {}
    for ok in INDEX_KEYS.values():
        vals = [o[ok] for o in per if o[ok] is not None]
        ti = t_interval(vals)
        indices[ok] = None if ti is None else {
            "n": len(vals), "mean": ti[0],
            "low": None if math.isnan(ti[1]) else ti[1], "high": None if math.isnan(ti[2]) else ti[2],
        }
    return {
        "k": k, "seeds": list(range(k)), "fell": fell, "errors": errors, "not_settled": not_settled,
        "indices": indices,
        "method": f"mean and {CONFIDENCE:.0%} Student-t interval over the seeds that have the index",
    }


def table_result(
    tdef: TableDef,
    results: dict[tuple, dict[str, Any]],
    *,
    configuration: str,
    gains: str,
    seeds: int,
    duration: float | None = None,
) -> dict[str, Any]:
    """All controllers of ``tdef`` on ``configuration`` with ``gains``: cells (seed 0) and,
    for a disturbance table, seed statistics over ``seeds`` seeds.

    ``results``: by ``Scenario.key``; ``duration``: the runs' (s), None for the task's horizon.
    """
    out: dict[str, Any] = {"configuration": configuration, "gains": gains, "controllers": {}}
    for c in tdef.controllers:
        entry = cell(tdef, c, results.get(tdef.scenario(c, configuration, gains, 0, duration).key))
        if tdef.noisy:
            entry["seeds"] = seed_stats(tdef, [results.get(tdef.scenario(c, configuration, gains, s, duration).key)
                                               for s in range(seeds)])
        out["controllers"][c] = entry
    return out


# --- claims ----------------------------------------------------------------------------------


def _fmt_pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _compare(comp: Comparison, cells: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``comp.a`` better than ``comp.b`` on our cells: True, False or None (undecidable).

    Settling time: a run that completed without settling, or fell, never settles; if ``a``
    never settles while ``b`` does, ``a`` is not faster (False). Other missing values leave
    the comparison undecided: a ratio with a missing number is no number.
    """
    ca, cb = cells[comp.a], cells[comp.b]
    va, vb = ca["ours"][comp.index], cb["ours"][comp.index]
    label = f"{comp.table} {comp.index.replace('_', ' ')} {comp.a}/{comp.b}"
    out: dict[str, Any] = {"table": comp.table, "index": comp.index, "a": comp.a, "b": comp.b,
                           "paper_pct_text": comp.paper_pct, "ratio": None, "outcome": None, "why": ""}
    pa, pb = ca["paper"].get(_paper_key(comp.index)), cb["paper"].get(_paper_key(comp.index))
    if isinstance(pa, (int, float)) and isinstance(pb, (int, float)) and pb:
        out["paper_ratio_tables"] = pa / pb
    if comp.index == "overshoot_pct":
        # An overshoot measured on a response that never settled is against a final value
        # that is not one: only settled responses are compared.
        va = (0.0 if abs(va) < OVERSHOOT_ZERO else va) if ca["settled"] and va is not None else None
        vb = (0.0 if abs(vb) < OVERSHOOT_ZERO else vb) if cb["settled"] and vb is not None else None
    if va is not None and vb is not None:
        out["ratio"] = va / vb if vb else (math.inf if va > 0 else math.nan)
        out["outcome"] = bool(va < vb)
        out["why"] = (f"{label} = {_fmt_pct(out['ratio'])}" if vb else
                      f"{comp.table}: {comp.a} {va:.4g} vs {comp.b} {vb:.4g} (no overshoot)")
        return out

    def state(c: dict[str, Any]) -> str:
        return "did not settle" if c["status"] == "completed" else c["status_text"]

    never_a = ca["status"] in ("fell", "diverged") or (ca["status"] == "completed" and not ca["settled"])
    if comp.index == "settling_time" and never_a and vb is not None:
        out["outcome"] = False
        out["why"] = f"{comp.table}: {comp.a} {state(ca)} while {comp.b} settled in {vb:.2f} s"
        return out
    parts = list(dict.fromkeys(f"{n} {state(c)}" for n, c, v in ((comp.a, ca, va), (comp.b, cb, vb)) if v is None))
    out["why"] = f"{comp.table}: " + " and ".join(parts)
    return out


def _paper_key(index: str) -> str:
    return {v: k for k, v in INDEX_KEYS.items()}[index]


def judge_claim(claim: ClaimDef, tables: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Verdict of ``claim`` on ``tables`` (roman id -> ``table_result``; one gain set and one
    configuration). Returns ``{"id", "text", "verdict", "why", "comparisons": [...]}``."""
    out: dict[str, Any] = {"id": claim.id, "text": claim.text, "tables": list(claim.tables)}
    if claim.kind == "fails_vs_stabilises":
        cells = tables[claim.table]["controllers"]
        f, s = cells[claim.failing], cells[claim.stabilising]
        fails = None if f["status"] in (None, "error") else not f["settled"]
        stabilises = None if s["status"] in (None, "error") else s["settled"]

        def says(c: dict[str, Any]) -> str:
            if c["settled"]:
                return f"settled in {c['ours']['settling_time']:.2f} s"
            return "did not settle" if c["status"] == "completed" else c["status_text"]

        why = f"{claim.table}: {claim.failing} {says(f)}; {claim.stabilising} {says(s)}"
        if fails is None or stabilises is None:
            verdict = "not comparable"
        else:
            verdict = "holds" if (fails and stabilises) else "does not hold"
        out.update(verdict=verdict, why=why, comparisons=[])
        return out
    comps = [_compare(c, tables[c.table]["controllers"]) for c in claim.comparisons]
    outcomes = [c["outcome"] for c in comps]
    if any(o is False for o in outcomes):
        verdict = "does not hold"
        why = "; ".join(dict.fromkeys(c["why"] for c in comps if c["outcome"] is False))
    elif all(o is True for o in outcomes):
        verdict = "holds"
        why = "; ".join(c["why"] for c in comps)
    else:
        verdict = "not comparable"
        why = "; ".join(dict.fromkeys(c["why"] for c in comps if c["outcome"] is None))
    out.update(verdict=verdict, why=why, comparisons=comps)
    return out


def judge_claims(
    table_results: dict[str, dict[str, dict[str, dict[str, Any]]]], *, which: str, gains: str
) -> list[dict[str, Any]]:
    """Every claim whose tables are all in ``table_results``, for ``gains``.

    ``which``: ``primary`` (each table on the configuration it is judged on) or ``other``.
    ``table_results``: roman id -> {"results": configuration -> gains -> ``table_result``}.
    """
    if which not in ("primary", "other"):
        raise ValueError(f"which must be primary or other, got {which!r}")
    out = []
    for claim in CLAIMS:
        if not all(t in table_results for t in claim.tables):
            continue
        conf = TABLES[claim.tables[0]].primary_configuration
        if which == "other":
            conf = other_configuration(conf)
        j = judge_claim(claim, {t: table_results[t]["results"][conf][gains] for t in claim.tables})
        j.update(gains=gains, configuration=conf)
        out.append(j)
    return out

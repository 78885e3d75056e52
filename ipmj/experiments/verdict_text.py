"""The verdicts in words: REPORT.md's conclusion and its claims sections (formatting only).

What is judged and how is ``ipmj.experiments.analysis`` and ``ipmj.experiments.verdicts``;
this module only writes it down. Baselines are ``tables.BASELINES``: every claim is judged
against the tuned controllers, against the paper's own LQR design on the correct model (the
tuned hybrid and PID against the ``design`` LQR), and with the paper's printed gains.
"""

from __future__ import annotations

import math
from typing import Any

from ipmj.experiments.verdicts import DEPENDS, MAGNITUDES, RESOLUTION, VERDICTS

__all__ = ["BASELINE_TITLES", "conclusion", "claims_section", "comparison_text"]

#: How the report names each baseline.
BASELINE_TITLES = {
    "tuned": "every controller tuned",
    "design_lqr": "the paper's LQR design on the correct model (with the tuned hybrid and PID)",
    "paper": "the paper's printed gains",
}
_SHORT_TITLES = {"tuned": "tuned", "design_lqr": "LQR design", "paper": "paper's gains"}
_INDEX = {"settling_time": "Ts", "overshoot_pct": "OS"}
_UNIT = {"settling_time": "s", "overshoot_pct": "pp"}


def _pct(x: float | None) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{100 * x:.1f}%"


def _num(x: float | None, unit: str = "") -> str:
    """A difference: ``-0.31 s``; ``+∞`` / ``−∞`` where one side never settled (no unit)."""
    if x is None:
        return "—"
    if math.isinf(x):
        return "+∞" if x > 0 else "−∞"
    return f"{x:.3g}" + (f" {unit}" if unit else "")


def _side(name: str, gains: str) -> str:
    return f"{name} ({gains})"


def comparison_text(c: dict[str, Any]) -> str:
    """One comparison: names, the paper's ratio, ours (with its interval), the difference and
    its interval, and the verdict. E.g. ``VI Ts hybrid (tuned)/lqr (design): paper 49% (its
    tables 48.6%), ours 81.2% [74.0%, 88.4%]; a − b −0.31 s [−0.42, −0.20] (t, 20 pairs):
    holds``."""
    name = (f"{c['table']} {_INDEX[c['index']]} {_side(c['a'], c['gains_a'])}/{_side(c['b'], c['gains_b'])}")
    paper = (f"paper {c['paper_pct_text']:g}% (its tables {_pct(c.get('paper_ratio_tables'))})"
             if c.get("paper_pct_text") is not None else f"paper's tables {_pct(c.get('paper_ratio_tables'))}")
    ours = _pct(c["ratio"])
    if c["ratio"] is not None and c.get("ratio_low") is not None:
        ours += f" [{_pct(c['ratio_low'])}, {_pct(c['ratio_high'])}]"
    unit = _UNIT[c["index"]]
    if c["estimate"] is None:
        diff = "no difference"
    elif c["noisy"]:
        stat = "mean" if c["method"] == "t" else "median"
        interval = f" [{_num(c['low'])}, {_num(c['high'])}]" if c["low"] is not None else ""
        diff = f"{stat} a − b {_num(c['estimate'], unit)}{interval} ({c['n']} seed pairs)"
    else:
        diff = f"a − b {_num(c['estimate'], unit)} (resolution {RESOLUTION[c['index']]:g} {unit})"
    never = [f"{n} never settled in {k} of {c['n']}" for n, k in ((c["a"], c["never_a"]), (c["b"], c["never_b"])) if k]
    extra = f"; {', '.join(never)}" if never else ""
    why = f" ({c['why']})" if c.get("why") else ""
    size = ""
    if c.get("magnitude") is not None:
        mwhy = f" ({c['magnitude_why']})" if c.get("magnitude_why") else ""
        size = (f"; the paper's size ({_pct(c['paper_ratio'])} of {c['b']}): a − {c['paper_ratio']:.4g} b "
                f"{_num(c['magnitude_estimate'], unit)}" +
                (f" [{_num(c['magnitude_low'])}, {_num(c['magnitude_high'])}]"
                 if c["noisy"] and c.get("magnitude_low") is not None else "") + f": **{c['magnitude']}**{mwhy}")
    return f"{name}: {paper}, ours {ours}; {diff}{extra}: **{c['verdict']}**{why}{size}"


def final_verdict(j: dict[str, Any]) -> str:
    """A claim's verdict as the report gives it: over the independent tunes where it was
    judged under several (``over_tunes``), else its one verdict."""
    ot = j.get("over_tunes")
    return ot["verdict"] if ot else j["verdict"]


def final_magnitude(j: dict[str, Any]) -> str | None:
    """A claim's size verdict as the report gives it (over the tunes, as ``final_verdict``)."""
    ot = j.get("over_tunes")
    return ot["magnitude"] if ot else j.get("magnitude")


def _by_verdict(judged: list[dict[str, Any]]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {v: [] for v in (*VERDICTS, DEPENDS)}
    for j in judged:
        out[final_verdict(j)].append(j["id"])
    return out


def _counted(n: int, verdict: str) -> str:
    """``1 holds``, ``2 hold``, ``1 does not hold``, ``3 do not hold``, ``1 is inconclusive``..."""
    one = n == 1
    words = {"holds": "holds" if one else "hold", "does not hold": "does not hold" if one else "do not hold",
             "inconclusive": "is inconclusive" if one else "are inconclusive",
             DEPENDS: "depends on the tune" if one else "depend on the tune"}
    return f"{n} {words[verdict]}"


def _count_text(judged: list[dict[str, Any]]) -> str:
    by = _by_verdict(judged)
    shown = [v for v in (*VERDICTS, DEPENDS) if v in VERDICTS or by[v]]
    parts = [_counted(len(by[v]), v) + (f" ({', '.join(by[v])})" if by[v] else "") for v in shown]
    counts = sorted({j["over_tunes"]["tunes"] for j in judged if j.get("over_tunes")})
    many = "" if not counts else str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    left = any(j["over_tunes"].get("left_out") for j in judged if j.get("over_tunes"))
    over = (f" (over {many} independent tunes: holding or not only where every tune agrees"
            + ("; a tune counted for a claim only where its searches for that claim converged" if left else "")
            + ")") if counts else ""
    return f"of {len(judged)} claims{over} " + ", ".join(parts)


def _decided_magnitudes(judged: list[dict[str, Any]]) -> str:
    """The decided comparisons of the hybrid with their ratio beside the paper's (compact)."""
    items = []
    for j in judged:
        for c in j["comparisons"]:
            if c["a"] != "hybrid" or c["verdict"] == "inconclusive":
                continue
            paper = c["paper_pct_text"] if c["paper_pct_text"] is not None else (
                None if c.get("paper_ratio_tables") is None else 100 * c["paper_ratio_tables"])
            paper_s = "paper —" if paper is None else f"paper {paper:.3g}%"
            ours = _pct(c["ratio"]) if c["ratio"] is not None else (
                f"{c['b']} never settled in {c['never_b']} of {c['n']}" if c["never_b"] else
                f"hybrid never settled in {c['never_a']} of {c['n']}" if c["never_a"] else f"— ({c['b']} 0)")
            items.append(f"{c['table']} {_INDEX[c['index']]} vs {c['b']} {ours} ({paper_s}): {c['verdict']}")
    return "; ".join(items)


def conclusion(doc: dict[str, Any]) -> list[str]:
    """The ``## Conclusion`` section: what holds, what does not, what is inconclusive, with
    numbers, against which baselines (the primary configuration), generated from the verdicts."""
    meta = doc["meta"]
    claims = doc["claims"]
    k = meta["seeds"]
    limit = meta.get("force_limit")
    lines = ["## Conclusion", ""]
    if not claims.get("tuned_primary"):
        lines.append("No claim of the paper rests on the tables this run made alone, so none is judged.")
        return lines
    quick = " This is a `--quick` run (short horizons, few seeds): a smoke test, not the verdict." if meta["quick"] else ""
    text = (f"On the configuration each section is judged on (VI.A hanging, VI.B upright), with the "
            f"{'actuator limited to ' + format(limit, 'g') + ' N' if limit is not None else 'actuator unlimited'}, "
            f"{k} paired noise seed{'s' if k != 1 else ''} per disturbance table (95% intervals of the paired "
            f"difference) and noise-free tables decided at a resolution of {RESOLUTION['settling_time'] * 1000:g} ms "
            f"and {RESOLUTION['overshoot_pct']:g} percentage point: ")
    parts = []
    for baseline in BASELINE_TITLES:
        judged = claims.get(f"{baseline}_primary")
        if judged:
            parts.append(f"against {BASELINE_TITLES[baseline]}, {_count_text(judged)}")
    text += "; ".join(parts) + "."
    sized = [j for j in claims["tuned_primary"] if final_magnitude(j) is not None]
    if sized:
        by_size = {m: [j["id"] for j in sized if final_magnitude(j) == m] for m in (*MAGNITUDES, DEPENDS)}
        text += (f" The paper's size of the improvement, for the {len(sized)} tuned claims with a ratio in the paper: "
                 + ", ".join(f"{m} in {len(ids)}" + (f" ({', '.join(ids)})" if ids else "")
                             for m, ids in by_size.items() if m in MAGNITUDES or ids) + ".")
    comps = [c for j in claims["tuned_primary"] for c in j["comparisons"]]
    if comps:
        by = {v: sum(c["verdict"] == v for c in comps) for v in VERDICTS}
        text += (f" Of the {len(comps)} comparisons behind the tuned verdicts, " +
                 ", ".join(_counted(n, v) for v, n in by.items()) + ".")
    from ipmj.experiments.physical_limit import ruled_out_text

    ruled = ruled_out_text(claims["tuned_primary"])
    lines.append(text + quick + (" " + ruled if ruled else ""))
    mags = _decided_magnitudes(claims["tuned_primary"])
    if mags:
        lines += ["", f"Magnitudes (tuned; ours a/b, the paper's in parentheses, where the direction is decided): {mags}."]
    return lines


def _cells(j: dict[str, Any]) -> str:
    """The direction and size cells of one claim's row (over the tunes where judged so)."""
    ot = j.get("over_tunes")
    count = f" ({ot['text']}{'; ' + ot['left_out_text'] if ot.get('left_out_text') else ''})" if ot else ""
    return f"**{final_verdict(j)}**{count} | {final_magnitude(j) or '—'}"


def _spreads(j: dict[str, Any], ot: dict[str, Any]) -> str:
    """Each comparison's ratio across the tunes: ``IV Ts hybrid/pid 88.1%-93.0%``."""
    items = []
    for c, spread in zip(j["comparisons"], ot["comparisons"]):
        rng = "—" if spread["ratio_min"] is None else (
            _pct(spread["ratio_min"]) if spread["ratio_min"] == spread["ratio_max"]
            else f"{_pct(spread['ratio_min'])}-{_pct(spread['ratio_max'])}")
        items.append(f"{c['table']} {_INDEX[c['index']]} {c['a']}/{c['b']} {rng}")
    return "; ".join(items) or "none"


def claims_section(claims: dict[str, list[dict[str, Any]]], primary: bool) -> list[str]:
    """The claims of one configuration: a table of verdicts per baseline, then the numbers."""
    which = "primary" if primary else "other"
    judged = {b: {j["id"]: j for j in claims.get(f"{b}_{which}", [])} for b in BASELINE_TITLES}
    ids = list(judged["tuned"])
    if not ids:
        return ["(no claim of the paper rests on these tables alone)"]
    head = ("| claim | table | paper says | " +
            " | ".join(f"direction ({_SHORT_TITLES[b]}) | paper's size ({_SHORT_TITLES[b]})" for b in BASELINE_TITLES) + " |")
    lines = [head, "|---|---|---|" + "---|---|" * len(BASELINE_TITLES)]
    for cid in ids:
        j = judged["tuned"][cid]
        cells = [_cells(judged[b][cid]) if cid in judged[b] else "— | —" for b in BASELINE_TITLES]
        lines.append(f"| {cid} | {', '.join(j['tables'])} ({j['configuration']}) | {j['text']} | " + " | ".join(cells) + " |")
    lines.append("")
    for cid in ids:
        lines.append(f"- **{cid}** — {judged['tuned'][cid]['text']}")
        for b in BASELINE_TITLES:
            v = judged[b].get(cid)
            if v is None:
                continue
            size = f"; the paper's size of the improvement: **{v['magnitude']}**" if v.get("magnitude") else ""
            ot = v.get("over_tunes")
            if ot:
                lines.append(f"  - {BASELINE_TITLES[b]}, over {ot['tunes']} independent tunes: "
                             f"**{ot['verdict']}** ({ot['text']})" +
                             (f"; the paper's size: **{ot['magnitude']}**" if ot.get("magnitude") else "") +
                             f"; ratios across tunes {', '.join(map(str, ot['tune_ids']))}: " + _spreads(v, ot) +
                             (f"; {ot['left_out_text']}" if ot.get("left_out_text") else "") + ".")
                lines.append(f"  - {BASELINE_TITLES[b]}, tune 0 (the shipped gains): **{v['verdict']}**{size}.")
            else:
                lines.append(f"  - {BASELINE_TITLES[b]}: **{v['verdict']}**{size}.")
            if v["comparisons"]:
                lines += [f"    - {comparison_text(c)}." for c in v["comparisons"]]
            else:
                lines.append(f"    - {v['why']}.")
    return lines

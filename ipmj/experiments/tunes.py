"""The paper's claims judged under each independent tune of the tuned gains.

A converged CMA-ES search is a local optimum, and a settling time a discontinuous function of
the gains: a verdict between two tuned controllers is a finding only if it holds across
independent tunes. ``ipmj/tunes/tune_S.json`` (S >= 1, ``ipmj tune --seed S``) re-tunes the
searches the claims rest on; tune 0 is the shipped tuned-gains file, what ``tuned`` gives by
default. For each tune S >= 1 the reproduction runs the claims' tables with the tuned
controllers on their primary configuration (``jobs``), and ``judge`` judges every claim under
each tune as the tuned baseline is judged (``analysis.judge_claims``), then over the tunes
(``verdicts.over_tunes``: holds or does not hold only if every tune says so, otherwise
``depends on the tune``), with each comparison's ratio across the tunes.

A tune counts for a claim only where every search behind the claim's tables converged (each
tuned controller on the table's primary configuration and task: ``gainsets.tune_search_gap``);
the others are left out of that claim, with the reason, and their runs are not made. One
search that did not converge then costs a tune only the claims that rest on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ipmj.experiments import analysis
from ipmj.experiments.runner import Job
from ipmj.experiments.tables import CLAIMS, TABLES, ClaimDef, TableDef
from ipmj.experiments.verdicts import over_tunes, over_tunes_magnitude
from ipmj.gains.sets import available_tunes, tune_search_gap

__all__ = ["claim_tables", "extra_tunes", "table_gaps", "claim_gaps", "gap_text", "tune_tables", "jobs", "judge"]


def extra_tunes() -> tuple[int, ...]:
    """The independent tunes besides tune 0."""
    return available_tunes()[1:]


def claim_tables(tdefs: Sequence[TableDef]) -> list[TableDef]:
    """The tables of ``tdefs`` some claim rests on (all of a claim's tables among them)."""
    ids = {t.id for t in tdefs}
    needed = {tid for c in CLAIMS if all(t in ids for t in c.tables) for tid in c.tables}
    return [t for t in tdefs if t.id in needed]


def _gaps(tune: int, t: TableDef) -> list[tuple[str, str, str, str]]:
    """``(family, configuration, task, why)`` of each search behind table ``t`` that does not
    count in tune ``tune`` (``gainsets.tune_search_gap``)."""
    out = []
    for c in t.controllers_for("tuned"):
        why = tune_search_gap(tune, c, t.primary_configuration, t.task)
        if why is not None:
            out.append((c, t.primary_configuration, t.task, why))
    return out


def table_gaps(tune: int, t: TableDef) -> list[str]:
    """Why tune ``tune`` does not count for table ``t``: one ``"hybrid/upright/balance did not
    converge"`` per search behind it that does not count (none: it counts)."""
    return [f"{c}/{conf}/{task} {why}" for c, conf, task, why in _gaps(tune, t)]


def claim_gaps(tune: int, claim: ClaimDef) -> list[str]:
    """Why tune ``tune`` does not count for ``claim`` (``table_gaps`` of its tables; none: it counts)."""
    return list(dict.fromkeys(g for tid in claim.tables for g in table_gaps(tune, TABLES[tid])))


def gap_text(tune: int, claim: ClaimDef) -> str:
    """``claim_gaps`` in one short phrase, the loops of one reason together: ``"hybrid upright
    balance did not converge"``, ``"no gains for hybrid, lqr, pid upright balance"``, ``"hybrid
    hanging position was beaten by a box restart (0.2999 against 0.3405)"``."""
    grouped: dict[tuple[str, str, str], list[str]] = {}
    for tid in claim.tables:
        for c, conf, task, why in _gaps(tune, TABLES[tid]):
            families = grouped.setdefault((conf, task, why), [])
            if c not in families:
                families.append(c)
    return "; ".join(f"no gains for {', '.join(fs)} {conf} {task}" if why == "has no gains for it"
                     else f"{', '.join(fs)} {conf} {task} {why}" for (conf, task, why), fs in grouped.items())


def tune_tables(tdefs: Sequence[TableDef], tune: int) -> list[TableDef]:
    """The tables of ``tdefs`` that tune ``tune`` runs: those of the claims it counts for."""
    ids = {t.id for t in tdefs}
    needed = {tid for c in CLAIMS if all(t in ids for t in c.tables) and not claim_gaps(tune, c)
              for tid in c.tables}
    return [t for t in tdefs if t.id in needed]


def jobs(tdefs: Sequence[TableDef], *, seeds: int, duration: float | None, log_dir: str | None = None) -> list[Job]:
    """The runs of every extra tune: the tuned controllers of each table of a claim it counts
    for (``tune_tables``) on the table's primary configuration, every seed, no trajectories
    (the tables and figures are tune 0's); each logged into ``log_dir`` (``--logs all``; None:
    none)."""
    out = []
    for tune in extra_tunes():
        for t in tune_tables(tdefs, tune):
            for c in t.controllers_for("tuned"):
                for seed in range(seeds if t.noisy else 1):
                    out.append(Job(t.scenario(c, t.primary_configuration, "tuned", seed, duration, tune),
                                   (t.measure,), trajectory=False, log_dir=log_dir))
    return out


def judge(tdefs: Sequence[TableDef], results: dict[tuple, dict[str, Any]], tuned_primary: list[dict[str, Any]],
          *, seeds: int, duration: float | None) -> dict[str, dict[str, Any]]:
    """Each tuned claim (``tuned_primary``: tune 0's judgements) over every tune that counts for
    it: ``{claim id: {"tune_ids" (those counted), "left_out": [{"tune", "why"}], "left_out_text",
    "verdicts", "magnitudes", ..over_tunes (its "tunes": how many).., "magnitude", "comparisons":
    [{"ratios", "verdicts", "magnitudes", "ratio_min", "ratio_max"}]}}``; empty where there is no
    extra tune, None for a claim no tune counts for."""
    tunes = extra_tunes()
    if not tunes:
        return {}
    per_tune = {0: {j["id"]: j for j in tuned_primary}}
    for tune in tunes:
        table_json = {t.id: {"results": {t.primary_configuration: {"tuned": analysis.table_result(
            t, results, configuration=t.primary_configuration, gains="tuned", seeds=seeds, duration=duration,
            tune=tune)}}} for t in tune_tables(tdefs, tune)}
        per_tune[tune] = {j["id"]: j for j in analysis.judge_claims(table_json, which="primary", baseline="tuned")}
    claims = {c.id: c for c in CLAIMS}
    out: dict[str, dict[str, Any]] = {}
    for j in tuned_primary:
        cid = j["id"]
        gaps = {s: gap_text(s, claims[cid]) for s in (0, *tunes)}  # "" where the tune counts
        left_out = [{"tune": s, "why": why} for s, why in gaps.items() if why]
        counted = [s for s, why in gaps.items() if not why]
        if not counted:
            out[cid] = None
            continue
        judged = [per_tune[s][cid] for s in counted]
        verdicts = [b["verdict"] for b in judged]
        magnitudes = [b.get("magnitude") for b in judged]
        comps = []
        for k, _ in enumerate(j["comparisons"]):
            ratios = [b["comparisons"][k]["ratio"] for b in judged]
            known = [r for r in ratios if r is not None]
            comps.append({"ratios": ratios, "verdicts": [b["comparisons"][k]["verdict"] for b in judged],
                          "magnitudes": [b["comparisons"][k]["magnitude"] for b in judged],
                          "ratio_min": min(known) if known else None, "ratio_max": max(known) if known else None})
        out[cid] = {"tune_ids": counted, "left_out": left_out,
                    "left_out_text": "; ".join(f"tune {x['tune']} left out ({x['why']})" for x in left_out),
                    "verdicts": verdicts, "magnitudes": magnitudes, **over_tunes(verdicts),
                    "magnitude": over_tunes_magnitude(magnitudes), "comparisons": comps}
    return out

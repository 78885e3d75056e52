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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ipmj.experiments import analysis
from ipmj.experiments.runner import Job
from ipmj.experiments.tables import CLAIMS, TABLES, TableDef
from ipmj.experiments.verdicts import over_tunes, over_tunes_magnitude
from ipmj.gainsets import available_tunes

__all__ = ["claim_tables", "extra_tunes", "jobs", "judge"]


def extra_tunes() -> tuple[int, ...]:
    """The independent tunes besides tune 0."""
    return available_tunes()[1:]


def claim_tables(tdefs: Sequence[TableDef]) -> list[TableDef]:
    """The tables of ``tdefs`` some claim rests on (all of a claim's tables among them)."""
    ids = {t.id for t in tdefs}
    needed = {tid for c in CLAIMS if all(t in ids for t in c.tables) for tid in c.tables}
    return [t for t in tdefs if t.id in needed]


def jobs(tdefs: Sequence[TableDef], *, seeds: int, duration: float | None, log_dir: str | None = None) -> list[Job]:
    """The runs of every extra tune: each claim table's tuned controllers on its primary
    configuration, every seed, no trajectories (the tables and figures are tune 0's); each
    logged into ``log_dir`` (``--logs all``; None: none)."""
    out = []
    for tune in extra_tunes():
        for t in claim_tables(tdefs):
            for c in t.controllers_for("tuned"):
                for seed in range(seeds if t.noisy else 1):
                    out.append(Job(t.scenario(c, t.primary_configuration, "tuned", seed, duration, tune),
                                   (t.measure,), trajectory=False, log_dir=log_dir))
    return out


def _ratios(judged: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Per claim, its comparisons' ratios and verdicts (in order)."""
    return {j["id"]: [{"ratio": c["ratio"], "verdict": c["verdict"], "magnitude": c["magnitude"]}
                      for c in j["comparisons"]] for j in judged}


def judge(tdefs: Sequence[TableDef], results: dict[tuple, dict[str, Any]], tuned_primary: list[dict[str, Any]],
          *, seeds: int, duration: float | None) -> dict[str, dict[str, Any]]:
    """Each tuned claim (``tuned_primary``: tune 0's judgements) over every tune: ``{claim id:
    {"tune_ids", "verdicts", "magnitudes", ..over_tunes (its "tunes": how many).., "magnitude",
    "comparisons": [{"ratios", "verdicts", "magnitudes", "ratio_min", "ratio_max"}]}}``; empty where there is no extra tune."""
    tunes = extra_tunes()
    if not tunes:
        return {}
    per_tune = [tuned_primary]
    for tune in tunes:
        table_json = {t.id: {"results": {t.primary_configuration: {"tuned": analysis.table_result(
            t, results, configuration=t.primary_configuration, gains="tuned", seeds=seeds, duration=duration,
            tune=tune)}}} for t in claim_tables(tdefs)}
        per_tune.append(analysis.judge_claims(table_json, which="primary", baseline="tuned"))
    out: dict[str, dict[str, Any]] = {}
    by_tune = [{j["id"]: j for j in judged} for judged in per_tune]
    comps_by_tune = [_ratios(judged) for judged in per_tune]
    for j in tuned_primary:
        cid = j["id"]
        verdicts = [b[cid]["verdict"] for b in by_tune]
        magnitudes = [b[cid].get("magnitude") for b in by_tune]
        comps = []
        for k, _ in enumerate(j["comparisons"]):
            ratios = [c[cid][k]["ratio"] for c in comps_by_tune]
            known = [r for r in ratios if r is not None]
            comps.append({"ratios": ratios, "verdicts": [c[cid][k]["verdict"] for c in comps_by_tune],
                          "magnitudes": [c[cid][k]["magnitude"] for c in comps_by_tune],
                          "ratio_min": min(known) if known else None, "ratio_max": max(known) if known else None})
        out[cid] = {"tune_ids": [0, *tunes], "verdicts": verdicts, "magnitudes": magnitudes, **over_tunes(verdicts),
                    "magnitude": over_tunes_magnitude(magnitudes), "comparisons": comps}
    return out

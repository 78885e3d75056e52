"""A plug-in controller in the reproduction: ``ipmj reproduce --controller SPEC [--gains FILE]``.

The plug-in (``ipmj.gains.plugins``) is a row of every table the reproduction runs, on both
configurations, with the same seeds, horizons and actuator limit as the paper's controllers;
its gain set is ``tuned`` (its entry in ``--gains FILE``) or ``default`` (its own defaults).
The report then judges it, table by table on the configuration the table is judged on, against
each rival of ``RIVALS`` by the claims' rule (``ipmj.experiments.verdicts.decide``: paired 95%
intervals under noise, a resolution without) in each index the claims use (settling time and
overshoot): "SPEC settles faster than the tuned hybrid in Table VI: holds". The paper's own
claims stay about the hybrid and are unchanged.

How it plugs into ``ipmj.experiments.reproduce``: ``jobs`` join the plan; each table's results
gain ``ROW`` (``table_result``) per configuration, which the tables, their CSV and the response
figures show; ``judge`` gives results.json's ``plugin`` and ``render`` the report's section.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from ipmj.experiments import analysis
from ipmj.experiments.runner import Job
from ipmj.experiments.tables import CONFIGURATIONS, INDEX_KEYS, TableDef
from ipmj.experiments.verdicts import decide

__all__ = ["ROW", "RIVALS", "INDICES", "Row", "rows_for", "jobs", "table_result", "judge", "ratio_text",
           "comparison_table", "render"]

#: The key of the plug-in's row in a table's results (beside the gain sets).
ROW = "plugin"


class Row(NamedTuple):
    """A row the reproduction adds to every table: its key in a table's results (``ROW`` for
    ``--controller``'s, the name of one of ipmj's own ``BEYOND_PAPER`` controllers for that),
    the spec it runs, its gain set (``default`` or ``tuned``) and the ``(task, configuration)``
    pairs it runs ``default`` instead, where the tuned-gains file has none for them."""

    key: str
    spec: str
    gains: str
    untuned: frozenset = frozenset()

    def gains_for(self, task: str, configuration: str) -> str:
        """The gain set of the row's runs of ``task`` on ``configuration``."""
        return "default" if (task, configuration) in self.untuned else self.gains


def rows_for(controller: str | None, gains: str, problems: Sequence[tuple[str, str]]) -> list[Row]:
    """The extra rows of a reproduction: each of ipmj's own ``BEYOND_PAPER`` controllers, with
    its tuned gains for each ``(task, configuration)`` of ``problems`` the tuned-gains file has
    (its defaults for the others: ``Row.untuned``, and ``ipmj reproduce`` says so), then
    ``controller``'s (a plug-in spec, None: none) with ``gains``; ``controller`` naming one of
    ipmj's own sets that row's gains instead."""
    from ipmj.gains.sets import BEYOND_PAPER, has_plugin_gains

    out = []
    for spec in BEYOND_PAPER:
        if controller == spec:
            out.append(Row(spec, spec, gains))
            continue
        untuned = frozenset(p for p in dict.fromkeys(problems) if not has_plugin_gains(spec, p[1], p[0]))
        if untuned:
            print(f"ipmj reproduce: note: the tuned gains have no {spec} for "
                  f"{', '.join(f'{c} {t}' for t, c in sorted(untuned))}: it runs its default gains there",
                  file=sys.stderr)
        out.append(Row(spec, spec, "tuned", untuned))
    if controller is not None and controller not in BEYOND_PAPER:
        out.append(Row(ROW, controller, gains))
    return out
#: What the plug-in is judged against: (controller, gain set).
RIVALS = (("hybrid", "tuned"), ("lqr", "tuned"), ("pid", "tuned"), ("lqr", "design"))
#: The indices it is judged in, and the claimed direction in words.
INDICES = {"settling_time": "settles faster than", "overshoot_pct": "overshoots less than"}


def jobs(tdefs: Sequence[TableDef], row: Row, *, seeds: int, duration: float | None,
         log_dir: str | None, all_logs: bool = False) -> list[Job]:
    """The runs of ``row``: each table's cells on both configurations, as ``reproduce.plan``
    makes the paper's controllers' (the same logs rule)."""
    out = []
    for t in tdefs:
        for conf in CONFIGURATIONS:
            for seed in range(seeds if t.noisy else 1):
                s = t.scenario(row.spec, conf, row.gains_for(t.task, conf), seed, duration)
                out.append(Job(s, (t.measure,), trajectory=seed == 0, log_dir=log_dir,
                               log_always=all_logs or seed == 0))
    return out


def table_result(tdef: TableDef, results: Mapping[tuple, dict[str, Any]], spec: str, gains: str, *,
                 configuration: str, seeds: int, duration: float | None) -> dict[str, Any]:
    """The plug-in's row of ``tdef`` on ``configuration`` (``analysis.table_result``'s form)."""
    return analysis.table_result(tdef, dict(results), configuration=configuration, gains=gains, seeds=seeds,
                                 duration=duration, controllers=(spec,))


def _rival_name(controller: str, gains: str) -> str:
    return f"the {gains} {controller.upper() if controller in ('lqr', 'pid') else controller}"


def judge(table_json: Mapping[str, Mapping[str, Any]], spec: str, gains: str, *, row: str = ROW,
          rivals: Sequence[tuple[str, str]] = RIVALS) -> dict[str, Any]:
    """Every comparison of the plug-in (its results under key ``row``) with ``rivals`` on each
    table's primary configuration, in each of ``INDICES`` the table reports: ``{"spec",
    "gains", "row", "comparisons": [...]}``, each comparison ``decide``'s result with ``table``,
    ``index``, ``rival``, ``rival_gains``, ``configuration``, ``claim`` (the sentence judged) and
    ``sides``."""
    from ipmj.experiments.tables import TABLES

    comparisons = []
    for tid, tj in table_json.items():
        tdef = TABLES[tid]
        conf = tdef.primary_configuration
        res = tj["results"][conf]
        if row not in res:
            continue
        mine = res[row]["controllers"][spec]
        for index, words in INDICES.items():
            if {v: k for k, v in INDEX_KEYS.items()}[index] not in tdef.paper_indices:
                continue
            for rival, rival_gains in rivals:
                theirs = res.get(rival_gains, {}).get("controllers", {}).get(rival)
                if theirs is None:
                    continue
                d = decide(analysis.outcomes(tdef, mine, index), analysis.outcomes(tdef, theirs, index),
                           index=index, noisy=tdef.noisy)
                comparisons.append({
                    "table": tid, "index": index, "rival": rival, "rival_gains": rival_gains, "configuration": conf,
                    "claim": f"{spec} {words} {_rival_name(rival, rival_gains)} in Table {tid}", **d,
                    "sides": f"{analysis.says(tdef, spec, mine, index)}; {analysis.says(tdef, rival, theirs, index)}",
                })
    return {"spec": spec, "gains": gains, "row": row, "comparisons": comparisons}


def ratio_text(c: Mapping[str, Any]) -> str:
    if c.get("ratio") is None:
        return "—"
    text = f"{c['ratio']:.3f}"
    if c.get("ratio_low") is not None and c.get("ratio_high") is not None:
        text += f" [{c['ratio_low']:.3f}, {c['ratio_high']:.3f}]"
    return text


def render(doc: Mapping[str, Any] | None) -> list[str]:
    """The report's section on the plug-in (markdown lines); none without one."""
    if not doc:
        return []
    comps = doc["comparisons"]
    counts = {v: sum(c["verdict"] == v for c in comps) for v in ("holds", "does not hold", "inconclusive")}
    lines = [f"## Your controller: `{doc['spec']}`", "",
             f"`{doc['spec']}` ({doc['gains']} gains) ran every table above with the same seeds, horizons and "
             "actuator limit as the paper's controllers; its rows are in the tables (gains "
             f"`{doc['gains']}`). Here it is judged on each table's primary configuration against the tuned "
             "hybrid, LQR and PID and the design LQR by the claims' rule (paired 95% intervals under noise, "
             "a resolution of 2 ms and 0.1 percentage point without); ratio: ours/theirs, with its interval under "
             "noise. The paper's claims above are unchanged.", "",
             f"{counts['holds']} hold, {counts['does not hold']} do not hold, {counts['inconclusive']} inconclusive, "
             f"of {len(comps)}.", ""]
    return lines + comparison_table(comps)


def comparison_table(comps: Sequence[Mapping[str, Any]]) -> list[str]:
    """The markdown table of ``judge``'s comparisons: claim, verdict, ratio and why."""
    lines = ["| claim | verdict | ratio | why |", "|---|---|---|---|"]
    for c in comps:
        why = "; ".join(x for x in (c["sides"], c.get("why") or "") if x)
        lines.append(f"| {c['claim']} | **{c['verdict']}** | {ratio_text(c)} | {why} |")
    return lines

"""The report's readings of the paper: the extra runs, the verdicts under each, the section.

Where the paper is ambiguous and the choice can decide a verdict (``ipmj.paper.readings``), the
reproduction runs each reading beside the default and says, claim by claim, whether the
verdict changes. Scope: the ``paper`` gain set (readings are of the paper's numbers) on each
table's primary configuration (where its claims are judged), for the controllers of the
table that the reading applies to; the other controllers of the table keep their as-built
runs (a reading of Table II does not touch the LQR column).

How it plugs into ``ipmj.experiments.reproduce``:

1. ``jobs(tdefs, seeds=..., duration=..., log_dir=...)`` are added to the plan's jobs;
2. after the runs, ``judge(tdefs, results, seeds=..., duration=...)`` gives the claims under
   every reading (``analysis.table_result`` and ``analysis.judge_claims`` on the table
   results with the reading's runs in the affected cells), ``adaptation_extents(duration,
   task_configurations(tdefs))``
   how far the MIT rule moves the adaptive parameters under each reading, and
   ``section(claims, extents)`` the JSON document's ``readings``;
3. ``render(doc["readings"])`` is the report's markdown section "## Readings of the paper".

The claims are plain dicts ``{"id", "verdict", "why", ...}`` (what ``judge_claims`` returns),
so the section only compares verdict words, whatever they are.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ipmj.experiments import analysis
from ipmj.experiments.runner import Job
from ipmj.experiments.tables import TableDef
from ipmj.paper.readings import DEFAULT_READING, READINGS, reading as get_reading
from ipmj.runs.scenario import Scenario

__all__ = ["GAINS", "ADAPTIVE_FAMILIES", "other_readings", "affected_controllers", "scenarios", "jobs",
           "table_results", "judge", "task_configurations", "adaptation_extents", "facts", "section", "render",
           "cart_loop_matrix"]

#: The gain set the readings are run with.
GAINS = "paper"
#: Families with an MIT-rule adaptive part, whose parameter movement the section reports.
ADAPTIVE_FAMILIES = ("mrac", "hybrid")
_PARAMETERS = ("theta1", "theta2", "theta3", "theta_fb")


def other_readings() -> tuple[str, ...]:
    """The readings other than the default, in ``READINGS`` order."""
    return tuple(name for name in READINGS if name != DEFAULT_READING)


def affected_controllers(tdef: TableDef, name: str) -> tuple[str, ...]:
    """The controllers of ``tdef`` whose runs reading ``name`` changes (none for the default
    or for a table the reading cannot affect)."""
    r = get_reading(name)
    if name == DEFAULT_READING or tdef.id not in r.tables:
        return ()
    return tuple(c for c in tdef.controllers if r.applies(controller=c, task=tdef.task, gains=GAINS))


def _cells(tdef: TableDef, name: str, seeds: int, duration: float | None):
    """``(as-built scenario, the reading's scenario)`` of every affected cell and seed."""
    conf = tdef.primary_configuration
    for c in affected_controllers(tdef, name):
        for seed in range(seeds if tdef.noisy else 1):
            s = tdef.scenario(c, conf, GAINS, seed, duration)
            yield s, dataclasses.replace(s, reading=name)


def scenarios(tdefs: Sequence[TableDef], *, seeds: int, duration: float | None) -> list[Scenario]:
    """Every extra run the readings need (distinct, in a fixed order)."""
    out: dict[tuple, Scenario] = {}
    for name in other_readings():
        for t in tdefs:
            for _, s in _cells(t, name, seeds, duration):
                out.setdefault(s.key, s)
    return list(out.values())


def jobs(tdefs: Sequence[TableDef], *, seeds: int, duration: float | None, log_dir: str | None = None,
         all_logs: bool = False) -> list[Job]:
    """The extra runs as the reproduction's jobs, each with its tables' measures; with a
    ``log_dir``, logged as the plan's jobs are (``reproduce.plan``): noise seed 0 and every run
    that did not complete, or every one with ``all_logs``; each reading's cell is a cell of the
    rule (``tables.LOG_RULES``), so the reproduction keeps seed 0's log and the lowest seed's of
    those that did not complete."""
    measures: dict[tuple, list[str]] = {}
    for name in other_readings():
        for t in tdefs:
            for _, s in _cells(t, name, seeds, duration):
                measures.setdefault(s.key, [])
                if t.measure not in measures[s.key]:
                    measures[s.key].append(t.measure)
    return [Job(s, tuple(measures[s.key]), trajectory=False, log_dir=log_dir, log_always=all_logs or s.seed == 0)
            for s in scenarios(tdefs, seeds=seeds, duration=duration)]


def table_results(tdefs: Sequence[TableDef], results: Mapping[tuple, dict[str, Any]], name: str, *,
                  seeds: int, duration: float | None) -> dict[str, dict[str, Any]]:
    """``{table id: {"results": {primary configuration: {GAINS: table_result}}}}`` under reading
    ``name``: the as-built results with the reading's runs in the cells it affects (a run
    missing from ``results`` is a cell not run)."""
    swapped = dict(results)
    for t in tdefs:
        for asbuilt, s in _cells(t, name, seeds, duration):
            if s.key in results:
                swapped[asbuilt.key] = results[s.key]
            else:
                swapped.pop(asbuilt.key, None)
    out = {}
    for t in tdefs:
        conf = t.primary_configuration
        out[t.id] = {"results": {conf: {GAINS: analysis.table_result(
            t, swapped, configuration=conf, gains=GAINS, seeds=seeds, duration=duration)}}}
    return out


def judge(tdefs: Sequence[TableDef], results: Mapping[tuple, dict[str, Any]], *, seeds: int,
          duration: float | None) -> dict[str, list[dict[str, Any]]]:
    """The claims (``analysis.judge_claims``, primary configuration, ``GAINS``) under every
    reading, the default first: reading name -> list of claim dicts."""
    return {name: analysis.judge_claims(table_results(tdefs, results, name, seeds=seeds, duration=duration),
                                        which="primary", baseline="paper")
            for name in READINGS}


# --- how far the adaptation moves ---------------------------------------------------------


def _extent(run: Any) -> dict[str, Any]:
    """Largest ``|theta - 1|`` of each adaptive parameter over the run (all adaptive loops)."""
    per: dict[str, float] = {}
    for n in run.internal_names:
        p = next((p for p in _PARAMETERS if n.endswith("_" + p)), None)
        if p is not None:
            v = np.asarray(run.signal(n), dtype=float)
            v = v[np.isfinite(v)]
            change = float(np.max(np.abs(v - 1.0))) if v.size else math.nan
            per[p] = max(per.get(p, 0.0), change)
    return {"max_change": max(per.values()) if per else None, "parameters": per}


def task_configurations(tdefs: Sequence[TableDef]) -> tuple[tuple[str, str], ...]:
    """``(task, primary configuration)`` of ``tdefs``, each once, in order."""
    return tuple(dict.fromkeys((t.task, t.primary_configuration) for t in tdefs))


def adaptation_extents(duration: float | None = None,
                       tasks: Sequence[tuple[str, str]] = (("position", "hanging"), ("velocity", "hanging"),
                                                           ("balance", "upright"))) -> list[dict[str, Any]]:
    """How far the MIT rule moves the adaptive parameters (they start at 1): one nominal run,
    ``GAINS``, per adaptive family, (task, configuration) of ``tasks`` (default: each task on
    its section's primary configuration; ``task_configurations``) and reading that applies. Rows ``{"controller",
    "task", "configuration", "reading", "status", "end_time", "horizon", "max_change",
    "parameters": {theta1..theta_fb: max |theta - 1|}}``. A handful of native runs (a few s)."""
    from ipmj.runs.scenario import run_scenario

    rows = []
    for task, conf in tasks:
        for c in ADAPTIVE_FAMILIES:
            for name, r in READINGS.items():
                if not r.applies(controller=c, task=task, gains=GAINS):
                    continue
                s = Scenario(controller=c, task=task, condition="nominal", configuration=conf, gains=GAINS,
                             duration=duration, reading=name)
                run = run_scenario(s)
                rows.append({"controller": c, "task": task, "configuration": conf, "reading": name,
                             "status": run.status, "end_time": float(run.end_time), "horizon": s.horizon,
                             **_extent(run)})
    return rows


# --- the section --------------------------------------------------------------------------


def section(claims: Mapping[str, Sequence[Mapping[str, Any]]],
            extents: Sequence[Mapping[str, Any]] = ()) -> dict[str, Any]:
    """The JSON document's ``readings``: per other reading, what it changes, the tables it
    can affect, and for each claim on those tables the verdict before (the default reading)
    and after. ``claims``: reading name -> claim dicts (``{"id", "verdict", "why", ...}``);
    ``extents``: ``adaptation_extents``' rows."""
    before = {c["id"]: c for c in claims.get(DEFAULT_READING, ())}
    out = []
    for name in other_readings():
        r = get_reading(name)
        after = {c["id"]: c for c in claims.get(name, ())}
        rows = []
        for cid, b in before.items():
            a = after.get(cid)
            if a is None or not set(b.get("tables", ())) & set(r.tables):
                continue
            rows.append({"id": cid, "before": b["verdict"], "after": a["verdict"],
                         "changed": b["verdict"] != a["verdict"], "why_before": b.get("why", ""),
                         "why_after": a.get("why", "")})
        out.append({"name": name, "changes": r.changes, "tables": list(r.tables),
                    "controllers": list(r.families), "facts": facts(name), "claims": rows,
                    "changed": sum(1 for x in rows if x["changed"])})
    return {"default": DEFAULT_READING, "default_changes": get_reading(DEFAULT_READING).changes,
            "gains": GAINS, "configuration": "each table's primary configuration",
            "readings": out, "adaptation": [dict(e) for e in extents]}


def facts(name: str) -> list[str]:
    """What decides reading ``name``'s effect, computed (sentences for the report)."""
    if name == "table2-velocity-loop":
        from ipmj.paper import printed as paper
        from ipmj.plant.parameters import TABLE_I

        rows = paper.PID_TABLE_II
        p, v, mass = rows["position"], rows["velocity"], TABLE_I.M + TABLE_I.m
        alone = float(np.max(np.linalg.eigvals(cart_loop_matrix({"position": p})).real))
        both = float(np.max(np.linalg.eigvals(cart_loop_matrix(dict(rows))).real))
        return [
            f"Hanging, linearised, 10 ms derivative filter: the Position row alone leaves a closed-loop "
            f"eigenvalue at real part {alone:+.4f} 1/s (unstable); with the Velocity row summed the largest "
            f"real part is {both:+.4f} 1/s (stable).",
            f"Low-frequency Routh condition (cart and bob as one mass): Kp Kd = {p['kp'] * p['kd']:g} < "
            f"(M+m) Ki = {mass * p['ki']:g} alone; (Kd + Kp_v)(Kp + Ki_v) = "
            f"{(p['kd'] + v['kp']) * (p['kp'] + v['ki']):g} > (M+m+Kd_v) Ki = {(mass + v['kd']) * p['ki']:g} summed.",
        ]
    if name == "mit-unnormalised":
        from ipmj.controllers.mrac import DEFAULTS

        alpha = DEFAULTS.normalisation_constant
        return [f"The normaliser alpha + y_m^2 + phi^2 is {alpha + 2 * 0.3 ** 2:g} at rest on a 0.3 step and "
                f"{alpha:g} at rest at 0: with the same gains the printed rule adapts "
                f"{1 / (alpha + 2 * 0.3 ** 2):.1f} to {1 / alpha:.0f} times slower there."]
    return []


def _pct(v: Any) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f}%"


def render(doc: Mapping[str, Any] | None) -> str:
    """The markdown section "## Readings of the paper" of ``section``'s document ('' for None)."""
    if not doc:
        return ""
    lines = ["## Readings of the paper", "",
             f"Where the paper is ambiguous and the choice can decide a verdict, each reading is run beside "
             f"the default (`{doc['default']}`: {doc['default_changes']}), with the {doc['gains']} gains on "
             f"{doc['configuration']}; the cells a reading does not touch keep their runs. "
             "`ipmj run --reading NAME` runs one (ipmj/paper/readings.py, docs/design.md).", ""]
    for r in doc["readings"]:
        lines += [f"### `{r['name']}`", "", f"Changes: {r['changes']} ({', '.join(r['controllers'])}; "
                  f"tables {', '.join(r['tables'])}).", ""]
        lines += [f"- {f}" for f in r.get("facts", ())] + ([""] if r.get("facts") else [])
        if not r["claims"]:
            lines += ["No claim judged here rests on those tables.", ""]
            continue
        lines.append(f"Verdicts changed: {r['changed']} of {len(r['claims'])}.")
        lines += ["", "| claim | as built | under this reading | why (under this reading) |", "|---|---|---|---|"]
        for c in r["claims"]:
            after = f"**{c['after']}**" if c["changed"] else c["after"]
            lines.append(f"| {c['id']} | {c['before']} | {after} | {c['why_after'].replace('|', '/')} |")
        lines.append("")
    if doc.get("adaptation"):
        lines += ["### How far the adaptation moves", "",
                  "Largest |theta - 1| of the MIT-rule parameters (they start at 1) over one nominal run.", "",
                  "| controller | task | configuration | reading | run | theta1 | theta2 | theta3 | theta_fb |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for e in doc["adaptation"]:
            run = "completed" if e["status"] == "completed" else f"{e['status']} at {e['end_time']:.2f} s"
            p = e["parameters"]
            lines.append(f"| {e['controller']} | {e['task']} | {e['configuration']} | {e['reading']} | "
                         f"{run} ({e['horizon']:g} s) | " + " | ".join(_pct(p.get(k)) for k in _PARAMETERS) + " |")
        lines.append("")
    return "\n".join(lines) + "\n"


# --- the cart loops, linearised -----------------------------------------------------------


def cart_loop_matrix(loops: Mapping[str, Mapping[str, float]], *, params: Any = None,
                     configuration: str = "hanging", filter_time: float | None = None) -> np.ndarray:
    """Closed-loop state matrix of PID loops on the cart around the linearised plant.

    ``loops``: ``{"position": {"kp", "ki", "kd"}}`` and optionally ``"velocity"`` (Table II's
    rows), summed with the configuration's loop sign, references 0, each derivative through
    the first-order filter ``s / (filter_time s + 1)`` (default: the PID's, 10 ms). State
    ``[theta, theta_dot, x, x_dot, integral of the position error, position filter state,
    velocity filter state]`` (the last only with a velocity loop). The velocity loop's integral
    of ``-x_dot`` is ``-x`` from rest, so it is not a state of its own (it would add an
    eigenvalue 0 of the invariant ``integral + x``). Returns (n, n), 1/s.
    """
    from ipmj.controllers.pid import DERIVATIVE_FILTER_TIME, loop_sign
    from ipmj.plant.equations import linearise
    from ipmj.plant.parameters import TABLE_I

    lin = linearise(TABLE_I if params is None else params, configuration)
    tf = DERIVATIVE_FILTER_TIME if filter_time is None else float(filter_time)
    if not tf > 0:
        raise ValueError(f"filter_time must be > 0 s, got {filter_time!r}")
    unknown = set(loops) - {"position", "velocity"}
    if "position" not in loops or unknown:
        raise ValueError(f"loops must have position and may have velocity; got {sorted(loops)}")
    velocity = "velocity" in loops
    n = 7 if velocity else 6
    sign = loop_sign(configuration)
    a = np.zeros((n, n))
    a[:4, :4] = lin.A
    # u = sign * (c . z): each loop's force as a row over the state.
    c = np.zeros(n)
    p = loops["position"]
    e_x = np.zeros(n)
    e_x[2] = -1.0                                   # position error, reference 0
    c += p["kp"] * e_x + p["kd"] / tf * e_x
    c[4] += p["ki"]
    c[5] -= p["kd"] / tf
    a[4] = e_x                                      # integral' = e
    a[5] = (e_x - np.eye(n)[5]) / tf                # w' = (e - w) / tf
    if velocity:
        v = loops["velocity"]
        e_v = np.zeros(n)
        e_v[3] = -1.0                               # speed error, reference 0
        c += v["kp"] * e_v + v["kd"] / tf * e_v
        c[2] -= v["ki"]                             # its integral, -x
        c[6] -= v["kd"] / tf
        a[6] = (e_v - np.eye(n)[6]) / tf
    b = lin.B.reshape(-1)
    a[:4] += sign * np.outer(b, c)
    return a

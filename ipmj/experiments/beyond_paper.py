"""The report's section "Beyond the paper: MPC": ipmj's MPC against the tuned hybrid and the floor.

The MPC (``ipmj.mpc``, ``ipmj.gains.sets.BEYOND_PAPER``) runs every table as a row of its own
(``plugin_rows.Row`` ``mpc``: the same seeds, horizons and actuator limit as the paper's
controllers, its tuned gains from the shipped file). The section shows, per table on its
primary configuration, the MPC's settling time beside the tuned hybrid's and the table's
time-optimal bound (``ipmj.bounds``), their ratio, and the horizon and period the MPC ran;
whether Tables ``GOAL_TABLES`` settle within ``GOAL_RATIO`` times the bound (issue 34's goal),
and what the MPC reaches there tuned for settling alone (``ipmj.mpc.settling_floor``);
then the claims' rule (``plugin_rows.judge``: paired 95% intervals under noise, a resolution
without) on the MPC against the tuned hybrid first, then the tuned LQR and PID and the design
LQR. None of it is part of the paper's claims.

``limit_render`` is the section "Beyond the paper: at the physical limit": where the
reproduction ran the trajectory tracker (``ipmj.trajectory``), each controller's settling time
over each table's bound, the tracker's margin, and issue 46's goals.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ipmj.experiments import plugin_rows
from ipmj.experiments.tables import TABLES

__all__ = ["SPEC", "GOAL_TABLES", "GOAL_RATIO", "planning", "goal", "floor_lines", "render", "TRAJECTORY",
           "LIMIT_GOAL", "LIMIT_NOISE_GOAL", "limit_render"]

#: The controller this section is about (its row's key in a table's results, too).
SPEC = "mpc"
#: The tables whose settling the goal is about (VI.A's nominal position step, VI.B's nominal
#: balance), and the goal: at most this many times their time-optimal bound.
GOAL_TABLES = ("IV", "X")
GOAL_RATIO = 1.15


def planning(gains: str, configuration: str, task: str) -> dict[str, Any]:
    """The MPC's gains of a table's run (``gains``: ``tuned`` or ``default``), with its
    lookahead ``horizon * period_ticks`` ms as ``lookahead_s``."""
    from ipmj.gains.sets import plugin_gains
    from ipmj.mpc.plugin import DEFAULTS

    g = {**DEFAULTS, **(plugin_gains(SPEC, configuration, task) if gains == "tuned" else {})}
    return {**g, "horizon": int(g["horizon"]), "period_ticks": int(g["period_ticks"]),
            "lookahead_s": int(g["horizon"]) * int(g["period_ticks"]) * 1e-3}


def _rows(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per table with the MPC's row: its settling time, the tuned hybrid's, the bound, planning."""
    out = []
    for tid, tj in doc["tables"].items():
        tdef = TABLES[tid]
        res = tj["results"][tdef.primary_configuration]
        if SPEC not in res:
            continue
        mine, gains = res[SPEC]["controllers"][SPEC], res[SPEC]["gains"]
        hybrid = res.get("tuned", {}).get("controllers", {}).get("hybrid")
        bound = (tj.get("bound") or {}).get("settling_time")
        ts = mine["ours"]["settling_time"] if mine["settled"] else None
        out.append({"table": tid, "configuration": tdef.primary_configuration, "task": tdef.task,
                    "mpc_s": ts, "mpc_text": mine["text"]["settling_time"],
                    "hybrid_s": hybrid["ours"]["settling_time"] if hybrid and hybrid["settled"] else None,
                    "hybrid_text": hybrid["text"]["settling_time"] if hybrid else "—",
                    "bound_s": bound, "ratio": ts / bound if ts is not None and bound else None,
                    "gains": gains, "planning": planning(gains, tdef.primary_configuration, tdef.task)})
    return out


def goal(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Tables ``GOAL_TABLES`` the reproduction ran: ``{"table", "ratio", "met"}`` (``met`` None
    where the MPC did not settle or the table has no bound)."""
    return [{"table": r["table"], "ratio": r["ratio"],
             "met": None if r["ratio"] is None else r["ratio"] <= GOAL_RATIO}
            for r in _rows(doc) if r["table"] in GOAL_TABLES]


def floor_lines(floor: Mapping[str, Any] | None) -> list[str]:
    """The goal's other half: what the MPC reaches on each goal table when tuned for its
    settling time alone (``floor``: results.json's ``mpc_settling_floor``, the shipped
    ``ipmj.mpc.settling_floor.load()``); none without it."""
    if not floor:
        return []
    parts = []
    for r in floor["results"]:
        if r["table"] in GOAL_TABLES:
            parts.append(f"Table {r['table']}: never settled" if r["best_s"] is None else
                         f"Table {r['table']}: {r['best_s']:.3f} s, {r['best_ratio']:.2f} times the bound "
                         f"({r['best_gains']['horizon']} steps of {r['best_gains']['period_ticks']} ms)")
    return ["", "Tuned for the nominal settling time alone (its only cost, over a wider box; not a shipped "
            f"gain set: `{floor['command']}`, {floor['date']}): " + "; ".join(parts) + ". Where that reaches "
            f"{GOAL_RATIO:g} and the shared tune does not, the tuning cost (overshoot, ITAE, noise, a heavier "
            "cart) is what misses the goal, not the formulation."]


def _untuned_text(untuned: list[dict[str, str]]) -> str:
    if not untuned:
        return ""
    which = ", ".join(f"{u['configuration']} {u['task']}" for u in untuned)
    return (f" The tuned-gains file has no MPC gains for {which}: those runs use its default gains "
            "(the rows say which).")


def _s(x: float | None, text: str = "—") -> str:
    return text if x is None else f"{x:.3f}"


def render(doc: Mapping[str, Any]) -> list[str]:
    """The section's markdown lines; none where the reproduction ran no MPC row."""
    judged = doc.get(SPEC)
    if not judged:
        return []
    rows = _rows(doc)
    lines = [
        "## Beyond the paper: MPC", "",
        f"ipmj's linear MPC (`ipmj.mpc`: a condensed QP over the horizon on the zero-order-hold linearisation, "
        f"the 20 N force box as its constraint, integral action, a terminal cost from the discrete Riccati "
        f"equation; docs/controllers.md) ran every table with {judged['gains']} gains, beside the paper's "
        "controllers and under the same seeds, horizons and actuator limit. It plans with the limit the others "
        "only meet by saturation. It is not part of the paper's claims."
        + _untuned_text(doc.get("meta", {}).get(SPEC, {}).get("untuned") or []), "",
        "| table | configuration | MPC gains | MPC Ts (s) | tuned hybrid Ts (s) | time-optimal bound (s) "
        "| MPC / bound | horizon (steps) | period (ms) | lookahead (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p = r["planning"]
        ratio = "—" if r["ratio"] is None else f"{r['ratio']:.2f}"
        lines.append(f"| {r['table']} | {r['configuration']} | {r['gains']} | {_s(r['mpc_s'], r['mpc_text'])} | "
                     f"{_s(r['hybrid_s'], r['hybrid_text'])} | {_s(r['bound_s'])} | {ratio} | {p['horizon']} | "
                     f"{p['period_ticks']} | {p['lookahead_s']:.3f} |")
    lines += ["", "Settling times are noise seed 0's on a disturbance table (the table above gives the mean over "
              "the seeds). Tables without a bound have none to divide by (the physical limit's section says why)."]
    reached = goal(doc)
    if reached:
        parts = []
        for g in reached:
            if g["met"] is None:
                parts.append(f"Table {g['table']}: not measured (no settling time or no bound)")
            else:
                parts.append(f"Table {g['table']}: {g['ratio']:.2f} times the bound, "
                             f"{'within' if g['met'] else 'not within'} {GOAL_RATIO:g}")
        lines += ["", f"Goal (issue 34): the tuned MPC settles Tables {' and '.join(GOAL_TABLES)} within "
                  f"{GOAL_RATIO:g} times the time-optimal bound. Reached: " + "; ".join(parts) + "."]
        lines += floor_lines(doc.get("mpc_settling_floor"))
    comps = sorted(judged["comparisons"], key=lambda c: (c["rival"] != "hybrid", c["rival"], c["rival_gains"]))
    vs_hybrid = [c for c in comps if c["rival"] == "hybrid"]
    counts = {v: sum(c["verdict"] == v for c in vs_hybrid) for v in ("holds", "does not hold", "inconclusive")}
    lines += ["", "Judged by the claims' rule (paired 95% intervals under noise, a resolution of 2 ms and 0.1 "
              "percentage point without) on each table's primary configuration; ratio: the MPC's over its "
              f"rival's. Against the tuned hybrid: {counts['holds']} hold, {counts['does not hold']} do not hold, "
              f"{counts['inconclusive']} inconclusive, of {len(vs_hybrid)}; the tuned LQR and PID and the design "
              "LQR follow.", ""]
    return lines + plugin_rows.comparison_table(comps)


#: The trajectory tracker (``ipmj.trajectory``): its row's key where it is one of ipmj's own,
#: or the plug-in row's spec under ``ipmj reproduce --controller trajectory``.
TRAJECTORY = "trajectory"
#: Issue 46's goals: nominal settling within this many times the bound, and the mean under
#: noise within ``LIMIT_NOISE_GOAL`` times the noise-free one.
LIMIT_GOAL, LIMIT_NOISE_GOAL = 1.05, 1.15


def _entry_of(res: Mapping[str, Any], key: str, spec: str) -> Mapping[str, Any] | None:
    row = res.get(key)
    return None if not row else row.get("controllers", {}).get(spec)


def _mean_ts(entry: Mapping[str, Any] | None, noisy: bool) -> tuple[float | None, str]:
    """``(Ts, text)``: the mean over the seeds that settled on a noisy table, else the run's;
    the text says how many fell or did not settle."""
    if entry is None:
        return None, "—"
    if noisy and entry.get("seeds"):
        s = entry["seeds"]
        ix = (s.get("indices") or {}).get("settling_time")
        lost = s.get("fell", 0) + s.get("not_settled", 0) + s.get("errors", 0)
        note = f" ({s['fell']} fell)" if s.get("fell") else (f" ({lost} of {s['k']} not settled)" if lost else "")
        return (None, "—" + note) if not ix else (ix["mean"], f"{ix['mean']:.3f}{note}")
    if entry.get("settled"):
        return entry["ours"]["settling_time"], f"{entry['ours']['settling_time']:.3f}"
    return None, entry.get("status_text") or entry.get("status") or "—"


def limit_render(doc: Mapping[str, Any]) -> list[str]:
    """``## Beyond the paper: at the physical limit``: per table with a bound, each controller's
    settling time over the time-optimal bound (the tuned families, the MPC, the trajectory
    tracker; a noisy table's mean over its seeds against its noise-free bound), the tracker's
    margin and issue 46's goals; none where the reproduction ran no trajectory row."""
    from ipmj.experiments.plugin_rows import ROW

    key = TRAJECTORY if doc.get(TRAJECTORY) else ROW if (doc.get(ROW) or {}).get("spec") == TRAJECTORY else None
    if key is None:
        return []
    gains = doc[key]["gains"]
    rows, goals = [], []
    for tid, tj in doc["tables"].items():
        bound = (tj.get("bound") or {}).get("settling_time")
        if not bound:
            continue
        tdef = TABLES[tid]
        conf = tdef.primary_configuration
        res = tj["results"][conf]
        cells = []
        for label, entry in [(f, _entry_of(res, "tuned", f)) for f in ("hybrid", "lqr", "pid")] + [
                ("MPC", _entry_of(res, SPEC, SPEC)), ("trajectory", _entry_of(res, key, TRAJECTORY))]:
            ts, text = _mean_ts(entry, tdef.noisy)
            cells.append(f"{text} ({ts / bound:.2f}x)" if ts is not None else text)
        ts, _ = _mean_ts(_entry_of(res, key, TRAJECTORY), tdef.noisy)
        if tdef.condition in ("nominal", "disturbance") and tdef.measure in ("cart position", "cart velocity"):
            limit = LIMIT_NOISE_GOAL if tdef.noisy else LIMIT_GOAL
            goals.append(f"Table {tid} {ts / bound:.2f}x ({'within' if ts / bound <= limit else 'not within'} "
                         f"{limit:g})" if ts is not None else f"Table {tid}: not settled")
        margin = _margin(gains, conf, tdef.task)
        rows.append(f"| {tid} | {tdef.task}, {conf}, {tdef.condition} | {bound:.3f} | " + " | ".join(cells)
                    + f" | {margin} |")
    if not rows:
        return []
    return ["## Beyond the paper: at the physical limit", "",
            "Each controller's settling time over the table's time-optimal bound (`ipmj.bounds`; a noisy table's "
            "mean over its seeds that settled, against its noise-free plant's bound). The trajectory tracker "
            f"(`ipmj.trajectory`, {gains} gains) plans that optimal motion on the nominal plant at `F_max - "
            "margin` and follows it with a time-varying LQR (docs/controllers.md): the margin is the force left "
            "to the feedback, paid for in settling time on the nominal plant.", "",
            "| table | task, configuration, condition | bound (s) | tuned hybrid | tuned LQR | tuned PID | MPC | "
            "trajectory | its margin (N) |", "|---|---|---|---|---|---|---|---|---|", *rows, "",
            f"Goals (issue 46): nominal within {LIMIT_GOAL:g} times the bound, the mean under noise within "
            f"{LIMIT_NOISE_GOAL:g}, no falls. Reached: " + "; ".join(goals) + "."]


def _margin(gains: str, configuration: str, task: str) -> str:
    """The tracker's margin (N) in a table's runs: its tuned gains', else its default."""
    from ipmj.gains.sets import has_plugin_gains, plugin_gains
    from ipmj.trajectory.plugin import DEFAULTS

    g = dict(DEFAULTS[configuration])
    if gains == "tuned" and has_plugin_gains(TRAJECTORY, configuration, task):
        g.update(plugin_gains(TRAJECTORY, configuration, task))
    return f"{g['margin']:g}"

"""The physical limit in the report (issue 33): each table's time-optimal row, every
controller's settling time divided by it, and each claim's size judged for feasibility.

``table_bounds`` gives each table of the reproduction its bound in its primary configuration
(``ipmj.bounds.cache``: the table's task and plant under the reproduction's limit; a noisy
table's is its noise-free plant's; a table of the pendulum angle has none, its band being
relative to the angle's own largest excursion). ``feasibility`` judges a claimed size ``r``
against the tuned rival's time ``T_b``: ``r T_b`` below the lower bound is *impossible under the
limit*, above the upper bound (a trajectory reaches it) *possible*, between them *not shown
either way*.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ipmj import settings as job_settings
from ipmj.experiments.tables import TABLES, TableDef

if TYPE_CHECKING:
    from ipmj.bounds import BoundSpec

__all__ = ["report_specs", "regenerate_shipped_bounds", "limit_section", "FEASIBILITY", "IMPOSSIBLE", "POSSIBLE", "NOT_SHOWN", "table_bounds", "feasibility", "judge_feasibility",
           "bound_trajectory", "opening_table", "ruled_out_text"]

IMPOSSIBLE = "impossible under the limit"
POSSIBLE = "possible"
NOT_SHOWN = "not shown either way"
#: Feasibility verdicts, in order.
FEASIBILITY = (IMPOSSIBLE, POSSIBLE, NOT_SHOWN)


def report_specs() -> list[BoundSpec]:
    """The bounds the report shows: each table's task and plant in its primary configuration
    under the reproduction's limit (a noisy table's is its noise-free plant's), and the
    swing-up's on Table I (its section's floor)."""
    from ipmj.bounds import BoundSpec
    from ipmj.experiments.tables import FORCE_LIMIT

    seen: dict[tuple, BoundSpec] = {}
    for t in TABLES.values():
        condition = "nominal" if t.condition == "disturbance" else t.condition
        spec = BoundSpec(t.task, t.primary_configuration, force_limit=FORCE_LIMIT, condition=condition)
        seen.setdefault((t.task, t.primary_configuration, condition), spec)
    seen[("swingup", "upright", "nominal")] = BoundSpec("swingup", "upright", force_limit=FORCE_LIMIT)
    return list(seen.values())


def regenerate_shipped_bounds() -> int:
    """``python -m ipmj.experiments.physical_limit``: compute the report's bounds
    (``report_specs``) anew into ``ipmj.bounds.cache.SHIPPED``: the shipped file's regeneration."""
    import sys

    from ipmj.bounds import cache

    keep: dict[str, Any] = {}
    for spec in report_specs():
        entry = cache.compute(spec, progress=lambda line: print(line, file=sys.stderr))
        keep[cache.key_hash(spec)] = entry
        print(f"{spec.task} {spec.configuration} {spec.condition}: {entry['settling_time']:.3f} s "
              f"(lower {entry['lower']:.4f} s, {entry['wall_s']:.1f} s)")
    cache.write_entries(cache.SHIPPED, keep)
    return 0


def _spec(tdef: TableDef):
    from ipmj.bounds import BoundSpec
    from ipmj.experiments.tables import FORCE_LIMIT

    from ipmj.problem.conditions import condition as get_condition
    from ipmj.plant.files import active_plant

    condition = "nominal" if tdef.condition == "disturbance" else tdef.condition
    active = active_plant()  # a plant file's plant (ipmj reproduce --plant), under the condition's variation
    params = None if active is None else get_condition(condition).params(active[0])
    return BoundSpec(tdef.task, tdef.primary_configuration, force_limit=FORCE_LIMIT, condition=condition,
                     params=params, band=job_settings.current().band)  # the job's band, as its indices


def table_bounds(tdefs, path: Path | None, *, previous: Path | None = None) -> dict[str, dict[str, Any]]:
    """Per table id: ``{"settling_time", "lower", "lower_argument", "forces", "note"}`` (s, s, N
    per tick) or ``{"none": why}``; bounds read from ``previous`` (an earlier output's bound
    file) or ipmj's shipped one, else computed, and all of them written into ``path``."""
    from ipmj.bounds import cache

    out: dict[str, dict[str, Any]] = {}
    for t in tdefs:
        if t.measure == "pendulum angle":
            out[t.id] = {"none": "the angle's band is relative to its own largest excursion: no floor to compute"}
            continue
        try:
            spec = _spec(t)
        except ValueError as exc:  # a plant a bound cannot be computed on (dry friction)
            out[t.id] = {"none": str(exc)}
            continue
        entry = None
        if previous is not None and previous.is_file():
            entry = cache.read(previous).get(cache.key_hash(spec))
        if entry is None:
            entry = cache.bound(spec, path)  # ipmj's shipped bound, else computed
        if path is not None:  # every bound the report shows, kept in the output
            cache.store(path, spec, entry)
        note = "the noise-free plant" if t.condition == "disturbance" else f"the {spec.condition} plant"
        out[t.id] = {"settling_time": entry["settling_time"], "lower": entry["lower"],
                     "lower_argument": entry["lower_argument"], "forces": entry["forces"], "note": note,
                     "replay_settling_time": entry["replay_settling_time"]}
    return out


def bound_trajectory(tdef: TableDef, bound: dict[str, Any]) -> dict[str, list[float]]:
    """The bound's trajectory for the table's figure: ``t`` (s), the measured signal, ``force``."""
    from ipmj.bounds import simulate_forces

    forces = np.asarray(bound["forces"], dtype=float)
    states = simulate_forces(_spec(tdef), forces)
    i = {"cart position": 2, "cart velocity": 3}[tdef.measure]
    return {"t": (1e-3 * np.arange(states.shape[0])).tolist(), "y": states[:, i].tolist(),
            "force": np.append(forces, forces[-1]).tolist(), "settling_time": bound["settling_time"]}


def feasibility(target: float, lower: float | None, upper: float) -> str:
    """One of ``FEASIBILITY`` for a settling time ``target`` (s) against the bounds (s)."""
    if lower is not None and target < lower:
        return IMPOSSIBLE
    if target >= upper:
        return POSSIBLE
    return NOT_SHOWN


def _rival_time(entry: dict[str, Any], noisy: bool) -> float | None:
    if noisy:
        stat = (entry.get("seeds") or {}).get("indices", {}).get("settling_time") or {}
        value = stat.get("mean")
        return None if value is None or not math.isfinite(value) else float(value)
    if not entry.get("settled"):
        return None
    return float(entry["ours"]["settling_time"])


def judge_feasibility(claims: list[dict[str, Any]], table_json: dict[str, dict[str, Any]],
                      bounds: dict[str, dict[str, Any]]) -> None:
    """Write ``feasibility`` into each settling-time comparison with a size of ``claims`` (the
    tuned primary ones): the target ``r T_b``, the rival's time, the bounds and the verdict;
    ``feasibility`` of a claim is its comparisons' (the worst: impossible before not shown)."""
    for j in claims:
        verdicts = []
        for c in j["comparisons"]:
            bound = bounds.get(c["table"], {})
            pct = c.get("paper_pct_text")
            if c["index"] != "settling_time" or pct is None or "settling_time" not in bound:
                continue
            tdef = TABLES[c["table"]]
            res = table_json[c["table"]]["results"][tdef.primary_configuration]
            rival = _rival_time(res[c["gains_b"]]["controllers"][c["b"]], tdef.noisy)
            if rival is None:
                c["feasibility"] = {"verdict": None, "why": f"{c['b']} did not settle"}
                continue
            target = pct / 100.0 * rival
            verdict = feasibility(target, bound["lower"], bound["settling_time"])
            c["feasibility"] = {"verdict": verdict, "target_s": target, "rival_s": rival, "lower_s": bound["lower"],
                                "upper_s": bound["settling_time"]}
            verdicts.append(verdict)
        j["feasibility"] = next((v for v in (IMPOSSIBLE, NOT_SHOWN, POSSIBLE) if v in verdicts), None)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.3g}%"


def opening_table(doc: dict[str, Any]) -> list[str]:
    """The report's first table: per claim, the paper's size, ours over the tunes (the range of
    our ratio a/b), and feasibility of the paper's size under the limit."""
    claims = doc["claims"].get("tuned_primary") or []
    if not claims:
        return []
    lines = ["| claim | the paper's size | ours over the tunes | feasible under the limit? |", "|---|---|---|---|"]
    for j in claims:
        papers, ours, feas = [], [], []
        spreads = (j.get("over_tunes") or {}).get("comparisons") or [None] * len(j["comparisons"])
        for c, spread in zip(j["comparisons"], spreads):
            name = f"{c['table']} {'Ts' if c['index'] == 'settling_time' else 'OS'} {c['a']}/{c['b']}"
            if c.get("paper_pct_text") is not None:
                papers.append(f"{name} {c['paper_pct_text']:g}%")
            if spread and spread.get("ratio_min") is not None:
                lo, hi = spread["ratio_min"], spread["ratio_max"]
                ours.append(f"{name} {_pct(lo)}" + ("" if lo == hi else f"-{_pct(hi)}"))
            elif c.get("ratio") is not None:
                ours.append(f"{name} {_pct(c['ratio'])}")
            f = c.get("feasibility")
            if f and f.get("verdict"):
                feas.append(f"{name}: {f['verdict']} ({f['target_s']:.3f} s against {f['lower_s']:.3f}-"
                            f"{f['upper_s']:.3f} s)" if f["lower_s"] is not None else
                            f"{name}: {f['verdict']} ({f['target_s']:.3f} s against {f['upper_s']:.3f} s)")
        lines.append(f"| {j['id']} | {'; '.join(papers) or 'no size'} | {'; '.join(ours) or '—'} | "
                     f"{'; '.join(feas) or ('no size on settling time' if papers else '—')} |")
    return lines


def ruled_out_text(claims: list[dict[str, Any]]) -> str:
    """One sentence for the conclusion: which claimed sizes physics rules out."""
    out = [f"{c['table']} {c['a']}/{c['b']} at {c['paper_pct_text']:g}% ({c['feasibility']['target_s']:.3f} s, "
           f"below the floor's lower bound {c['feasibility']['lower_s']:.3f} s)"
           for j in claims for c in j["comparisons"] if (c.get("feasibility") or {}).get("verdict") == IMPOSSIBLE]
    sized = [c for j in claims for c in j["comparisons"] if (c.get("feasibility") or {}).get("verdict")]
    if not sized:
        return ""
    if not out:
        return (f"Physics rules out none of the {len(sized)} claimed settling-time sizes: under the limit each "
                "lies above the floor's lower bound.")
    return (f"Physics rules out {len(out)} of the {len(sized)} claimed settling-time sizes under the actuator limit, "
            "against the tuned rival: " + "; ".join(out) + ". No controller can settle that fast.")


def limit_section(doc: dict[str, Any]) -> list[str]:
    """``## The physical limit``: each table's bounds, how they were found, and each claimed
    size's feasibility against them."""
    tables = doc["tables"]
    rows = []
    for tid, tj in tables.items():
        b = tj.get("bound") or {}
        if "settling_time" not in b:
            continue
        tdef = TABLES[tid]
        res = tj["results"][tdef.primary_configuration]["tuned"]["controllers"]
        ratios = ", ".join(f"{c} {e['ours']['settling_time'] / b['settling_time']:.2f}" if e.get("settled") else
                           f"{c} —" for c, e in res.items())
        lower = "—" if b.get("lower") is None else f"{b['lower']:.4f}"
        rows.append(f"| {tid} | {tdef.task}, {tdef.primary_configuration}, {b['note']} | {lower} | "
                    f"{b['settling_time']:.3f} | {ratios} |")
    if not rows:
        return []
    lines = ["## The physical limit", "",
             "The least settling time any controller can reach on each table's task and plant under the actuator "
             f"limit ({doc['meta'].get('force_limit', 0):g} N), from the same start and by the same definition of "
             "settled (the 2% band of the step, entered and not left), computed by `ipmj.bounds` (`ipmj bound`). "
             "*Upper bound*: the best trajectory IPOPT finds (direct multiple shooting on the Lagrange model, the "
             "force held over each 1 ms tick, the fall limit and track on every sample, the band held for 0.5 s "
             "after settling), replayed open loop on the MuJoCo plant, where ipmj's metrics give the same settling "
             "time. *Lower bound*: a relaxation no controller can beat (the horizontal momentum changes only by the "
             "cart's force; for a velocity step, energy too). A table of the pendulum angle has no bound (its band "
             "is relative to the angle's own excursion); a noisy table's is its noise-free plant's.", "",
             "| table | task, configuration, plant | lower bound (s) | time-optimal (s) | tuned Ts / time-optimal |",
             "|---|---|---|---|---|", *rows]
    claims = doc["claims"].get("tuned_primary") or []
    judged = [(j, c) for j in claims for c in j["comparisons"] if (c.get("feasibility") or {}).get("verdict")]
    if judged:
        lines += ["", "Each claimed size on settling time, against the tuned rival: the paper's ratio r times the "
                  "rival's time T_b is the time the hybrid must reach. Below the lower bound it is *impossible "
                  "under the limit*; at or above the time-optimal trajectory's it is *possible*; between, *not "
                  "shown either way*.", "",
                  "| claim | comparison | r | T_b (s) | r T_b (s) | bounds (s) | feasibility |",
                  "|---|---|---|---|---|---|---|"]
        for j, c in judged:
            f = c["feasibility"]
            low = "—" if f["lower_s"] is None else f"{f['lower_s']:.3f}"
            lines.append(f"| {j['id']} | {c['table']} {c['a']}/{c['b']} | {c['paper_pct_text']:g}% | "
                         f"{f['rival_s']:.3f} | {f['target_s']:.3f} | {low}-{f['upper_s']:.3f} | {f['verdict']} |")
    return lines


if __name__ == "__main__":
    raise SystemExit(regenerate_shipped_bounds())

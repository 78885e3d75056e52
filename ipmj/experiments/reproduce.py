"""The whole reproduction (or a few of its tables): plan the runs, run them, draw, report.

``reproduce`` is what ``ipmj reproduce`` and ``experiments/table_NN.py`` call. Each table
asks for hybrid, LQR and PID, with both gain sets, on both configurations, at seed 0 (seeds
0..K-1 under noise); runs are keyed so that tables sharing a simulation share the run.
"""

from __future__ import annotations

import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ipmj.experiments import analysis, report
from ipmj.experiments.figures import make_figure, response_spec, summary_spec
from ipmj.experiments.runner import Executor, Job, run_job, run_jobs
from ipmj.experiments.tables import (
    CONFIGURATIONS, DEFAULT_SEEDS, GAINS, INDEX_KEYS, QUICK_HORIZON, SUMMARIES, TABLES, TableDef,
    other_configuration, table,
)
from ipmj.references import TASKS
from ipmj.scenario import Scenario

__all__ = ["reproduce", "plan", "DEFAULT_SEEDS", "QUICK_HORIZON"]



def plan(tdefs: Sequence[TableDef], *, seeds: int, duration: float | None, log_dir: str | None,
         video_dir: str | None = None) -> list[Job]:
    """Every job the tables need (duplicates are merged by ``run_jobs``).

    ``video_dir``: also render the runs the figures show (primary configuration, seed 0).
    """
    jobs = []
    for t in tdefs:
        for conf in CONFIGURATIONS:
            for gains in GAINS:
                for c in t.controllers:
                    for seed in range(seeds if t.noisy else 1):
                        s = t.scenario(c, conf, gains, seed, duration)
                        video = video_dir if (seed == 0 and conf == t.primary_configuration) else None
                        jobs.append(Job(s, (t.measure,), trajectory=seed == 0, log_dir=log_dir, video_dir=video))
    return jobs


def _errata_job(_: object) -> dict[str, Any]:
    try:
        from ipmj.assessment import errata

        return report.clean(errata())
    except Exception as exc:  # the report still gets written, saying why
        return {"error": f"{type(exc).__name__}: {exc}"}


def _tuned_description() -> str:
    try:
        from ipmj.gainsets import tuned_gains

        d = tuned_gains()
        if not d.get("gains"):
            return f"no gains yet ({d.get('description', 'empty')}), so every tuned run is `error: no tuned gains`"
        return str(d.get("description", "tuned gains"))
    except Exception as exc:
        return f"unreadable ({exc})"


def _panels(tdef: TableDef, results: dict[tuple, dict[str, Any]], conf: str,
            duration: float | None) -> dict[str, dict[str, Any]]:
    panels: dict[str, dict[str, Any]] = {}
    for gains in ("paper", "tuned"):
        runs = {}
        for c in tdef.controllers:
            r = results.get(tdef.scenario(c, conf, gains, 0, duration).key)
            e = analysis.cell(tdef, c, r)
            runs[c] = {"trajectory": None if r is None else r.get("trajectory"),
                       "status_text": e["status_text"], "settling_time": e["ours"]["settling_time"]}
        panels[gains] = runs
    return panels


def _summary_groups(name: str, table_json: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    groups = []
    for tid in SUMMARIES[name]["tables"]:
        if tid not in table_json:
            continue
        tdef = TABLES[tid]
        res = table_json[tid]["results"][tdef.primary_configuration]
        values: dict[str, dict[str, Any]] = {"paper": {}}
        for c in tdef.controllers:
            p = tdef.paper[c]
            values["paper"][c] = {INDEX_KEYS[k]: (p[k] if isinstance(p.get(k), (int, float)) else None)
                                  for k in ("settling_s", "overshoot_pct")}
        for gains, source in (("tuned", "tuned"), ("paper", "paper_gains")):
            values[source] = {}
            for c, e in res[gains]["controllers"].items():
                text = "n.s." if e["status"] == "completed" else e["status_text"].split(" at ")[0].replace("error: ", "")
                values[source][c] = {"settling_time": e["ours"]["settling_time"],
                                     "overshoot_pct": e["ours"]["overshoot_pct"] if e["settled"] else None,
                                     "text": text}
        groups.append({"label": f"{tid}\n{tdef.condition.replace('_', ' ')}", "values": values})
    return groups


def reproduce(
    out: str | os.PathLike = "reproduction",
    *,
    tables: Sequence[str] | None = None,
    quick: bool = False,
    jobs: int | None = None,
    seeds: int | None = None,
    videos: bool = False,
    logs: bool = True,
    figures: bool = True,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Run ``tables`` (roman ids; default all twelve) and write the reproduction into ``out``.

    Args:
        quick: every horizon ``QUICK_HORIZON`` s, one seed (unless ``seeds`` is given).
        jobs: worker processes (default ``os.cpu_count()``; 1 runs in this process).
        seeds: K noise seeds for the disturbance tables (default ``DEFAULT_SEEDS``, 1 if quick).
        logs: write every run's MCAP log into ``out/logs`` (if ``ipmj.log`` exists).
    Returns the results document (what ``results.json`` holds).
    """
    t_start = time.perf_counter()
    tdefs = [table(t) for t in (tables or tuple(TABLES))]
    tdefs = sorted(dict.fromkeys(tdefs), key=lambda t: t.number)
    jobs = jobs or os.cpu_count() or 1
    seeds = seeds if seeds is not None else (1 if quick else DEFAULT_SEEDS)
    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    duration = QUICK_HORIZON if quick else None
    log_dir = None
    if logs:
        try:
            import ipmj.log  # noqa: F401

            log_dir = str(out / "logs")
        except ImportError:
            pass
    video_dir = None
    if videos:
        try:
            import ipmj.render  # noqa: F401

            video_dir = str(out / "videos")
        except ImportError:
            print("ipmj reproduce: warning: --videos needs ipmj.render, which is not installed; no videos",
                  file=sys.stderr)
    job_list = plan(tdefs, seeds=seeds, duration=duration, log_dir=log_dir, video_dir=video_dir)

    # Response figures: each is drawn as soon as the runs it shows are in, overlapping the
    # runs still to come; the summaries (which need every table) and the errata go last/first.
    waiting: dict[tuple[str, str], set[tuple]] = {}
    figure_paths: dict[tuple[str, str], str] = {}
    if figures:
        for t in tdefs:
            for conf in CONFIGURATIONS:
                waiting[(t.id, conf)] = {t.scenario(c, conf, g, 0, duration).key for g in GAINS for c in t.controllers}
                figure_paths[(t.id, conf)] = f"figures/table_{t.number:02d}_{conf}.png"
    done: dict[tuple, dict[str, Any]] = {}
    extra: dict[str, Any] = {}

    def on_result(fn: Any, r: Any) -> list[tuple[Any, Any]]:
        if fn is _errata_job:
            extra["errata"] = r
            return []
        if fn is not run_job:
            return []
        key = Scenario.from_dict(r["scenario"]).key
        done[key] = r
        follow = []
        for (tid, conf), keys in waiting.items():
            if key in keys:
                keys.discard(key)
                if not keys:
                    t = TABLES[tid]
                    note = ", noise seed 0" if t.noisy else ""
                    horizon = QUICK_HORIZON if quick else TASKS[t.task].duration
                    spec = response_spec(t, conf, _panels(t, done, conf, duration), str(out / figure_paths[(tid, conf)]),
                                         note, horizon)
                    follow.append((make_figure, spec))
        return follow

    with Executor(jobs) as ex:
        results = run_jobs(job_list, ex, progress=progress, description="runs and figures",
                           urgent=[(_errata_job, None)], on_result=on_result)
        phases = {"runs_and_figures": time.perf_counter() - t_start}
        errata = extra.get("errata")

        table_json: dict[str, dict[str, Any]] = {}
        for t in tdefs:
            table_json[t.id] = {
                "table": t.describe(), "paper": t.paper,
                "results": {conf: {g: analysis.table_result(t, results, configuration=conf, gains=g,
                                                            seeds=seeds, duration=duration)
                                   for g in GAINS} for conf in CONFIGURATIONS},
            }
            if figures:
                table_json[t.id]["figure"] = figure_paths[(t.id, t.primary_configuration)]
                table_json[t.id]["figure_other"] = figure_paths[(t.id, other_configuration(t.primary_configuration))]
        summary_figures: dict[str, str] = {}
        specs = []
        if figures:
            for name, sm in SUMMARIES.items():
                groups = _summary_groups(name, table_json)
                if groups:
                    rel = f"figures/summary_{name}.png"
                    specs.append(summary_spec(name, sm["title"], sm["paper_figures"], groups, str(out / rel)))
                    summary_figures[name] = rel
        list(ex.imap(make_figure, specs))
        phases["summary_figures"] = time.perf_counter() - t_start - phases["runs_and_figures"]

    claims = {f"{g}_{which}": analysis.judge_claims(table_json, which=which, gains=g)
              for which in ("primary", "other") for g in GAINS}
    made_videos = sorted(os.path.relpath(r["video"], out) for r in results.values() if r.get("video"))
    video_errors = sorted({r["video_error"] for r in results.values() if r.get("video_error")})
    for e in video_errors:
        print(f"ipmj reproduce: warning: a video could not be made: {e}", file=sys.stderr)
    for t in tdefs:
        table_json[t.id]["files"] = report.write_table_files(out, t, table_json[t.id])
    runs = []
    for key, r in sorted(results.items()):
        r = {k: v for k, v in r.items() if k != "trajectory"}
        for f in ("log", "video"):
            if r.get(f):
                r[f] = os.path.relpath(r[f], out)
        runs.append(r)
    horizons = {name: (QUICK_HORIZON if quick else tk.duration) for name, tk in TASKS.items()}
    doc = {
        "meta": {
            "command": command or "ipmj reproduce", "quick": quick, "jobs": jobs, "seeds": seeds,
            "horizons": horizons, "runs": len(results), "wall_s": time.perf_counter() - t_start,
            "phases_s": phases,
            "tables": [t.id for t in tdefs], "tuned_gains": _tuned_description(),
            "interval": "95% Student-t interval of the mean over the seeds that have the index",
            "versions": _versions(),
        },
        "tables": table_json,
        "claims": claims,
        "errata": errata,
        "summary_figures": summary_figures,
        "videos": made_videos,
        "video_errors": video_errors,
        "logs_dir": "logs" if log_dir else None,
        "runs": runs,
    }
    report.write_json(out / "results.json", doc)
    report.write_report(out, doc)
    return doc


def _versions() -> dict[str, str]:
    try:
        from ipmj import log

        return dict(log.versions())
    except Exception:
        import platform

        import mujoco
        import numpy

        return {"mujoco": mujoco.__version__, "numpy": numpy.__version__, "python": platform.python_version()}


def command_line(argv: Sequence[str]) -> str:
    """The command as the user typed it, for the report."""
    return " ".join(shlex.quote(a) for a in argv)

"""The whole reproduction (or a few of its tables): plan the runs, run them, draw, report.

``reproduce`` is what ``ipmj reproduce`` and ``experiments/table_NN.py`` call. Each table
asks for hybrid, LQR and PID with the tuned and the paper's gains, and the ``design`` LQR, on
both configurations, at seed 0 (seeds 0..K-1 under noise), every run with the actuator limit
``tables.FORCE_LIMIT``; runs are keyed so that tables sharing a simulation share the run.
Claims are judged against every baseline of ``tables.BASELINES``. A whole reproduction (no
``tables``) also runs the swing-up beyond the paper (``swingup_section``).

``REPORT_SECTIONS``: the sections other parts of ipmj add to REPORT.md (``report.ReportSection``),
in order, after the claims.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ipmj import settings as job_settings
from ipmj import files
from ipmj.experiments import (
    analysis, beyond_paper, physical_limit, plugin_rows, readings_section as readings, report, swingup_section, tuning_report, tunes,
)
from ipmj.experiments.figures import make_figure, response_spec, summary_spec
from ipmj.experiments.runner import Executor, Job, run_job, run_jobs
from ipmj.experiments.tuning_report import tuning_section
from ipmj.experiments.tables import (
    BASELINES, CONFIGURATIONS, DEFAULT_SEEDS, FORCE_LIMIT, GAINS, INDEX_KEYS, LOG_CHOICES, LOG_RULES, QUICK_HORIZON,
    QUICK_SEEDS, SUMMARIES, TABLES, TableDef, other_configuration, table,
)
from ipmj.gains.sets import gains_file
from ipmj.log import versions
from ipmj.mpc import settling_floor
from ipmj.gains.plugins import versions as plugin_versions
from ipmj.problem.tasks import TASKS
from ipmj.runs.scenario import Scenario

__all__ = ["reproduce", "plan", "cell_key", "FailureLogs", "command_line", "with_all_logs", "DEFAULT_SEEDS",
           "QUICK_SEEDS", "QUICK_HORIZON", "OUTPUTS", "LOG_CHOICES", "LOG_RULES", "REPORT_SECTIONS"]

#: Sections of REPORT.md that other parts of ipmj add (``report.ReportSection``: ``(doc, out)
#: -> markdown lines | None``), placed after the claims in this order.
def _plugin_section(doc: dict[str, Any], out: Path) -> list[str]:
    return plugin_rows.render(doc.get("plugin"))


def _mpc_section(doc: dict[str, Any], out: Path) -> list[str]:
    return beyond_paper.render(doc)


def _limit_section(doc: dict[str, Any], out: Path) -> list[str]:
    return beyond_paper.limit_render(doc)


def _swingup_section(doc: dict[str, Any], out: Path) -> list[str]:
    return swingup_section.render(doc)


REPORT_SECTIONS: tuple[report.ReportSection, ...] = (_mpc_section, _limit_section, _swingup_section, _plugin_section,
                                                     tuning_section)

#: The gain sets the response figures show.
FIGURE_GAINS = ("paper", "tuned")
#: Drawn beside the tuned controllers: the paper's LQR design on the correct model (a baseline).
FIGURE_EXTRA = {"tuned": (("lqr", "design"),)}
#: What a reproduction writes into its folder, and replaces there whole (REPORT.md last).
OUTPUTS = ("REPORT.md", "results.json", "bounds.json", "tables", "figures", "logs", "videos")


def plan(tdefs: Sequence[TableDef], *, seeds: int, duration: float | None, log_dir: str | None,
         video_dir: str | None = None, all_logs: bool = False) -> list[Job]:
    """Every job the tables need (duplicates are merged by ``run_jobs``).

    ``log_dir``: log noise seed 0 of every cell and every run that does not complete (every
    run if ``all_logs``); ``reproduce`` then keeps only the lowest seed's of a cell's runs that
    did not complete (``FailureLogs``). ``video_dir``: also render the runs the figures show
    (primary configuration, seed 0).
    """
    jobs = []
    for t in tdefs:
        for conf in CONFIGURATIONS:
            for gains in GAINS:
                for c in t.controllers_for(gains):
                    for seed in range(seeds if t.noisy else 1):
                        s = t.scenario(c, conf, gains, seed, duration)
                        video = video_dir if (seed == 0 and conf == t.primary_configuration) else None
                        jobs.append(Job(s, (t.measure,), trajectory=seed == 0, log_dir=log_dir, video_dir=video,
                                        log_always=all_logs or seed == 0))
    return jobs


def cell_key(scenario: Scenario) -> tuple:
    """The key of ``scenario``'s table cell: what its runs share, all but the noise seed."""
    return dataclasses.replace(scenario, seed=0).key


class FailureLogs:
    """The default rule's one extra log a cell: of a table cell's runs that did not complete,
    the lowest seed's (``LOG_RULES``); ``see`` is given each result as it comes in.

    Which seed of a cell is the lowest not to complete is known only once its runs are all in,
    so every run that does not complete is logged by its worker, as it runs (``Job.log_always``
    False): the log kept is the very run of results.json, whatever the order the runs end in,
    the backend, or the batch they ran in. ``see`` deletes at once each such log but the lowest
    seed's so far (so a cell never holds more than two for long) and sets that run's ``log`` to
    None; seed 0's log is never deleted (the rule keeps it anyway). A run whose log could not
    be written is passed over: the next lowest seed's log stands for its cell.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder  # where the results' relative ``log`` paths lie
        self.lowest: dict[tuple, dict[str, Any]] = {}

    def see(self, r: dict[str, Any]) -> None:
        if r["status"] == "completed" or not r.get("log"):
            return
        s = Scenario.from_dict(r["scenario"])
        cell = cell_key(s)
        kept = self.lowest.get(cell)
        if kept is not None and kept["scenario"]["seed"] < s.seed:
            self._drop(r)
            return
        if kept is not None:
            self._drop(kept)
        self.lowest[cell] = r

    def _drop(self, r: dict[str, Any]) -> None:
        if r["scenario"]["seed"] == 0:
            return
        try:
            (self.folder / r["log"]).unlink(missing_ok=True)
        except OSError:  # still there: still the run's log, and counted as one
            return
        r["log"] = None


def _errata_job(_: object) -> dict[str, Any]:
    try:
        from ipmj.paper.assessment import errata

        return report.clean(errata())
    except Exception as exc:  # the report still gets written, saying why
        return {"error": f"{type(exc).__name__}: {exc}"}


def _convergence_job(path: str) -> str | None:
    """The Tuning section's convergence figure (``convergence.tuned_figure``: the shipped one
    copied, or drawn) into ``path`` on a worker, beside the runs (``tuning_report`` draws it
    itself where this returns None: no search records, or an error it then reports)."""
    try:
        from ipmj.experiments.convergence import tuned_figure

        return tuned_figure(path)
    except Exception:  # noqa: BLE001 - the report's own drawing says what went wrong
        return None


def _extents_job(args: tuple[float | None, tuple[tuple[str, str], ...]]) -> list[dict[str, Any]]:
    """``readings.adaptation_extents`` (a handful of runs) on a worker, beside the table runs."""
    return readings.adaptation_extents(*args)


def _plant_meta() -> dict[str, Any] | None:
    """The plant file every run met (``ipmj.plant.files.plant_file``), or None: Table I."""
    from ipmj.plant.files import active_plant

    active = active_plant()
    return None if active is None else {"name": active[1], "path": active[2], "params": active[0].key_values()}


def _tuned_description() -> str:
    try:
        from ipmj.gains.sets import tuned_gains

        d = tuned_gains()
        if not d.get("gains"):
            return f"no gains yet ({d.get('description', 'empty')}), so every tuned run is `error: no tuned gains`"
        return str(d.get("description", "tuned gains"))
    except Exception as exc:
        return f"unreadable ({exc})"


def _figure_name(controller: str, gains: str, panel: str) -> str:
    """A line's name in the ``panel`` gain set's panel: the controller, with its gain set where
    it is another (``lqr (design)``)."""
    return controller if gains == panel else f"{controller} ({gains})"


def _figure_members(tdef: TableDef, gains: str) -> list[tuple[str, str]]:
    """(controller, gain set) of each line of the ``gains`` panel of ``tdef``'s figure."""
    return [(c, gains) for c in tdef.controllers_for(gains)] + [
        (c, g) for c, g in FIGURE_EXTRA.get(gains, ()) if c in tdef.controllers_for(g)]


def _panels(tdef: TableDef, results: dict[tuple, dict[str, Any]], conf: str,
            duration: float | None, rows: Sequence[plugin_rows.Row] = ()) -> dict[str, dict[str, Any]]:
    """The response figure's panels: per gain set of ``FIGURE_GAINS``, each controller's seed-0
    run; each extra row's controller (``plugin_rows.Row``: the MPC, a plug-in) is drawn in the tuned panel."""
    panels: dict[str, dict[str, Any]] = {}
    for gains in FIGURE_GAINS:
        runs = {}
        members = _figure_members(tdef, gains)
        extras = [(r.spec, r.gains_for(tdef.task, conf)) for r in rows] if gains == "tuned" else []
        for c, g in [*members, *extras]:
            r = results.get(tdef.scenario(c, conf, g, 0, duration).key)
            e = analysis.cell(tdef, c, r)
            runs[c if (c, g) in extras else _figure_name(c, g, gains)] = {
                "trajectory": None if r is None else r.get("trajectory"),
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
    logs: str = "default",
    figures: bool = True,
    progress: bool = True,
    command: str | None = None,
    backend: str = "local",
    address: str | None = None,
    controller: str | None = None,
    plugin_gains: str | os.PathLike | None = None,
    swingup: bool | None = None,
) -> dict[str, Any]:
    """Run ``tables`` (roman ids; default all twelve) and write the reproduction into ``out``.

    Written whole: everything goes into a staging folder inside ``out`` and replaces ``out``'s
    ``OUTPUTS`` only once the whole job is done (``ipmj.files.staged_folder``), REPORT.md last;
    an interrupted or failed job leaves ``out`` as it was.

    Args:
        quick: every horizon ``QUICK_HORIZON`` s, ``QUICK_SEEDS`` seeds (unless ``seeds`` is given).
        jobs: worker processes (default ``os.cpu_count()``; 1 runs in this process).
        backend, address: where the runs go (``ipmj.runs.backends``: ``local`` or ``ray``); the
            workers write logs and figures into ``out``, which a cluster's nodes must share.
        seeds: K noise seeds for the disturbance tables (default ``DEFAULT_SEEDS``, ``QUICK_SEEDS``
            if quick).
        logs: which runs' full-rate MCAP logs go into ``out/logs`` (``LOG_CHOICES``):
            ``"default"`` noise seed 0 of every table cell and, in a cell whose runs did not
            all complete, the lowest seed that did not (at most two a cell: the failures of a
            cell mostly repeat one another, and a log of each made the folder large);
            ``"all"`` every run; ``"none"`` none.
        controller: a plug-in spec (``ipmj.gains.plugins``) added as a row to every table and figure
            and judged against the tuned controllers and the design LQR
            (``ipmj.experiments.plugin_rows``); ``plugin_gains``: its tuned gains (a file as
            ``ipmj tune --controller SPEC`` writes; without, its defaults). ipmj's own MPC
            (``ipmj.gains.sets.BEYOND_PAPER``) is a row of every table whatever ``controller``
            is, with its shipped tuned gains (``controller="mpc"`` sets its gains as above),
            and has its section (``ipmj.experiments.beyond_paper``).
        swingup: run the swing-up beyond the paper and write its section
            (``ipmj.experiments.swingup_section``: a few 10 s runs, whatever ``quick``; with
            ``quick`` its bound is looked up, never computed). Default: only a whole
            reproduction (``tables`` None), since the swing-up is no table of the paper.
    Returns the results document (what ``results.json`` holds).

    Raises:
        ValueError: a bad argument, or ``out`` holds files of those names that are not a
            reproduction's (no results.json of one beside them): they are never replaced.
    """
    t_start = time.perf_counter()
    tdefs = [table(t) for t in (tables or tuple(TABLES))]
    tdefs = sorted(dict.fromkeys(tdefs), key=lambda t: t.number)
    jobs = jobs or os.cpu_count() or 1
    seeds = seeds if seeds is not None else (QUICK_SEEDS if quick else DEFAULT_SEEDS)
    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    if logs not in LOG_CHOICES:
        raise ValueError(f"logs must be one of {', '.join(LOG_CHOICES)}, got {logs!r}")
    out = Path(out)
    _check_replaceable(out)
    with gains_file(plugin_gains, plugin=True):
        rows = plugin_rows.rows_for(controller, "tuned" if plugin_gains is not None else "default",
                                    [(t.task, c) for t in tdefs for c in CONFIGURATIONS])
        settings = {"quick": quick, "jobs": jobs, "seeds": seeds, "videos": videos, "logs": logs,
                    "figures": figures, "progress": progress, "command": command or "ipmj reproduce",
                    "backend": backend, "address": address, "rows": rows,
                    "previous_bounds": out / "bounds.json", "swingup": tables is None if swingup is None else swingup}
        for row in rows:
            _check_plugin(row, tdefs)  # before any run: a spec or gains that cannot be used
        with files.staged_folder(out, OUTPUTS, last="REPORT.md") as stage:
            return _reproduce_into(stage, tdefs, t_start, **settings)


def _check_plugin(row: plugin_rows.Row, tdefs: Sequence[TableDef]) -> None:
    """``ValueError`` (one line) where the plug-in cannot run a table: its spec, its gains, or
    the controller its factory builds (each task and configuration tried once)."""
    from ipmj.runs.scenario import check_plugins

    check_plugins([Scenario(controller=row.spec, task=task, configuration=conf, gains=row.gains_for(task, conf),
                            force_limit=FORCE_LIMIT)
                   for task, conf in dict.fromkeys((t.task, c) for t in tdefs for c in CONFIGURATIONS)])


def _check_replaceable(out: Path) -> None:
    """``ValueError`` if ``out`` holds any of ``OUTPUTS`` without a reproduction's results.json:
    someone else's files, which a reproduction must not replace."""
    present = [name for name in OUTPUTS if os.path.lexists(out / name)]
    if not present:
        return
    try:
        doc = json.loads((out / "results.json").read_text())
        if isinstance(doc, dict) and {"meta", "tables", "runs"} <= doc.keys():
            return
    except (OSError, ValueError):
        pass
    raise ValueError(f"out: {out} holds {', '.join(present)} but no reproduction's results.json, and a reproduction "
                     f"replaces {', '.join(OUTPUTS)} whole: choose an empty folder or a reproduction's")


def _reproduce_into(stage: Path, tdefs: list[TableDef], t_start: float, *, quick: bool, jobs: int, seeds: int,
                    videos: bool, logs: str, figures: bool, progress: bool, command: str, backend: str = "local",
                    address: str | None = None, rows: Sequence[plugin_rows.Row] = (),
                    previous_bounds: Path | None = None, swingup: bool = False) -> dict[str, Any]:
    """The reproduction written into ``stage`` (an empty folder); returns results.json's document.
    ``previous_bounds``: the output's bound file before this run (its bounds are not recomputed);
    ``swingup``: run the swing-up's section too."""
    duration = QUICK_HORIZON if quick else None
    log_dir = None if logs == "none" else str(stage / "logs")
    video_dir = str(stage / "videos") if videos else None
    job_list = plan(tdefs, seeds=seeds, duration=duration, log_dir=log_dir, video_dir=video_dir,
                    all_logs=logs == "all")
    job_list += readings.jobs(tdefs, seeds=seeds, duration=duration, log_dir=log_dir, all_logs=logs == "all")
    job_list += tunes.jobs(tdefs, seeds=seeds, duration=duration, log_dir=log_dir if logs == "all" else None)
    for row in rows:
        job_list += plugin_rows.jobs(tdefs, row, seeds=seeds, duration=duration, log_dir=log_dir,
                                     all_logs=logs == "all")
    swingup_specs = [spec for spec, _ in swingup_section.ROWS if swingup_section.loadable(spec) is None] \
        if swingup else []
    job_list += swingup_section.jobs(seeds=seeds, log_dir=log_dir, all_logs=logs == "all", video_dir=video_dir,
                                     specs=swingup_specs)
    swingup_figure = swingup_section.scenario(swingup_section.FIGURE_SPEC, "nominal").key \
        if figures and swingup_section.FIGURE_SPEC in swingup_specs else None

    # The physical limit of each table (ipmj.bounds): cached, else computed here, first.
    bounds = physical_limit.table_bounds(tdefs, stage / "bounds.json", previous=previous_bounds)
    trajectories = {t.id: physical_limit.bound_trajectory(t, bounds[t.id]) for t in tdefs
                    if "settling_time" in bounds[t.id]}

    # Response figures: each is drawn as soon as the runs it shows are in, overlapping the
    # runs still to come; the summaries (which need every table) and the errata go last/first.
    waiting: dict[tuple[str, str], set[tuple]] = {}
    figure_paths: dict[tuple[str, str], str] = {}
    if figures:
        for t in tdefs:
            for conf in CONFIGURATIONS:
                waiting[(t.id, conf)] = {t.scenario(c, conf, g2, 0, duration).key for g in FIGURE_GAINS
                                         for c, g2 in _figure_members(t, g)}
                for row in rows:
                    waiting[(t.id, conf)].add(t.scenario(row.spec, conf, row.gains_for(t.task, conf), 0, duration).key)
                figure_paths[(t.id, conf)] = f"figures/table_{t.number:02d}_{conf}.png"
    done: dict[tuple, dict[str, Any]] = {}
    extra: dict[str, Any] = {}
    failure_logs = FailureLogs(stage) if logs == "default" else None

    def on_result(fn: Any, r: Any) -> list[tuple[Any, Any]]:
        if fn in (_errata_job, _convergence_job, _extents_job, swingup_section.bound_job):
            extra[fn.__name__] = r
            return []
        if fn is not run_job:
            return []
        for f in ("log", "video"):  # relative to the reproduction's folder: valid once swapped in
            if r.get(f):
                r[f] = os.path.relpath(r[f], stage)
        if failure_logs is not None:
            failure_logs.see(r)
        key = Scenario.from_dict(r["scenario"]).key
        done[key] = r
        follow = []
        if key == swingup_figure:
            spec = swingup_section.figure_spec(r, str(stage / swingup_section.FIGURE))
            if spec is not None:
                follow.append((make_figure, spec))
                extra["swingup_figure"] = swingup_section.FIGURE
        for (tid, conf), keys in waiting.items():
            if key in keys:
                keys.discard(key)
                if not keys:
                    t = TABLES[tid]
                    note = ", noise seed 0" if t.noisy else ""
                    horizon = QUICK_HORIZON if quick else TASKS[t.task].duration
                    spec = response_spec(t, conf, _panels(t, done, conf, duration, rows),
                                         str(stage / figure_paths[(tid, conf)]), note, horizon,
                                         bound=trajectories.get(tid) if conf == t.primary_configuration else None)
                    follow.append((make_figure, spec))
        return follow

    with Executor(jobs, backend=backend, address=address) as ex:
        urgent = [(_errata_job, None), (_extents_job, (duration, readings.task_configurations(tdefs)))]
        if figures:
            urgent.append((_convergence_job, str(stage / tuning_report.FIGURE)))
        if swingup:  # the time-optimal swing-up, beside the runs (computed only without --quick)
            previous = str(previous_bounds) if previous_bounds is not None and previous_bounds.is_file() else None
            urgent.append((swingup_section.bound_job, (previous, not quick)))
        results = run_jobs(job_list, ex, progress=progress, description="runs and figures",
                           urgent=urgent, on_result=on_result)
        phases = {"runs_and_figures": time.perf_counter() - t_start}
        errata = extra.get("_errata_job")

        table_json: dict[str, dict[str, Any]] = {}
        for t in tdefs:
            table_json[t.id] = {
                "table": t.describe(), "paper": t.paper,
                "results": {conf: {g: analysis.table_result(t, results, configuration=conf, gains=g,
                                                            seeds=seeds, duration=duration)
                                   for g in GAINS} for conf in CONFIGURATIONS},
            }
            for row in rows:
                for conf in CONFIGURATIONS:
                    table_json[t.id]["results"][conf][row.key] = plugin_rows.table_result(
                        t, results, row.spec, row.gains_for(t.task, conf), configuration=conf, seeds=seeds,
                        duration=duration)
            table_json[t.id]["bound"] = {k: v for k, v in bounds[t.id].items() if k != "forces"}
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
                    specs.append(summary_spec(name, sm["title"], sm["paper_figures"], groups, str(stage / rel)))
                    summary_figures[name] = rel
        list(ex.imap(make_figure, specs))
        phases["summary_figures"] = time.perf_counter() - t_start - phases["runs_and_figures"]

    claims = {f"{b}_{which}": analysis.judge_claims(table_json, which=which, baseline=b)
              for which in ("primary", "other") for b in BASELINES}
    over_tunes = tunes.judge(tdefs, results, claims["tuned_primary"], seeds=seeds, duration=duration)
    for j in claims["tuned_primary"]:
        j["over_tunes"] = over_tunes.get(j["id"])
    physical_limit.judge_feasibility(claims["tuned_primary"], table_json, bounds)
    readings_doc = readings.section(readings.judge(tdefs, results, seeds=seeds, duration=duration),
                                    extra["_extents_job"])
    swingup_doc = None
    if swingup:
        found = extra.get(swingup_section.bound_job.__name__) or {}
        if found.get("entry") is not None:  # every bound the report shows, kept in the output
            from ipmj.bounds import BoundSpec, cache

            cache.store(stage / "bounds.json", BoundSpec(swingup_section.TASK, swingup_section.CONFIGURATION,
                                                         force_limit=FORCE_LIMIT), found["entry"])
        swingup_doc = swingup_section.summarise(results, seeds=seeds, bound=found.get("bound"),
                                                figure=extra.get("swingup_figure"))
    made_videos = sorted(r["video"] for r in results.values() if r.get("video"))
    video_errors = sorted({r["video_error"] for r in results.values() if r.get("video_error")})
    for e in video_errors:
        print(f"ipmj reproduce: warning: a video could not be made: {e}", file=sys.stderr)
    for t in tdefs:
        table_json[t.id]["files"] = report.write_table_files(stage, t, table_json[t.id])
    runs = [{k: v for k, v in r.items() if k != "trajectory"} for _key, r in sorted(results.items())]
    horizons = {name: (QUICK_HORIZON if quick else tk.duration) for name, tk in TASKS.items()}
    doc = {
        "meta": {
            "command": command, "quick": quick, "jobs": jobs, "seeds": seeds, "force_limit": FORCE_LIMIT,
            **job_settings.current().judging(),  # a settling band other than 2%, where one was asked for
            "baselines": BASELINES,
            "horizons": horizons, "runs": len(results), "wall_s": time.perf_counter() - t_start,
            "phases_s": phases,
            "tables": [t.id for t in tdefs], "tuned_gains": _tuned_description(), "plant": _plant_meta(),
            "tunes": [0, *tunes.extra_tunes()],
            "interval": "95% Student-t interval of the mean over the seeds that settled",
            "verdicts": "ipmj.experiments.verdicts: paired 95% intervals under noise, a resolution without",
            "versions": dict(versions()),
            **{row.key: {**plugin_versions(row.spec), "gains": row.gains,
                         "untuned": [{"task": t, "configuration": c} for t, c in sorted(row.untuned)],
                         "gains_file": job_settings.current().plugin_gains if row.key == plugin_rows.ROW else None}
               for row in rows},
        },
        "tables": table_json,
        "claims": claims,
        "readings": readings_doc,
        "swingup": swingup_doc,
        **{row.key: plugin_rows.judge(table_json, row.spec, row.gains, row=row.key) for row in rows},
        **({"mpc_settling_floor": settling_floor.load()}
           if any(row.key == beyond_paper.SPEC for row in rows) else {}),
        **({} if any(row.key == plugin_rows.ROW for row in rows) else {plugin_rows.ROW: None}),
        "errata": errata,
        "summary_figures": summary_figures,
        "tuning_figure": tuning_report.FIGURE if extra.get("_convergence_job") else None,
        "videos": made_videos,
        "video_errors": video_errors,
        "logs_dir": "logs" if log_dir else None,
        "logs": {**_logs_summary(logs, runs, stage, command), "layouts": _write_layouts(runs, stage)},
        "runs": runs,
    }
    report.write_json(stage / "results.json", doc)
    report.write_report(stage, doc, sections=REPORT_SECTIONS)
    return doc


def _write_layouts(runs: list[dict[str, Any]], stage: Path) -> dict[str, str]:
    """A Foxglove layout beside the logs for each controller, configuration and task logged
    (``logs/layout_CONTROLLER_CONFIGURATION_TASK.json``), built from the first of its logs: the
    runs of one share their channels and signals. Returns {that name: layout path in the stage}."""
    from ipmj.log.layout import write_layout

    first: dict[str, str] = {}
    for r in runs:
        if r.get("log"):
            sc = r["scenario"]
            first.setdefault(f"{sc['controller']}_{sc['configuration']}_{sc['task']}", r["log"])
    out = {}
    for group, log_path in sorted(first.items()):
        name = f"logs/layout_{re.sub(r'[^A-Za-z0-9_-]+', '_', group)}.json"
        write_layout(stage / log_path, stage / name)
        out[group] = name
    return out


def _logs_summary(policy: str, runs: list[dict[str, Any]], stage: Path, command: str) -> dict[str, Any]:
    """What the report says of the logs: which rule, how many are kept and their total size, how
    many of the runs that did not complete have one, how to get them all."""
    logged = [r["log"] for r in runs if r.get("log")]
    not_completed = [r for r in runs if r["status"] != "completed"]
    return {
        "dir": "logs" if policy != "none" else None, "policy": policy, "rule": LOG_RULES[policy],
        "logged": len(logged), "of": len(runs), "bytes": sum((stage / p).stat().st_size for p in logged),
        "not_completed": len(not_completed), "not_completed_logged": sum(bool(r.get("log")) for r in not_completed),
        "errors": sorted({r["log_error"] for r in runs if r.get("log_error")}),
        "all_command": with_all_logs(command),
    }


def with_all_logs(command: str) -> str:
    """``command`` (a shell command line) with its log option replaced by ``--logs all``: what
    the report gives to get every run's log."""
    words = shlex.split(command)
    kept: list[str] = []
    skip = False
    for w in words:
        if skip:
            skip = False
        elif w == "--logs":
            skip = True
        elif w != "--no-logs" and not w.startswith("--logs="):
            kept.append(w)
    return " ".join(shlex.quote(w) for w in [*kept, "--logs", "all"])


def command_line(argv: Sequence[str]) -> str:
    """The command as the user typed it, for the report."""
    return " ".join(shlex.quote(a) for a in argv)

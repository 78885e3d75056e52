"""Run many scenarios, once each, in a pool of processes; hand back small results.

A job is one ``Scenario`` and the signals to measure on it. The worker simulates it, computes
the indices (``ipmj.indices.evaluation``), writes the run's MCAP log if asked, and returns a
JSON-friendly dict with the indices, the status and, where asked, a decimated trajectory for
the figures: the parent never receives a whole ``Run``.

A scenario that cannot be built (no tuned gains yet, a bad gain set) is a result with status
``error`` and a reason, never an exception in the parent. A failure of the environment
(``environment_failure``: an ``OSError``, a ``MemoryError``, a plug-in that cannot be loaded)
is no result: it is raised, and fails the batch (a log or a video that cannot be written is
still only noted in the result).
"""

from __future__ import annotations

import collections
import dataclasses
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ipmj.runs.failures import environment_failure
from ipmj.runs.backends import LocalPool, Pool, map_batches, open_pool
from ipmj.runs.scenario import Scenario

__all__ = ["Job", "run_job", "run_jobs_together", "Executor", "run_jobs", "DECIMATE", "short_reason", "BATCH_JOBS",
           "environment_failure", "DERIVED_SIGNALS"]

#: A unit of work for the pool: a picklable module-level function and its one argument.
Task = tuple[Callable[[Any], Any], Any]


#: Keep every DECIMATE-th control tick (1 kHz -> 50 Hz) in the trajectories sent back.
DECIMATE = 20
#: Signals of the trajectories sent back (paper-order state names and the reference).
TRAJECTORY_SIGNALS = ("theta", "x", "x_dot", "reference")
#: Signals a job may ask for (``Job.signals``) that are no column of the run but computed from it:
#: the pendulum's energy less the upright one, J (``ipmj.indices.evaluation.swingup_energy_error``).
DERIVED_SIGNALS = ("pendulum_energy_error",)
#: Most jobs of one configuration and horizon stepped together in a worker (``run_jobs_together``).
BATCH_JOBS = 16


@dataclasses.dataclass(frozen=True)
class Job:
    """One scenario to run.

    Attributes:
        scenario: what to simulate.
        measures: keys of ``ipmj.indices.evaluation.MEASURES`` to compute.
        trajectory: whether to send back a decimated trajectory (for figures).
        log_dir: folder for the MCAP log; None: no log.
        video_dir: folder for an mp4 of the run (``ipmj.output.render.render_video``); None: none.
        log_always: with a ``log_dir``, log the run whatever its end; False: only a run that
            did not complete (fell, diverged, erred), which a caller may delete once it knows
            which it keeps (``reproduce.FailureLogs``).
        signals: more signals in the trajectory, decimated as the others: names of
            ``Run.signal`` (a force, an internal signal) or of ``DERIVED_SIGNALS``; one the run
            does not have is left out.
        events: step signals (a controller's mode) whose changes go back at full rate, in the
            trajectory's ``events``: ``{name: [[t, value], ...]}``, the value taken at each t (s).
    """

    scenario: Scenario
    measures: tuple[str, ...]
    trajectory: bool = False
    log_dir: str | None = None
    video_dir: str | None = None
    log_always: bool = True
    signals: tuple[str, ...] = ()
    events: tuple[str, ...] = ()

    @property
    def cost(self) -> float:
        """A rough relative cost, to start the long jobs first (on the native engine every
        family costs about the bare physics: the horizon)."""
        cost = self.scenario.horizon
        return cost + (20.0 * self.scenario.horizon if self.video_dir else 0.0)


def short_reason(reason: str) -> str:
    """A table-sized form of an error reason (the full one stays in results.json)."""
    if reason.startswith("no tuned gains"):
        return "no tuned gains"
    first = reason.strip().splitlines()[0] if reason.strip() else "error"
    return first if len(first) <= 60 else first[:57] + "..."


def _signal(run: Any, name: str) -> np.ndarray | None:
    """A signal of ``run`` by name (``Run.signal`` or ``DERIVED_SIGNALS``); None if it has none."""
    if name == "pendulum_energy_error":
        from ipmj.indices.evaluation import swingup_energy_error

        return swingup_energy_error(run)
    try:
        return run.signal(name)
    except KeyError:
        return None


def _decimated(run: Any, signals: tuple[str, ...] = (), events: tuple[str, ...] = ()) -> dict[str, Any]:
    n = len(run.time)
    idx = np.arange(0, n, DECIMATE)
    if n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)  # keep the last sample: where a fallen run ended
    out: dict[str, Any] = {"t": run.time[idx].tolist()}
    for name in dict.fromkeys(TRAJECTORY_SIGNALS + tuple(signals)):
        y = _signal(run, name)
        if y is not None:
            out[name] = y[idx].tolist()
    if events:
        out["events"] = {}
        for name in events:
            y = _signal(run, name)
            if y is None:
                continue
            finite = np.isfinite(y[1:]) & np.isfinite(y[:-1])  # a last tick left unevaluated is no change
            changed = np.flatnonzero(finite & (y[1:] != y[:-1])) + 1
            out["events"][name] = [[float(run.time[k]), float(y[k])] for k in changed]
    return out


#: Per worker process: the MJCF text per parameter set (building it is an MJCF rewrite). The plant
#: itself is the process's (``ipmj.plant.mjcf.shared_plant``, which ``run_scenario`` uses: a reused
#: plant gives bit-identical runs, ``tests/test_experiments.py`` checks it).
_XML: dict[Any, str] = {}


def _write_log(run: Any, log_dir: str, scenario: Scenario) -> str:
    from ipmj import log
    from ipmj.plant.parameters import CartPoleParams

    src = run.model_xml_source
    if isinstance(src, CartPoleParams):  # the run builds its MJCF lazily: share it between runs
        if src not in _XML:
            _XML[src] = run.model_xml
        run.model_xml_source = _XML[src]
    path = Path(log_dir) / f"{scenario.stem}.mcap"
    path.parent.mkdir(parents=True, exist_ok=True)
    log.write(run, path)
    return str(path)


def _blank(job: Job) -> dict[str, Any]:
    s = job.scenario
    return {"key": s.key_text, "scenario": s.as_dict(), "horizon": s.horizon,
            "measures": {m: None for m in job.measures}, "trajectory": None, "log": None}


def _refused(out: dict[str, Any], exc: Exception, t0: float) -> dict[str, Any]:
    out.update(status="error", reason=f"{exc}", end_time=0.0, wall_s=time.perf_counter() - t0)
    return out


def run_job(job: Job, *, reuse_plant: bool = True) -> dict[str, Any]:
    """Simulate ``job`` and return its small result (runs in a worker process).

    Returns ``{"key", "scenario", "status", "reason", "end_time", "horizon", "measures":
    {measure: indices | None}, "trajectory": {...} | None, "log": path | None, "wall_s"}``.
    """
    from ipmj.runs.scenario import run_scenario

    s = job.scenario
    t0 = time.perf_counter()
    out = _blank(job)
    try:
        if reuse_plant:
            run = run_scenario(s)
        else:
            from ipmj.plant.parameters import TABLE_I
            from ipmj.plant.mjcf import CartPolePlant

            run = run_scenario(s, plant=CartPolePlant(TABLE_I, configuration=s.configuration))
    except Exception as exc:  # a scenario that cannot be built is a result, not a crash
        if environment_failure(exc, s.controller):
            raise
        return _refused(out, exc, t0)
    return _result(job, run, out, t0)


def run_jobs_together(jobs: list[Job]) -> list[dict[str, Any]]:
    """``run_job`` of each of ``jobs``, in order, their runs stepped together in one MuJoCo
    model per configuration (``ipmj.loop.simulation.simulate_batch``: the same runs, bit for bit, at a
    fraction of the cost); a job's ``wall_s`` is its share of the batch's. Runs in a worker."""
    from ipmj.runs.scenario import run_scenarios

    t0 = time.perf_counter()
    runs = run_scenarios([job.scenario for job in jobs], return_exceptions=True)
    for job, run in zip(jobs, runs):
        if isinstance(run, Exception) and environment_failure(run, job.scenario.controller):
            raise run
    share = (time.perf_counter() - t0) / max(1, len(jobs))
    # As run_job: a scenario that cannot be built (or run) is a result, not a crash.
    return [_refused(_blank(job), run, time.perf_counter() - share) if isinstance(run, Exception)
            else _result(job, run, _blank(job), time.perf_counter() - share) for job, run in zip(jobs, runs)]


def _result(job: Job, run: Any, out: dict[str, Any], t0: float) -> dict[str, Any]:
    """``out`` completed from ``run`` (``run_job``'s result; ``t0``: when its clock started)."""
    from ipmj.indices.evaluation import evaluate
    s = job.scenario
    t = s.task_value
    try:
        for m in job.measures:
            out["measures"][m] = evaluate(run, t, m)["indices"]
    except Exception as exc:
        if environment_failure(exc, s.controller):
            raise  # an index that cannot be computed: the run is reported, not the crash
        out.update(status="error", reason=f"indices failed: {type(exc).__name__}: {exc}",
                   end_time=float(run.end_time))
        out["measures"] = {m: None for m in job.measures}
        _log(job, run, out)
        out["wall_s"] = time.perf_counter() - t0
        return out
    out.update(status=run.status, reason=run.reason, end_time=float(run.end_time))
    if job.trajectory:
        out["trajectory"] = _decimated(run, job.signals, job.events)
    _log(job, run, out)
    if job.video_dir is not None:
        _video(run, job.video_dir, s, out)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _log(job: Job, run: Any, out: dict[str, Any]) -> None:
    """Write the run's log if ``job`` asks for it (``log_always``, or a run that did not
    complete); a log that cannot be written is noted in ``out["log_error"]``, not raised."""
    if job.log_dir is None or (not job.log_always and out["status"] == "completed"):
        return
    try:
        out["log"] = _write_log(run, job.log_dir, job.scenario)
    except (OSError, ValueError, TypeError) as exc:
        out["log_error"] = str(exc)


def _video(run: Any, video_dir: str, scenario: Scenario, out: dict[str, Any]) -> None:
    """Hand the run to ``ipmj.output.render``; failures are noted, not raised."""
    from ipmj.output import render  # lazily: only runs that are rendered need it

    path = Path(video_dir) / f"{scenario.stem}.mp4"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        render.render_video(run, path)
        out["video"] = str(path)
    except Exception as exc:  # no GL, no ffmpeg...: the reproduction goes on without the video
        out["video_error"] = f"{type(exc).__name__}: {exc}"


class Executor:
    """A pool of ``jobs`` workers of ``backend`` (``ipmj.runs.backends``): spawned processes on this
    machine (``local``; the calling process itself when ``jobs`` is 1) or Ray tasks (``ray``,
    a local instance, or the cluster at ``address``).

    ``spawn`` rather than ``fork``: MuJoCo's control callback is process-wide state, and a
    forked child of a parent holding a plant would inherit it. The local workers ignore
    SIGINT: a Ctrl-C reaches the terminal's whole process group, and only the parent acts on
    it (it terminates the pool on the way out).
    """

    def __init__(self, jobs: int, *, backend: str = "local", address: str | None = None) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs}")
        self.jobs = jobs
        self._pool: Pool | None = open_pool(backend, jobs=jobs, address=address)

    def imap(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """Results of ``fn`` over ``items``, in completion order."""
        if isinstance(self._pool, LocalPool):
            return self._pool.imap_unordered(fn, items)
        return map_batches(fn, items, pool=self._pool)

    def run_dynamic(
        self,
        tasks: Iterable[Task],
        then: Callable[[Callable[[Any], Any], Any], Iterable[Task]],
        *,
        urgent: Iterable[Task] = (),
    ) -> None:
        """Run ``tasks`` (``(fn, arg)`` pairs); each result goes to ``then(fn, result)``, which
        may return follow-up tasks: those (and ``urgent``) run before the remaining ``tasks``.

        The pool is fed a few tasks at a time (not all at once as ``imap`` does), so that a
        follow-up (a figure, once its runs are in) overlaps the runs still to come.
        """
        first: collections.deque[Task] = collections.deque(urgent)
        rest: collections.deque[Task] = collections.deque(tasks)
        pool = self._pool
        fns: dict[int, Callable[[Any], Any]] = {}
        while first or rest or pool.pending:
            while (first or rest) and pool.pending < pool.capacity:  # one queued: no worker idles
                fn, arg = (first or rest).popleft()
                fns[pool.submit(fn, arg)] = fn
            ticket, r = pool.next_done()
            fn = fns.pop(ticket)
            first.extend(then(fn, r))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is not None and self._pool is not None:
            self._pool.terminate()
            self._pool = None
        self.close()


def run_jobs(
    jobs: Iterable[Job],
    executor: Executor,
    *,
    progress: bool = True,
    description: str = "runs",
    urgent: Iterable[Task] = (),
    on_result: Callable[[Callable[[Any], Any], Any], Iterable[Task]] | None = None,
) -> dict[tuple, dict[str, Any]]:
    """Run each distinct job once; results keyed by ``Scenario.key``: one run serves every table
    with that key.

    Jobs with the same key are merged (measures united, trajectory if any asks for one).
    ``urgent`` tasks run first; ``on_result(fn, result)`` sees every result (runs' and other
    tasks') and may return follow-up tasks, run as soon as a worker is free.
    """
    merged: dict[tuple, Job] = {}
    for j in jobs:
        k = j.scenario.key
        if k in merged:
            old = merged[k]
            if old.scenario != j.scenario:
                raise ValueError(f"two jobs with key {j.scenario.key_text} differ: {old.scenario} / {j.scenario}")
            measures = tuple(dict.fromkeys(old.measures + j.measures))
            merged[k] = dataclasses.replace(old, measures=measures, trajectory=old.trajectory or j.trajectory,
                                            video_dir=old.video_dir or j.video_dir,
                                            log_always=old.log_always or j.log_always,
                                            signals=tuple(dict.fromkeys(old.signals + j.signals)),
                                            events=tuple(dict.fromkeys(old.events + j.events)))
        else:
            merged[k] = j
    ordered = sorted(merged.values(), key=lambda j: -j.cost)
    groups: dict[tuple, list[Job]] = {}
    for j in ordered:  # the longest first still; one configuration and horizon per batch
        groups.setdefault((j.scenario.configuration, j.scenario.horizon, j.cost), []).append(j)
    batches = [g[i:i + BATCH_JOBS] for g in groups.values() for i in range(0, len(g), BATCH_JOBS)]
    from tqdm import tqdm

    results: dict[tuple, dict[str, Any]] = {}
    urgent = list(urgent)
    with tqdm(total=len(ordered) + len(urgent), desc=description, unit="task", file=sys.stderr,
              disable=not progress, dynamic_ncols=True) as bar:

        def then(fn: Callable[[Any], Any], r: Any) -> list[Task]:
            # A batch's results are handed on one by one, as run_job's would be.
            pairs = [(run_job, x) for x in r] if fn is run_jobs_together else [(fn, r)]
            more = []
            for f, x in pairs:
                if f is run_job:
                    results[Scenario.from_dict(x["scenario"]).key] = x
                more += list(on_result(f, x)) if on_result is not None else []
            if more:
                bar.total += len(more)
                bar.refresh()
            bar.update(len(pairs))
            return more

        executor.run_dynamic([(run_jobs_together, b) for b in batches], then, urgent=urgent)
    return results

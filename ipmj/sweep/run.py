"""A sweep run: the cells not yet in the table go to a backend in batches; rows come back and
are appended as each batch finishes; the maps and the summary are drawn once all are in.

A run **holds** when it completed (did not fall, diverge or err) and its tracked output (the
task's first measure: the cart position for ``position`` and ``balance``, the cart velocity
for ``velocity``) settled within the run (``ipmj.indices.evaluation``'s 2% band, still inside it over
the record's final 5%). A swing-up (``swingup``) holds when it swung up: it has a swing-up time
(the pendulum in its upright band and the cart in its band about 0 to the end of the run); a
run that left the track is ``fell``, with the reason.

A row is a result of the run itself: it fell, diverged, its law refused the cell's plant or
erred inside the loop (``error``, with the reason). A failure of the environment (``OSError``:
a missing file, a full disk; ``MemoryError``; a plug-in that cannot be loaded:
``ipmj.runs.failures.environment_failure``) is not a result: it fails the batch, and the
sweep ends with its rows so far kept. A worker runs the gains ``sweep.json`` records,
handed to it in the batch (``Grid.spec``), never a lookup of its own by gain-set name.

One sweep at a time writes into a folder: ``sweep`` holds ``.sweep.lock`` there (``flock``,
released by the operating system when the process ends, however it ends) and refuses a folder
that another sweep holds (``SweepBusy``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ipmj.runs.backends import map_batches, open_pool
from ipmj.files import write_text
from ipmj.plant.files import BODY
from ipmj.plant.parameters import PLANT_OPTIONS
from ipmj.sweep.grid import PARAM_AXES, Cell, Grid
from ipmj.sweep.results import TABLE_NAME, ResultsTable, index_columns

try:
    import fcntl
except ImportError:  # Windows: no flock
    fcntl = None  # type: ignore[assignment]

__all__ = ["run_batch", "run_cell", "sweep", "batch_size", "GridChanged", "SweepBusy", "sweep_lock",
           "DEFINITION_NAME", "LOCK_NAME", "TARGET_BATCH_SECONDS", "MAX_BATCH"]

DEFINITION_NAME = "sweep.json"
#: The file a sweep holds locked (``fcntl.flock``) in its folder while it runs.
LOCK_NAME = ".sweep.lock"
#: Simulated seconds per batch: enough runs that a task's own cost (more on Ray than locally) is
#: small beside them, and ``run_batch`` steps a batch's runs together, cheaper than one at a time
#: (``benchmarks/bench_sweep.py`` measures the rates).
TARGET_BATCH_SECONDS = 50.0
#: Most runs per batch: a killed sweep loses at most a batch per worker, and one more queued.
MAX_BATCH = 100


class GridChanged(ValueError):
    """The output folder holds a sweep of another grid."""


class SweepBusy(ValueError):
    """Another sweep is writing into the output folder (it holds ``LOCK_NAME``)."""


@contextlib.contextmanager
def sweep_lock(out: str | os.PathLike) -> Iterator[None]:
    """``out/.sweep.lock`` held (an exclusive ``flock``) while the block runs, or ``SweepBusy``
    at once if another process holds it. The operating system releases the lock when the
    process ends, killed or not: no stale lock is ever left. The file stays (removing it would
    let a third sweep lock a new file while a second still holds the old one)."""
    path = Path(out) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
                raise SweepBusy(f"--out {str(out)!r} is busy: another sweep ({holder}) is writing into it (it holds "
                                f"{LOCK_NAME}); wait for it to end, or use another --out") from None
        os.ftruncate(fd, 0)  # who holds it, for the message of a sweep refused
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def _check_spec(spec: dict[str, Any], controllers: Any) -> None:
    """``ValueError`` (raised, not a row) for a spec without the resolved gains of each of
    ``controllers`` (``Grid.spec`` gives them): a worker never looks gains up by name."""
    handed = set(spec.get("gains_data", {})) & set(spec.get("gain_sets", {}))
    missing = sorted({c for c in controllers if c not in handed})
    if missing:
        raise ValueError(f"the spec must hand over the gains of every controller (Grid.spec: gain_sets and "
                         f"gains_data); {', '.join(missing)} missing")


def _head(spec: dict[str, Any], cell: Cell, seed: int) -> dict[str, Any]:
    axes = dict(zip(spec["axes"], cell.values))
    return {**axes, "controller": cell.controller, "gains": spec["gain_sets"][cell.controller], "task": spec["task"],
            "condition": spec["condition"], "configuration": spec["configuration"], "seed_index": cell.seed_index,
            "seed": seed}


def _scenario(spec: dict[str, Any], cell: Cell, seed: int):
    """The cell's ``Scenario``, its plant parameters (``run_scenario``'s ``params``) and its gain
    data: those the spec hands over (``sweep.json``'s), not a lookup here."""
    from ipmj.runs.scenario import Scenario

    axes = dict(zip(spec["axes"], cell.values))
    options = {k: v for k, v in axes.items() if k not in PARAM_AXES}
    for name in ("sensor_noise", "quantization"):  # one number: every channel
        if name in options:
            options[name] = (options[name],) * 4
    options.setdefault("force_limit", spec["force_limit"])
    plant = spec.get("plant") or {}  # a plant file's plant: the grid's centre
    for name in (o.name for o in PLANT_OPTIONS):
        if plant.get(name) and name not in options:
            options[name] = plant[name]
    params = {k: plant[k] for k in BODY if k in plant}
    params.update({k: v for k, v in axes.items() if k in PARAM_AXES})
    s = Scenario(controller=cell.controller, task=spec["task"], condition=spec["condition"],
                 configuration=spec["configuration"], gains=spec["gain_sets"][cell.controller], seed=seed,
                 duration=spec["duration"], reference=spec.get("reference", "step"), **options)
    return s, params, spec["gains_data"][cell.controller]


def _failed(row: dict[str, Any], exc: Exception, t0: float) -> dict[str, Any]:
    """``row`` as a run that erred; a failure of the environment (``environment_failure``) is
    raised instead: it is no result of the cell's."""
    from ipmj.runs.failures import environment_failure

    if environment_failure(exc, row["controller"]):
        raise exc
    row.update(status="error", reason=f"{type(exc).__name__}: {exc}", end_time=0.0, held=False,
               wall_s=time.perf_counter() - t0)
    return row


def _finish_row(row: dict[str, Any], s, run, t0: float) -> dict[str, Any]:
    """``row`` completed from the cell's ``run``: status, indices, whether it held."""
    from ipmj.indices.evaluation import evaluate

    try:
        t = s.task_value
        indices = {m: evaluate(run, t, m)["indices"] for m in dict.fromkeys(m for _, m, _ in index_columns(s.task))}
    except Exception as exc:  # a cell that cannot be run is a row (the environment's failures are raised)
        return _failed(row, exc, t0)
    row.update(status=run.status, reason=run.reason or "", end_time=float(run.end_time))
    for column, measure, name in index_columns(s.task):
        idx = indices[measure]
        row[column] = None if idx is None else idx.get(name)
    tracked = indices[next(iter(indices))]
    row["held"] = run.status == "completed" and tracked is not None and tracked.get("settling_time") is not None
    row["wall_s"] = time.perf_counter() - t0
    return row


def run_cell(spec: dict[str, Any], cell: Cell, seed: int) -> dict[str, Any]:
    """One run of the grid and its row, alone: the cell's plant, its seed, its indices (the
    reference ``run_batch``'s rows equal)."""
    from ipmj.runs.scenario import run_scenario

    _check_spec(spec, (cell.controller,))
    t0 = time.perf_counter()
    row = _head(spec, cell, seed)
    try:
        s, params, gains = _scenario(spec, cell, seed)
        run = run_scenario(s, gains=gains, params=params)
    except Exception as exc:  # a cell that cannot be run is a row (the environment's failures are raised)
        return _failed(row, exc, t0)
    return _finish_row(row, s, run, t0)


def run_batch(batch: tuple[dict[str, Any], list[tuple[Cell, int]]]) -> list[dict[str, Any]]:
    """The rows of a batch ``(spec, [(cell, seed), ...])`` (a module-level function: picklable),
    its runs stepped together in one MuJoCo model (``ipmj.loop.simulation.simulate_batch``: the rows of
    ``run_cell``, bit for bit, wall times aside; a row's ``wall_s`` is its share of the batch's)."""
    from ipmj.runs.scenario import run_scenarios

    spec, cells = batch
    _check_spec(spec, (cell.controller for cell, _ in cells))
    t0 = time.perf_counter()
    rows: list[dict[str, Any] | None] = [None] * len(cells)
    prepared = {}
    for i, (cell, seed) in enumerate(cells):
        try:
            prepared[i] = _scenario(spec, cell, seed)
        except Exception as exc:  # a cell that cannot be run is a row (the environment's failures are raised)
            rows[i] = _failed(_head(spec, cell, seed), exc, t0)
    members = list(prepared)
    runs = run_scenarios([prepared[i][0] for i in members], params=[prepared[i][1] for i in members],
                         gains=[prepared[i][2] for i in members], return_exceptions=True)
    share = (time.perf_counter() - t0) / max(1, len(cells))
    for i, run in zip(members, runs):
        row, start = _head(spec, *cells[i]), time.perf_counter() - share
        rows[i] = _failed(row, run, start) if isinstance(run, Exception) else _finish_row(row, prepared[i][0], run,
                                                                                           start)
    return rows  # type: ignore[return-value]


def batch_size(grid: Grid, pending: int, workers: int) -> int:
    """Runs per batch: about ``TARGET_BATCH_SECONDS`` simulated, at most ``MAX_BATCH``, and
    small enough that every worker gets four batches or more."""
    by_time = max(1, int(TARGET_BATCH_SECONDS // grid.duration))
    spread = max(1, math.ceil(pending / (4 * workers)))
    return max(1, min(by_time, MAX_BATCH, spread))


def _check_definition(out: Path, grid: Grid) -> dict[str, Any]:
    """The grid's definition, written to ``out/sweep.json``, or checked against the one there."""
    path = out / DEFINITION_NAME
    mine = grid.definition()  # ValueError: no such gain set
    if path.exists():
        try:
            theirs = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise GridChanged(f"{path} is not a sweep definition ({exc}); use another --out") from None
        if theirs != mine:
            changed = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise GridChanged(f"{out} holds a sweep of another grid ({', '.join(changed)} differ from "
                              f"{DEFINITION_NAME}'s); run it with the same options, or use another --out")
    elif (out / TABLE_NAME).exists():
        raise GridChanged(f"{out} has a {TABLE_NAME} but no {DEFINITION_NAME}: not a sweep to resume; "
                          "use another --out")
    else:
        write_text(path, json.dumps(mine, indent=2) + "\n")
    return mine


def _batches(grid: Grid, spec: dict[str, Any], done: set[tuple],
             size: int) -> Iterator[tuple[dict[str, Any], list[tuple[Cell, int]]]]:
    batch: list[tuple[Cell, int]] = []
    for cell in grid.cells():
        if cell.key in done:
            continue
        batch.append((cell, grid.seed_of(cell)))
        if len(batch) == size:
            yield spec, batch
            batch = []
    if batch:
        yield spec, batch


def sweep(
    grid: Grid,
    out: str | Path,
    *,
    jobs: int | None = 1,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    maps: bool = True,
    command: str = "",
    on_rows: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Run every cell of ``grid`` missing from ``out/results.csv`` and draw the maps.

    ``out`` gets ``sweep.json`` (the grid and each controller's resolved gains, which every
    worker runs; a different grid there is refused: ``GridChanged``),
    ``results.csv`` (``ipmj.sweep.results``), and once every run is in, ``SUMMARY.md`` and a
    heatmap per controller (and per slice of the third and later axes) (``ipmj.sweep.maps``).
    ``on_rows(n)``: called with the table's row count after each batch. A cell whose row is an
    ``error`` runs again (its new row replaces it). While it runs the sweep holds
    ``out/.sweep.lock``: a second sweep into ``out`` meanwhile is refused (``SweepBusy``).
    A failure of the environment in a run (a missing file, no memory, a plug-in that cannot be
    loaded) is raised, the rows so far kept.

    Returns ``{"runs", "ran", "failed", "dropped", "wall_s", "maps": [paths], "summary": path}``.
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with sweep_lock(out):
        return _sweep(grid, out, t0, jobs=jobs, backend=backend, address=address, progress=progress, maps=maps,
                      command=command, on_rows=on_rows)


def _sweep(grid: Grid, out: Path, t0: float, *, jobs: int | None, backend: str, address: str | None, progress: bool,
           maps: bool, command: str, on_rows: Callable[[int], None] | None) -> dict[str, Any]:
    """``sweep``'s work, its lock held."""
    from tqdm import tqdm

    definition = _check_definition(out, grid)
    spec = grid.spec(gains_data=definition["gains_data"])  # the workers run sweep.json's gains
    ran = 0
    with ResultsTable(out / TABLE_NAME, grid) as table:
        dropped = table.dropped
        pending = grid.n_runs - len(table.done)
        if pending:
            with open_pool(backend, jobs=jobs, address=address) as pool, \
                    tqdm(total=grid.n_runs, initial=len(table.done), desc="sweep", unit="run", file=sys.stderr,
                         disable=not progress, dynamic_ncols=True) as bar:
                bar.set_postfix_str(f"failed {table.failed}, left {pending}")
                size = batch_size(grid, pending, pool.workers)
                for rows in map_batches(run_batch, _batches(grid, spec, table.done, size), pool=pool):
                    table.append(rows)
                    ran += len(rows)
                    bar.set_postfix_str(f"failed {table.failed}, left {pending - ran}", refresh=False)
                    bar.update(len(rows))
                    if on_rows is not None:
                        on_rows(table.rows)
        table.sort()
        failed = table.failed
    result: dict[str, Any] = {"runs": grid.n_runs, "ran": ran, "failed": failed, "dropped": dropped,
                              "maps": [], "summary": None}
    if maps:
        from ipmj.sweep.maps import draw_maps, write_summary

        result["maps"] = [str(p) for p in draw_maps(grid, out)]
        result["summary"] = str(write_summary(grid, out, command=command))
    result["wall_s"] = time.perf_counter() - t0
    return result

"""A sweep run: the cells not yet in the table go to a backend in batches; rows come back and
are appended as each batch finishes; the maps and the summary are drawn once all are in.

A run **holds** when it completed (did not fall, diverge or err) and its tracked output (the
task's first measure: the cart position for ``position`` and ``balance``, the cart velocity
for ``velocity``) settled within the run (``ipmj.evaluation``'s 2% band, still inside it over
the record's final 5%).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ipmj.backends import map_batches, open_pool
from ipmj.files import write_text
from ipmj.plant_files import BODY
from ipmj.sweep.grid import PARAM_AXES, Cell, Grid
from ipmj.sweep.results import TABLE_NAME, ResultsTable, index_columns
from ipmj.gainsets import default_gain_set

__all__ = ["run_batch", "run_cell", "sweep", "batch_size", "GridChanged", "DEFINITION_NAME", "TARGET_BATCH_SECONDS",
           "MAX_BATCH"]

DEFINITION_NAME = "sweep.json"
#: Simulated seconds per batch: enough runs that a task's own cost (more on Ray than locally) is
#: small beside them, and ``run_batch`` steps a batch's runs together, cheaper than one at a time
#: (``benchmarks/bench_sweep.py`` measures the rates).
TARGET_BATCH_SECONDS = 50.0
#: Most runs per batch: a killed sweep loses at most a batch per worker, and one more queued.
MAX_BATCH = 100


class GridChanged(ValueError):
    """The output folder holds a sweep of another grid."""


def _head(spec: dict[str, Any], cell: Cell, seed: int) -> dict[str, Any]:
    axes = dict(zip(spec["axes"], cell.values))
    gains = spec["gains"] if spec["gains"] is not None else default_gain_set(
        cell.controller, task=spec["task"], configuration=spec["configuration"])
    return {**axes, "controller": cell.controller, "gains": gains, "task": spec["task"],
            "condition": spec["condition"], "configuration": spec["configuration"], "seed_index": cell.seed_index,
            "seed": seed}


def _scenario(spec: dict[str, Any], cell: Cell, seed: int):
    """The cell's ``Scenario`` and its plant parameters (``run_scenario``'s ``params``)."""
    from ipmj.scenario import Scenario

    axes = dict(zip(spec["axes"], cell.values))
    options = {k: v for k, v in axes.items() if k not in PARAM_AXES}
    for name in ("sensor_noise", "quantization"):  # one number: every channel
        if name in options:
            options[name] = (options[name],) * 4
    options.setdefault("force_limit", spec["force_limit"])
    plant = spec.get("plant") or {}  # a plant file's plant: the grid's centre
    for name in ("cart_damping", "pivot_damping", "cart_coulomb"):
        if plant.get(name) and name not in options:
            options[name] = plant[name]
    params = {k: plant[k] for k in BODY if k in plant}
    params.update({k: v for k, v in axes.items() if k in PARAM_AXES})
    s = Scenario(controller=cell.controller, task=spec["task"], condition=spec["condition"],
                 configuration=spec["configuration"], gains=spec["gains"], seed=seed, duration=spec["duration"],
                 **options)
    return s, params


def _failed(row: dict[str, Any], exc: Exception, t0: float) -> dict[str, Any]:
    row.update(status="error", reason=f"{type(exc).__name__}: {exc}", end_time=0.0, held=False,
               wall_s=time.perf_counter() - t0)
    return row


def _finish_row(row: dict[str, Any], s, run, t0: float) -> dict[str, Any]:
    """``row`` completed from the cell's ``run``: status, indices, whether it held."""
    from ipmj.evaluation import evaluate
    from ipmj.references import task as get_task

    try:
        t = get_task(s.task)
        indices = {m: evaluate(run, t, m)["indices"] for m in dict.fromkeys(m for _, m, _ in index_columns(s.task))}
    except Exception as exc:  # a cell that cannot be run is a row, not a crash of the sweep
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
    from ipmj.scenario import run_scenario

    t0 = time.perf_counter()
    row = _head(spec, cell, seed)
    try:
        s, params = _scenario(spec, cell, seed)
        run = run_scenario(s, params=params)
    except Exception as exc:  # a cell that cannot be run is a row, not a crash of the sweep
        return _failed(row, exc, t0)
    return _finish_row(row, s, run, t0)


def run_batch(batch: tuple[dict[str, Any], list[tuple[Cell, int]]]) -> list[dict[str, Any]]:
    """The rows of a batch ``(spec, [(cell, seed), ...])`` (a module-level function: picklable),
    its runs stepped together in one MuJoCo model (``ipmj.sim.simulate_batch``: the rows of
    ``run_cell``, bit for bit, wall times aside; a row's ``wall_s`` is its share of the batch's)."""
    from ipmj.scenario import run_scenarios

    spec, cells = batch
    t0 = time.perf_counter()
    rows: list[dict[str, Any] | None] = [None] * len(cells)
    prepared = {}
    for i, (cell, seed) in enumerate(cells):
        try:
            prepared[i] = _scenario(spec, cell, seed)
        except Exception as exc:  # a cell that cannot be run is a row, not a crash of the sweep
            rows[i] = _failed(_head(spec, cell, seed), exc, t0)
    members = list(prepared)
    runs = run_scenarios([prepared[i][0] for i in members], params=[prepared[i][1] for i in members],
                         return_exceptions=True)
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


def _check_definition(out: Path, grid: Grid) -> None:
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


def _batches(grid: Grid, done: set[tuple], size: int) -> Iterator[tuple[dict[str, Any], list[tuple[Cell, int]]]]:
    spec = grid.spec()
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

    ``out`` gets ``sweep.json`` (the grid; a different one there is refused: ``GridChanged``),
    ``results.csv`` (``ipmj.sweep.results``), and once every run is in, ``SUMMARY.md`` and a
    heatmap per controller (and per slice of the third and later axes) (``ipmj.sweep.maps``).
    ``on_rows(n)``: called with the table's row count after each batch.

    Returns ``{"runs", "ran", "failed", "dropped", "wall_s", "maps": [paths], "summary": path}``.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_definition(out, grid)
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
                for rows in map_batches(run_batch, _batches(grid, table.done, size), pool=pool):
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

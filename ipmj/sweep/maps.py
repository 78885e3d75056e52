"""A finished sweep's robustness maps and ``SUMMARY.md``.

Per controller, one PNG with two heatmaps over the first two axes: the fraction of seeds that
held (``ipmj.sweep.run``: completed and the tracked output settled) and the median settling
time of the tracked output over the seeds that held (blank where none did). With one axis the
maps are one row; with three or more, one PNG per slice (per value of the third and later
axes). ``SUMMARY.md`` names, per controller, the bounds of the stable region: the smallest
and largest value of each axis over the cells where every seed held, and says whether that
region is a box (every cell inside the bounds held). A swing-up sweep (``--task swingup``) maps
the fraction of seeds that swung up (a run that left the track is ``fell``) and the median
swing-up time.
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ipmj.files import atomic_path, write_text
from ipmj.sweep.grid import AXES, Grid
from ipmj.sweep.results import TABLE_NAME, index_columns, read_rows
from ipmj.gains.plugins import spec_stem

__all__ = ["aggregate", "endings", "stable_region", "draw_maps", "write_summary", "SUMMARY_NAME"]

SUMMARY_NAME = "SUMMARY.md"


def aggregate(grid: Grid, out: Path) -> dict[str, dict[tuple[float, ...], dict[str, Any]]]:
    """Per controller and point of the axes: ``{"runs", "held", "settling": [s, ...]}``
    (settling times of the tracked output of the runs that held), read from the table."""
    settle = index_columns(grid.task)[0][0]
    acc: dict[str, dict[tuple[float, ...], dict[str, Any]]] = {
        c: {p: {"runs": 0, "held": 0, "settling": []} for p in grid.points()} for c in grid.controllers}
    for row in read_rows(Path(out) / TABLE_NAME):
        point = tuple(float(row[a]) + 0.0 for a in grid.axis_names)
        entry = acc[row["controller"]][point]
        entry["runs"] += 1
        if row["held"] == "1":
            entry["held"] += 1
            entry["settling"].append(float(row[settle]))
    return acc


def endings(grid: Grid, out: Path) -> dict[str, dict[str, Any]]:
    """Per controller, how its runs that did not complete ended: ``{"statuses": {status:
    count}, "errors": {reason: count}}`` (an error's reason says what the law did: worth
    reading; a fall's or divergence's numbers differ run by run)."""
    acc: dict[str, dict[str, Any]] = {c: {"statuses": {}, "errors": {}} for c in grid.controllers}
    for row in read_rows(Path(out) / TABLE_NAME):
        if row["status"] == "completed":
            continue
        e = acc[row["controller"]]
        e["statuses"][row["status"]] = e["statuses"].get(row["status"], 0) + 1
        if row["status"] == "error":
            e["errors"][row["reason"]] = e["errors"].get(row["reason"], 0) + 1
    return acc


def _fraction(e: dict[str, Any]) -> float:
    return e["held"] / e["runs"] if e["runs"] else math.nan


def stable_region(grid: Grid, cells: dict[tuple[float, ...], dict[str, Any]]) -> dict[str, Any]:
    """The cells where every seed held: their bounds per axis, their count, and whether they
    fill the box those bounds span (``box``; ``holes``: cells in the box that did not all hold)."""
    stable = [p for p, e in cells.items() if e["runs"] == grid.seeds and e["held"] == grid.seeds]
    if not stable:
        return {"cells": 0, "of": len(cells), "bounds": None, "box": False, "holes": 0}
    bounds = {a.name: (min(p[i] for p in stable), max(p[i] for p in stable)) for i, a in enumerate(grid.axes)}
    inside = [p for p in cells if all(bounds[a.name][0] <= p[i] <= bounds[a.name][1] for i, a in enumerate(grid.axes))]
    holes = len(inside) - len(stable)
    return {"cells": len(stable), "of": len(cells), "bounds": bounds, "box": holes == 0, "holes": holes}


def _slices(grid: Grid) -> Iterator[tuple[tuple[float, ...], str]]:
    """Values of the axes after the first two, and a file-name tag for each (empty for none)."""
    rest = grid.axes[2:]
    for values in itertools.product(*(a.values for a in rest)):
        yield values, "".join(f"_{a.name}={v:g}" for a, v in zip(rest, values))


def _words(task: str) -> dict[str, str]:
    """The maps' titles and the summary's sentence on what holding means, for ``task``."""
    if task == "swingup":
        return {"held": "fraction of seeds that swung up", "time": "median swing-up time, s",
                "holds": "A run *holds* when it completed (did not leave the track, diverge or err) and swung up: "
                         "the pendulum in the task's upright band and the cart in its band about 0, to the end of "
                         "the run (`ipmj.indices.evaluation`'s swing-up time)."}
    return {"held": "fraction of seeds that held", "time": "median settling time, s",
            "holds": "A run *holds* when it completed (did not fall, diverge or err) and its tracked output "
                     f"({index_columns(task)[0][1]}) settled within the run."}


def _label(name: str) -> str:
    kind = AXES[name]
    return f"{name}, {kind.unit}"


def draw_maps(grid: Grid, out: Path) -> list[Path]:
    """The heatmap PNGs (written whole); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import patheffects

    acc = aggregate(grid, out)
    words = _words(grid.task)
    xa = grid.axes[0]
    ya = grid.axes[1] if len(grid.axes) > 1 else None
    xs, ys = xa.values, (ya.values if ya else (None,))
    paths = []
    for controller in grid.controllers:
        for rest, tag in _slices(grid):
            held = np.full((len(ys), len(xs)), np.nan)
            settle = np.full((len(ys), len(xs)), np.nan)
            for i, y in enumerate(ys):
                for j, x in enumerate(xs):
                    e = acc[controller][(x,) + ((y,) if ya else ()) + rest]
                    held[i, j] = _fraction(e)
                    settle[i, j] = statistics.median(e["settling"]) if e["settling"] else np.nan
            fig, axs = plt.subplots(1, 2, figsize=(10, 3.2 + 0.25 * len(ys)), constrained_layout=True)
            for ax, data, title, cmap, fmt, lim in (
                    (axs[0], held, words["held"], "RdYlGn", "{:.2f}", (0.0, 1.0)),
                    (axs[1], settle, words["time"], "viridis_r", "{:.2f}", (None, None))):
                masked = np.ma.masked_invalid(data)
                cm = plt.get_cmap(cmap).with_extremes(bad="0.85")
                im = ax.imshow(masked, origin="lower", aspect="auto", cmap=cm, vmin=lim[0], vmax=lim[1])
                for (i, j), v in np.ndenumerate(data):
                    ax.text(j, i, "-" if np.isnan(v) else fmt.format(v), ha="center", va="center", fontsize=8,
                            path_effects=[patheffects.withStroke(linewidth=2, foreground="white")])
                ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs])
                ax.set_xlabel(_label(xa.name))
                if ya:
                    ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys])
                    ax.set_ylabel(_label(ya.name))
                else:
                    ax.set_yticks([])
                ax.set_title(title)
                fig.colorbar(im, ax=ax)
            where = ", ".join(f"{a.name} = {v:g}" for a, v in zip(grid.axes[2:], rest))
            fig.suptitle(f"{controller} ({grid.gains_of(controller)} gains), {grid.task}, {grid.configuration}, {grid.condition}: "
                         f"{grid.seeds} seed{'s' if grid.seeds > 1 else ''} per cell" + (f"; {where}" if where else ""))
            path = Path(out) / f"{spec_stem(controller)}{tag}.png"
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format="png", dpi=100)
            plt.close(fig)
            paths.append(path)
    return paths


def write_summary(grid: Grid, out: Path, *, command: str = "") -> Path:
    """``SUMMARY.md`` (written whole): the grid, what "held" means, and per controller the runs
    that held and the stable region's bounds."""
    acc = aggregate(grid, out)
    lines = ["# Sweep summary", ""]
    if command:
        lines += ["```", command, "```", ""]
    axes = "; ".join(f"{a.name} ({AXES[a.name].description}, {AXES[a.name].unit}): "
                     + ", ".join(f"{v:g}" for v in a.values) for a in grid.axes)
    lines += [f"Task {grid.task}, configuration {grid.configuration}, condition {grid.condition}, "
              f"{grid.gains or 'tuned (plug-ins: their default)'} gains, {grid.duration:g} s runs, force limit "
              f"{'none' if math.isinf(grid.force_limit) else f'{grid.force_limit:g} N'}, {grid.seeds} seed(s) per cell. "
              f"Controllers designed on the nominal model (Table I); the axes vary the plant they run on.",
              "", f"Axes: {axes}.", "",
              _words(grid.task)["holds"] + " The *stable region* is the set of "
              "cells where every seed held; its bounds are the smallest and largest value of each axis there.", ""]
    ends = endings(grid, out)
    for c in grid.controllers:
        cells = acc[c]
        runs = sum(e["runs"] for e in cells.values())
        held = sum(e["held"] for e in cells.values())
        region = stable_region(grid, cells)
        lines.append(f"## {c}")
        lines.append("")
        lines.append(f"- {held} of {runs} runs held; every seed held in {region['cells']} of {region['of']} cells.")
        if ends[c]["statuses"]:
            lines.append("- Did not complete: " + ", ".join(f"{n} {status}" for status, n in ends[c]["statuses"].items())
                         + "".join(f"; {n} with `{why}`" for why, n in list(ends[c]["errors"].items())[:3]) + ".")
        if region["bounds"] is None:
            lines.append("- Stable region: none (no cell where every seed held).")
        else:
            for name, (lo, hi) in region["bounds"].items():
                lines.append(f"- {name}: {lo:g} to {hi:g} {AXES[name].unit}")
            lines.append("- The region is a box: every cell within these bounds held." if region["box"] else
                         f"- The region is not a box: {region['holes']} cell(s) within these bounds did not "
                         "hold for every seed (see the maps).")
        lines.append("")
    lines.append("Files: `results.csv` (one row per run), " + ", ".join(
        f"`{spec_stem(c)}{tag}.png`" for c in grid.controllers for _, tag in _slices(grid)) + ".")
    path = Path(out) / SUMMARY_NAME
    write_text(path, "\n".join(lines) + "\n")
    return path

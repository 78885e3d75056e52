"""Convergence curves of the tuning searches: best-so-far cost against evaluations.

A search record is what ``ipmj tune`` writes under ``search.<family>.<configuration>.<task>``
of the gains file (``ipmj.tuning``): its ``restarts``, each with a ``history`` of
``[evaluation, best so far]`` pairs (evaluations counted over the whole search, the points
where the best improved and the last one). ``plot_convergence`` draws one search, one step line
per restart; ``plot_all_convergence`` one panel per search of a gains file. Matplotlib's Agg
backend; files written whole (``ipmj.files``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ipmj.files import atomic_path

__all__ = ["plot_convergence", "plot_all_convergence", "searches", "DPI"]

DPI = 90


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def searches(data: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """``(family/configuration/task, record)`` of every search of gains-file ``data`` that ran
    (a record that only points to ``same_problem_as`` is left out), in the file's order."""
    out = []
    for f, by_conf in data.get("search", {}).items():
        for c, by_task in by_conf.items():
            for t, record in by_task.items():
                if "same_problem_as" not in record and record.get("restarts"):
                    out.append((f"{f}/{c}/{t}", record))
    return out


def _draw(ax, record: Mapping[str, Any], title: str) -> None:
    for i, restart in enumerate(record["restarts"]):
        pts = restart.get("history") or []
        if not pts:
            continue
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        ax.step(xs, ys, where="post", label=f"restart {i + 1}: {restart['best']:.4g}"
                + (" (stalled)" if restart.get("stalled") else ""))
    finite = [p[1] for r in record["restarts"] for p in (r.get("history") or []) if math.isfinite(p[1])]
    if finite and min(finite) > 0 and max(finite) / min(finite) > 20:
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(_null_locator())  # decades only: minor ticks cost most of a log panel's drawing
    # A fixed title height and legend corner: matplotlib's automatic ones measure every text
    # of the panel; the best-so-far curves fall from the upper left, so the upper right is free.
    ax.set_title(f"{title}: {'converged' if record.get('converged') else 'not converged'}, "
                 f"{record.get('evaluations', '?')} evaluations", fontsize=8, y=1.0)
    ax.set_xlabel("evaluations", fontsize=7)
    ax.set_ylabel("best cost so far", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="upper right")


def _null_locator():
    from matplotlib.ticker import NullLocator

    return NullLocator()


def plot_convergence(record: Mapping[str, Any], path: str | Path, *, title: str = "search") -> str:
    """Draw one search ``record`` (module docstring) to the PNG ``path``; returns the path."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.2))
    _draw(ax, record, title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")  # the temporary name says nothing of the format
    plt.close(fig)
    return str(path)


def _fixed_margins(fig, rows: int, columns: int, *, panel: tuple[float, float]) -> None:
    """Margins of a grid of ``panel``-sized (inches) panels set in inches, room for each
    panel's title, labels and tick labels: what ``tight_layout`` would find, without measuring
    every text of every panel (most of the figure's drawing time with 30 panels)."""
    w, h = panel
    left, right, top, bottom, gap_x, gap_y = 0.6, 0.15, 0.3, 0.45, 0.75, 0.8  # inches
    fig.subplots_adjust(left=left / (w * columns), right=1 - right / (w * columns),
                        top=1 - top / (h * rows), bottom=bottom / (h * rows),
                        wspace=gap_x / (w - (left + right + gap_x * (columns - 1)) / columns),
                        hspace=gap_y / (h - (top + bottom + gap_y * (rows - 1)) / rows))


def plot_all_convergence(data: Mapping[str, Any], path: str | Path, *, columns: int = 3) -> str:
    """Draw every search of gains-file ``data`` (``searches``), one panel each, to the PNG
    ``path``; returns the path. ``ValueError`` if ``data`` records no search."""
    found = searches(data)
    if not found:
        raise ValueError("data records no search (a gains file written by ipmj tune has \"search\" records)")
    plt = _plt()
    rows = math.ceil(len(found) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 2.8 * rows), squeeze=False)
    for ax, (name, record) in zip(axes.flat, found):
        _draw(ax, record, name)
    for ax in list(axes.flat)[len(found):]:
        ax.axis("off")
    _fixed_margins(fig, rows, columns, panel=(4.2, 2.8))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    plt.close(fig)
    return str(path)

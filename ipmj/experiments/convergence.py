"""Convergence curves of the tuning searches: best-so-far cost against evaluations.

A search record is what ``ipmj tune`` writes under ``search.<family>.<configuration>.<task>``
of the gains file (``ipmj.tuning``): its ``restarts``, each with a ``history`` of
``[evaluation, best so far]`` pairs (evaluations counted over the whole search, the points
where the best improved and the last one). ``plot_convergence`` draws one search, one step line
per restart; ``plot_all_convergence`` one panel per search of a gains file. Matplotlib's Agg
backend; files written whole (``ipmj.files``).

``tuned_figure`` gives the figure of the tuned gains in use. The shipped gains' figure ships
too (``ipmj/tuned_gains_convergence.png``, drawn by ``python -m ipmj.experiments.convergence``):
drawing its 30 panels costs every reproduction seconds of CPU. The PNG records the key it was
drawn under (``figure_key``: the gains file's text and this module's code), so it is copied
only where the gains file and the drawing code are the ones it was drawn from, and drawn
anew otherwise.
"""

from __future__ import annotations

import hashlib
import math
import shutil
import struct
import sys
import zlib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from ipmj.files import atomic_path
from ipmj.gains.sets import search_ending

__all__ = ["plot_convergence", "plot_all_convergence", "searches", "figure_key", "recorded_key", "tuned_figure",
           "SHIPPED_FIGURE", "KEY_FIELD", "DPI"]

DPI = 90
#: The shipped tuned gains' convergence figure, in ``ipmj/``.
SHIPPED_FIGURE = "tuned_gains_convergence.png"
#: The PNG text field holding the key a figure was drawn under.
KEY_FIELD = "ipmj-figure-key"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def figure_key(gains_text: str) -> str:
    """What ``plot_all_convergence``'s figure of a gains file depends on, as a SHA-256 hex
    digest: the file's text and this module's source (its drawing code)."""
    h = hashlib.sha256(gains_text.encode())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def recorded_key(path: str | Path) -> str | None:
    """The key a PNG was drawn under (its ``KEY_FIELD`` text chunk), or None: no such chunk,
    not a PNG, or no file."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return None
    if not data.startswith(_PNG_SIGNATURE):
        return None
    at = len(_PNG_SIGNATURE)
    while at + 8 <= len(data):
        (length,), kind = struct.unpack(">I", data[at:at + 4]), data[at + 4:at + 8]
        body = data[at + 8:at + 8 + length]
        if kind == b"tEXt" and b"\0" in body:
            name, text = body.split(b"\0", 1)
            if name.decode("latin-1") == KEY_FIELD:
                crc = data[at + 8 + length:at + 12 + length]
                ok = len(crc) == 4 and struct.unpack(">I", crc)[0] == zlib.crc32(kind + body)
                return text.decode("latin-1") if ok else None
        if kind == b"IEND":
            return None
        at += 12 + length
    return None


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
    ax.set_title(f"{title}: {search_ending(record)}, "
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


def plot_all_convergence(data: Mapping[str, Any], path: str | Path, *, columns: int = 3,
                         key: str | None = None) -> str:
    """Draw every search of gains-file ``data`` (``searches``), one panel each, to the PNG
    ``path`` (``key``, if given, recorded in it: ``recorded_key``); returns the path.
    ``ValueError`` if ``data`` records no search."""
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
        fig.savefig(tmp, dpi=DPI, format="png", metadata={KEY_FIELD: key} if key else None)
    plt.close(fig)
    return str(path)


def _shipped_figure() -> Path:
    return Path(str(resources.files("ipmj").joinpath(SHIPPED_FIGURE)))


def tuned_figure(path: str | Path) -> str | None:
    """The convergence figure of the tuned gains in use (``ipmj.gains.sets.tuned_gains_text``)
    at ``path``: the shipped figure copied where it was drawn under this file's key, else drawn
    (and keyed). None where the file records no search; its errors (unreadable, not JSON) raise."""
    import json

    from ipmj.gains import sets as gainsets

    text = gainsets.tuned_gains_text()
    data = json.loads(text)
    if not searches(data):
        return None
    key = figure_key(text)
    shipped = _shipped_figure()
    if recorded_key(shipped) == key:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            shutil.copyfile(shipped, tmp)
        return str(path)
    return plot_all_convergence(data, path, key=key)


def _draw_shipped() -> tuple[str, int, str]:
    """The shipped gains' figure drawn into ipmj/ under its key: (path, searches, key)."""
    import json

    from ipmj.gains import sets as gainsets

    text = resources.files("ipmj").joinpath(gainsets.TUNED_GAINS_FILE).read_text()
    data, key = json.loads(text), figure_key(text)
    return plot_all_convergence(data, _shipped_figure(), key=key), len(searches(data)), key


def main(argv: list[str] | None = None) -> int:
    """``python -m ipmj.experiments.convergence``: draw the shipped gains' figure into ipmj/
    (after a tune is shipped, or this module's drawing changed)."""
    if argv if argv is not None else sys.argv[1:]:
        print("usage: python -m ipmj.experiments.convergence  (no options: draws ipmj/" + SHIPPED_FIGURE + ")",
              file=sys.stderr)
        return 2
    out, count, key = _draw_shipped()
    print(f"{out}: {count} searches, key {key[:12]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

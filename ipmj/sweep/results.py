"""``DIR/results.csv``: one row per run, appended as runs finish, read back to resume.

The table is written a row at a time and flushed, so that memory stays flat however large the
grid and a killed sweep loses only the runs in flight. A kill can leave a last line cut short:
reading the table back drops every line that is not whole (no final newline, the wrong number
of fields, a cell not of the grid, a cell already seen) and rewrites the table without them
(whole, ``ipmj.files``) before anything is appended. A finished sweep's table is rewritten
sorted by cell, so that two finished sweeps of one grid have the same table, wall times aside.

Numbers are written as Python's ``repr`` (they read back exactly); a missing index (a run
that fell, a response that never settled) is an empty field.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from ipmj.evaluation import MEASURES, measures_for
from ipmj.files import atomic_path
from ipmj.sweep.grid import Cell, Grid

__all__ = ["columns", "index_columns", "STEP_INDICES", "REGULATION_INDICES", "EFFORT_INDICES", "format_row",
           "parse_row", "ResultsTable", "read_rows", "TABLE_NAME"]

TABLE_NAME = "results.csv"
#: The indices kept per measure (``ipmj.evaluation``), by kind, and the force indices (of the
#: whole run, once).
STEP_INDICES = ("settling_time", "overshoot_pct", "steady_state_error", "rise_time")
REGULATION_INDICES = ("settling_time", "overshoot_pct", "peak")
EFFORT_INDICES = ("peak_force", "control_effort")
#: The columns before the indices (after the axes) and the last one.
RUN_COLUMNS = ("controller", "gains", "task", "condition", "configuration", "seed_index", "seed", "status",
               "reason", "end_time", "held")
LAST_COLUMNS = ("wall_s",)


def index_columns(task: str) -> list[tuple[str, str, str]]:
    """``(column, measure, index)`` of the task's indices: ``x_settling_time`` is the cart
    position's settling time (columns named by the measure's signal)."""
    out = []
    for measure in measures_for(task):
        signal, kind = MEASURES[measure]
        for name in STEP_INDICES if kind == "step" else REGULATION_INDICES:
            out.append((f"{signal}_{name}", measure, name))
    first = measures_for(task)[0]
    out += [(name, first, name) for name in EFFORT_INDICES]
    return out


def columns(grid: Grid) -> list[str]:
    """The table's header: the axes, the run's identity and end, the indices, the wall time."""
    return [*grid.axis_names, *RUN_COLUMNS, *(c for c, _, _ in index_columns(grid.task)), *LAST_COLUMNS]


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value)
    return " ".join(str(value).split())  # one line: a reason never breaks the row


def format_row(row: dict[str, Any], header: list[str]) -> str:
    """``row`` as one CSV line (with its newline)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_text(row.get(c)) for c in header])
    return buf.getvalue()


def parse_row(fields: list[str], header: list[str], grid: Grid) -> tuple[Cell, dict[str, str]]:
    """The cell of a row read back (its fields as text); ``ValueError`` if it is not one of the grid's."""
    if len(fields) != len(header):
        raise ValueError(f"{len(fields)} fields, {len(header)} expected")
    row = dict(zip(header, fields))
    values = tuple(float(row[a]) + 0.0 for a in grid.axis_names)
    cell = Cell(row["controller"], values, int(row["seed_index"]))
    if cell.controller not in grid.controllers or not 0 <= cell.seed_index < grid.seeds:
        raise ValueError("not a cell of the grid")
    for axis, v in zip(grid.axes, values):
        if v not in axis.values:
            raise ValueError(f"{axis.name} = {v!r} is not a value of the axis")
    return cell, row


def read_rows(path: str | os.PathLike) -> Iterator[dict[str, str]]:
    """The whole rows of a table, as text by column (a last line cut short is left out)."""
    with open(path, newline="") as f:
        header = None
        for line in f:
            if not line.endswith("\n"):
                return
            fields = next(csv.reader([line]))
            if header is None:
                header = fields
                continue
            if len(fields) == len(header):
                yield dict(zip(header, fields))


class ResultsTable:
    """The results table of ``grid`` at ``path``, opened to append: ``done`` holds the cells
    already in it when opened (whole, distinct, of the grid), ``rows`` the rows it has now,
    ``failed`` those of runs that did not complete; ``dropped`` counts the lines left out.
    Appending grows no set: memory stays flat while the sweep runs."""

    def __init__(self, path: str | os.PathLike, grid: Grid) -> None:
        self.path = Path(path)
        self.grid = grid
        self.header = columns(grid)
        self.done: set[tuple] = set()
        self.failed = 0
        self.dropped = 0
        if self.path.exists():
            repair = False
            with open(self.path, newline="") as f:
                first = next(f, "")
                if first.endswith("\n") and next(csv.reader([first])) != self.header:
                    raise ValueError(f"{self.path} has the columns {next(csv.reader([first]))}, not this sweep's "
                                     f"{self.header}")
                repair = not first.endswith("\n")  # empty, or its header cut short
                for line in f:
                    try:
                        if not line.endswith("\n"):
                            raise ValueError("a line cut short")
                        cell, row = parse_row(next(csv.reader([line])), self.header, grid)
                        if cell.key in self.done:
                            raise ValueError("a cell seen before")
                    except (ValueError, KeyError, StopIteration, csv.Error):
                        self.dropped += 1
                        repair = True
                        continue
                    self.done.add(cell.key)
                    self.failed += row["status"] != "completed"
            if repair:
                self._rewrite_without_dropped()
            self.rows = len(self.done)
        else:
            self.rows = 0
            with atomic_path(self.path) as tmp:
                tmp.write_text(",".join(self.header) + "\n")
        self._file = open(self.path, "a", newline="")

    def _rewrite_without_dropped(self) -> None:
        """The table again with only its whole, distinct rows of the grid (line by line)."""
        seen: set[tuple] = set()
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as out, open(self.path, newline="") as f:
            out.write(",".join(self.header) + "\n")
            next(f, None)
            for line in f:
                if not line.endswith("\n"):
                    break
                try:
                    cell, _ = parse_row(next(csv.reader([line])), self.header, self.grid)
                except (ValueError, KeyError, StopIteration, csv.Error):
                    continue
                if cell.key in seen:
                    continue
                seen.add(cell.key)
                out.write(line)
            out.flush()
            os.fsync(out.fileno())

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        """Write ``rows`` and flush them (to the OS: a killed process keeps them)."""
        for row in rows:
            self._file.write(format_row(row, self.header))
            self.rows += 1
            self.failed += row["status"] != "completed"
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def sort(self) -> None:
        """Rewrite the table (whole) sorted by the grid's order of cells."""
        self.close()
        g = self.grid
        where = [{v: i for i, v in enumerate(a.values)} for a in g.axes]
        which = {c: i for i, c in enumerate(g.controllers)}

        def order(cell: Cell) -> int:  # the position of the cell in ``Grid.cells``
            point = 0
            for axis, index, v in zip(g.axes, where, cell.values):
                point = point * axis.count + index[v]
            return (point * g.seeds + cell.seed_index) * len(g.controllers) + which[cell.controller]

        lines = []
        with open(self.path, newline="") as f:
            next(f, None)
            for line in f:
                cell, _ = parse_row(next(csv.reader([line])), self.header, self.grid)
                lines.append((order(cell), line))
        lines.sort(key=lambda p: p[0])
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as out:
            out.write(",".join(self.header) + "\n")
            out.writelines(line for _, line in lines)
            out.flush()
            os.fsync(out.fileno())

    def __enter__(self) -> "ResultsTable":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

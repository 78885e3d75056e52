"""``DIR/results.csv``: one row per run, appended as runs finish, read back to resume.

The table is written a row at a time and flushed, so that memory stays flat however large the
grid and a killed sweep loses only the runs in flight. A kill can leave a last line cut short:
reading the table back drops every line that is not whole (no final newline, the wrong number
of fields, a cell not of the grid, a cell already seen) and rewrites the table without them
(whole, ``ipmj.files``) before anything is appended. An ``error`` row does not count as done:
the cell runs again, and its new row replaces the error. A finished sweep's table is rewritten
sorted by cell (on disk, in pieces), one row per cell, so that two finished sweeps of one grid
have the same table, wall times aside.

Numbers are written as Python's ``repr`` (they read back exactly); a missing index (a run
that fell, a response that never settled) is an empty field.
"""

from __future__ import annotations

import contextlib
import csv
import heapq
import io
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from ipmj.indices.evaluation import MEASURES, measures_for
from ipmj.files import atomic_path
from ipmj.sweep.grid import Cell, Grid

__all__ = ["columns", "index_columns", "STEP_INDICES", "REGULATION_INDICES", "SWINGUP_INDICES", "EFFORT_INDICES",
           "format_row",
           "parse_row", "ResultsTable", "read_rows", "TABLE_NAME", "SORT_PIECE", "SORT_FAN_IN"]

TABLE_NAME = "results.csv"
#: The indices kept per measure (``ipmj.indices.evaluation``), by kind, and the force indices (of the
#: whole run, once).
STEP_INDICES = ("settling_time", "overshoot_pct", "steady_state_error", "rise_time")
REGULATION_INDICES = ("settling_time", "overshoot_pct", "peak")
#: The swing-up's (``ipmj.indices.evaluation``'s ``swing-up`` measure): the swing-up time (s, the tracked
#: index: a run holds when it has one), the peak cart travel (m), the energy error's integral
#: of magnitude (J s) and its mean over the final 5% (J). Their columns are named by the index.
SWINGUP_INDICES = ("swingup_time", "peak_travel", "energy_error_iae", "energy_error_final")
EFFORT_INDICES = ("peak_force", "control_effort")
#: The columns before the indices (after the axes) and the last one.
RUN_COLUMNS = ("controller", "gains", "task", "condition", "configuration", "seed_index", "seed", "status",
               "reason", "end_time", "held")
LAST_COLUMNS = ("wall_s",)


def index_columns(task: str) -> list[tuple[str, str, str]]:
    """``(column, measure, index)`` of the task's indices, the tracked one first: ``x_settling_time``
    is the cart position's settling time (columns named by the measure's signal); the swing-up's
    are named by the index alone (``swingup_time``)."""
    out = []
    for measure in measures_for(task):
        signal, kind = MEASURES[measure]
        if kind == "swingup":
            out += [(name, measure, name) for name in SWINGUP_INDICES]
            continue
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
    with a row in it when opened (whole, of the grid, not an ``error``: a cell whose row is an
    error runs again), ``rows`` the rows it has now, ``failed`` those of cells done whose run did
    not complete; ``dropped`` counts the lines left out. Appending grows no set: memory stays
    flat while the sweep runs. One writer at a time (``ipmj.sweep.run.sweep`` holds the
    folder's lock)."""

    def __init__(self, path: str | os.PathLike, grid: Grid) -> None:
        self.path = Path(path)
        self.grid = grid
        self.header = columns(grid)
        self.done: set[tuple] = set()
        self.failed = 0
        self.dropped = 0
        self.rows = 0
        self._where = [{v: i for i, v in enumerate(a.values)} for a in grid.axes]
        self._which = {c: i for i, c in enumerate(grid.controllers)}
        if not self.path.exists():
            self._create()
        repair = False
        errors: set[tuple] = set()  # cells whose only rows so far are errors
        with open(self.path, newline="") as f:
            first = next(f, "")
            if first.endswith("\n") and next(csv.reader([first])) != self.header:
                raise ValueError(f"{self.path} has the columns {next(csv.reader([first]))}, not this sweep's "
                                 f"{self.header}")
            repair = not first.endswith("\n")  # empty, or its header cut short
            for line in f:
                try:
                    cell, row = _whole_row(line, self.header, grid)
                except ValueError:
                    self.dropped += 1
                    repair = True
                    continue
                if cell.key in self.done or (row["status"] == "error" and cell.key in errors):
                    self.dropped += 1  # a second row of a cell (the first one kept)
                    repair = True
                elif row["status"] == "error":
                    errors.add(cell.key)
                else:
                    self.done.add(cell.key)
                    self.failed += row["status"] != "completed"
        superseded = errors & self.done  # an error row, and a later row of the cell run again
        self.dropped += len(superseded)
        if repair or superseded:
            self._rewrite_without_dropped()
        self.rows = len(self.done) + len(errors - superseded)
        self._file = open(self.path, "a", newline="")

    def _create(self) -> None:
        """The table with its header alone, never over a file already there (an exclusive
        create: a file made meanwhile is read as it is). A header cut short by a kill is
        repaired when the table is next opened."""
        try:
            with open(self.path, "x", newline="") as f:
                f.write(",".join(self.header) + "\n")
                f.flush()
                os.fsync(f.fileno())
        except FileExistsError:
            pass

    def _rewrite_without_dropped(self) -> None:
        """The table again with one whole row of the grid per cell (line by line): the first
        row of a cell that is not an error, else its first error row."""
        seen: set[tuple] = set()
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as out, open(self.path, newline="") as f:
            out.write(",".join(self.header) + "\n")
            next(f, None)
            for line in f:
                try:
                    cell, row = _whole_row(line, self.header, self.grid)
                except ValueError:
                    continue
                if cell.key in seen or (row["status"] == "error" and cell.key in self.done):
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

    def order(self, cell: Cell) -> int:
        """The position of ``cell`` in ``Grid.cells``."""
        g = self.grid
        point = 0
        for axis, index, v in zip(g.axes, self._where, cell.values):
            point = point * axis.count + index[v]
        return (point * g.seeds + cell.seed_index) * len(g.controllers) + self._which[cell.controller]

    def sort(self, *, piece: int | None = None) -> None:
        """Rewrite the table (whole) sorted by the grid's order of cells, one row per cell: of
        a cell's rows, the last that is not an ``error`` (else its last error row).

        Sorted on disk, in pieces (an external merge sort): runs of at most ``piece`` rows
        (default ``SORT_PIECE``) are sorted in memory and written to anonymous temporary files
        in the table's folder (gone with the process, however it ends), then merged
        (``heapq.merge``), at most ``SORT_FAN_IN`` at a time: memory stays bounded however
        large the table."""
        self.close()
        piece = SORT_PIECE if piece is None else piece
        if isinstance(piece, bool) or not isinstance(piece, int) or piece < 1:
            raise ValueError(f"piece must be a whole number of rows of at least 1, got {piece!r}")
        with contextlib.ExitStack() as stack:
            runs = []
            chunk: list[tuple[int, int, int, str]] = []
            with open(self.path, newline="") as f:
                next(f, None)
                for seq, line in enumerate(f):
                    try:
                        cell, row = _whole_row(line, self.header, self.grid)
                    except ValueError:
                        continue
                    chunk.append((self.order(cell), int(row["status"] != "error"), seq, line))
                    if len(chunk) == piece:
                        runs.append(self._spill(chunk, stack))
                        chunk = []
            if runs and chunk:
                runs.append(self._spill(chunk, stack))
                chunk = []
            if not runs:
                chunk.sort()
                merged: Iterator[tuple[int, int, int, str]] = iter(chunk)
            else:
                while len(runs) > SORT_FAN_IN:  # merge the first runs into one, until few enough
                    head, runs = runs[:SORT_FAN_IN], runs[SORT_FAN_IN:]
                    runs.append(self._spill(heapq.merge(*(_read_run(r) for r in head)), stack))
                    for r in head:
                        r.close()  # its disk space back
                merged = heapq.merge(*(_read_run(r) for r in runs))
            self.rows = self.failed = 0
            with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as out:
                out.write(",".join(self.header) + "\n")
                last: tuple[int, int, int, str] | None = None
                for entry in merged:  # ascending (order, not an error, seq): a cell's last entry is kept
                    if last is not None and entry[0] != last[0]:
                        self._keep(out, last)
                    last = entry
                if last is not None:
                    self._keep(out, last)
                out.flush()
                os.fsync(out.fileno())

    def _keep(self, out: IO[str], entry: tuple[int, int, int, str]) -> None:
        out.write(entry[3])
        self.rows += 1
        self.failed += _status(entry[3], self.header) != "completed"

    def _spill(self, entries: Iterable[tuple[int, int, int, str]], stack: contextlib.ExitStack) -> IO[str]:
        """``entries`` sorted into an anonymous temporary file beside the table, rewound."""
        f = stack.enter_context(tempfile.TemporaryFile("w+", dir=self.path.parent, newline="", prefix=".sort."))
        for order, ok, seq, line in (sorted(entries) if isinstance(entries, list) else entries):
            f.write(f"{order} {ok} {seq}\t{line}")
        f.flush()
        f.seek(0)
        return f

    def __enter__(self) -> "ResultsTable":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: Most rows ``ResultsTable.sort`` holds in memory at once, and most runs it merges at once.
SORT_PIECE = 50_000
SORT_FAN_IN = 64


def _read_run(f: IO[str]) -> Iterator[tuple[int, int, int, str]]:
    """The entries of a run ``ResultsTable._spill`` wrote."""
    for text in f:
        key, line = text.split("\t", 1)
        order, ok, seq = key.split(" ")
        yield int(order), int(ok), int(seq), line


def _status(line: str, header: list[str]) -> str:
    return next(csv.reader([line]))[header.index("status")]


def _whole_row(line: str, header: list[str], grid: Grid) -> tuple[Cell, dict[str, str]]:
    """``parse_row`` of a line read back; ``ValueError`` for a line that is not a whole row."""
    if not line.endswith("\n"):
        raise ValueError("a line cut short")
    try:
        return parse_row(next(csv.reader([line])), header, grid)
    except (KeyError, StopIteration, csv.Error) as exc:
        raise ValueError(f"not a row: {exc}") from None

"""Sweeps: robustness maps over plant parameters (``ipmj sweep``).

``grid``: axes, cells and each run's seed from its coordinates; ``results``: the results
table, streamed and resumed; ``run``: batches of runs to a backend (``ipmj.runs.backends``);
``maps``: the heatmaps and ``SUMMARY.md``.

It may import the plant, the problem, the gains, the indices, ``ipmj.runs`` and ``ipmj.files``.
"""

from ipmj.sweep.grid import AXES, Axis, Cell, Grid, parse_axis
from ipmj.sweep.run import GridChanged, sweep

__all__ = ["AXES", "Axis", "Cell", "Grid", "GridChanged", "parse_axis", "sweep"]

"""ipmj's layers: the floors its packages stand on, bottom to top (docs/design.md draws them).

A module may import its own package and any package on a lower floor, never one on its own
floor or above; ``tests/test_layers.py`` reads every import and checks it. The root package
(``ipmj/__init__.py``, the public face) stands above every floor. Nothing here is imported at
run time: it is the one statement of the layers, for the test and the docs.
"""

from __future__ import annotations

__all__ = ["FLOORS", "unit_of", "floor_of"]

#: Bottom to top; the packages on one floor are independent of each other.
FLOORS: tuple[tuple[str, ...], ...] = (
    ("ipmj.files", "ipmj.settings", "ipmj.layers"),  # utilities: files written whole, a job's settings
    ("ipmj.plant",),  # parameters, equations, MJCF, plant files, sensors, disturbances
    ("ipmj.paper", "ipmj.controllers", "ipmj.problem"),  # the printed paper, the laws, tasks and conditions
    ("ipmj.gains",),  # gain records and sets, building a controller, the plug-in contract
    ("ipmj.loop",),  # the engines (Python, native), the callback, the Run record
    ("ipmj.indices",),  # metrics, settling, evaluation
    ("ipmj.log",),  # MCAP logs: written, read, checked
    ("ipmj.output",),  # rendered frames and videos, the live server
    ("ipmj.runs",),  # Scenario, run_scenario, replay; the backends
    ("ipmj.bounds", "ipmj.mpc", "ipmj.swingup", "ipmj.identification"),  # capabilities
    ("ipmj.trajectory",),  # the tracker of the time-optimal plan (needs ipmj.bounds)
    ("ipmj.tuning", "ipmj.sweep", "ipmj.envs"),  # searches, sweeps, environments
    ("ipmj.experiments",),  # the reproduction and its report
    ("ipmj.cli",),  # the command line
)


def unit_of(module: str) -> str:
    """The package (``ipmj.X``) or root module a dotted module name belongs to."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


def floor_of(module: str) -> int:
    """The floor of ``module``'s unit; the root package ``ipmj`` is above every floor."""
    unit = unit_of(module)
    if unit == "ipmj":
        return len(FLOORS)
    for i, floor in enumerate(FLOORS):
        if unit in floor:
            return i
    raise ValueError(f"{unit} stands on no floor of ipmj.layers.FLOORS")

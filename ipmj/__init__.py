"""ipmj: a MuJoCo cart-pole testbed.

Reproduces, on MuJoCo physics, "Hybrid Fuzzy Control of Nonlinear Inverted Pendulum System"
(Isa, Hamza, Muhammad) and reports where its claims hold.

The public API, importable from here::

    from ipmj import CartPolePlant, TABLE_I, build_controller, simulate, Step
    plant = CartPolePlant(TABLE_I, configuration="upright")
    run = simulate(plant, controller, reference=Step(0.3), duration=5.0)

Names are loaded on first use (PEP 562), so ``import ipmj`` stays cheap for the command line:
mujoco, python-control and scipy are imported only when a name that needs them is asked for.
Nothing here or below loads OpenGL until a frame is rendered (``ipmj.output.render``).
"""

from __future__ import annotations

from typing import Any

# ipmj sets no environment variable: importing it, building a plant or simulating loads no
# OpenGL library (safe beside PyTorch); the backend is loaded at the first rendered frame
# (``ipmj.output.render``).

__version__ = "0.1.0"

__all__ = [
    "TABLE_I",
    "CartPoleParams",
    "CartPolePlant",
    "Step",
    "build_controller",
    "simulate",
    "simulate_analytic",
    "Run",
    "Scenario",
    "run_scenario",
    "replay",
    "evaluate",
    "read",
    "write",
    "__version__",
]


def __getattr__(name: str) -> Any:
    # Plain imports, one branch per module: a reader sees where each name comes from.
    if name in ("TABLE_I", "CartPoleParams"):
        from ipmj.plant import parameters as params

        return getattr(params, name)
    if name == "CartPolePlant":
        from ipmj.plant.mjcf import CartPolePlant

        return CartPolePlant
    if name == "Step":
        from ipmj.problem.tasks import Step

        return Step
    if name == "build_controller":
        from ipmj.gains.build import build_controller

        return build_controller
    if name in ("simulate", "simulate_analytic", "Run"):
        from ipmj.loop import simulation as sim

        return getattr(sim, name)
    if name in ("Scenario", "run_scenario", "replay"):
        from ipmj.runs import scenario

        return getattr(scenario, name)
    if name == "evaluate":
        from ipmj.indices.evaluation import evaluate

        return evaluate
    if name in ("read", "write"):
        from ipmj import log

        return getattr(log, name)
    raise AttributeError(f"module 'ipmj' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

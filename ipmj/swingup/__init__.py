"""The swing-up's controller as a plug-in (``ipmj.plugins``), registered as ``energy``.

Its job: build ``ipmj.controllers.energy.EnergyController`` for a run (the factory the
entry points name, ``ipmj.swingup.plugin``) with its catching controller, and give it its
native engine's step (``ipmj.swingup.step``: the same law compiled by numba) where the catch
runs inside that step (the LQR, the default). The task itself (start, track, bands) is
``ipmj.references.SWINGUP``; its index is ``ipmj.evaluation``'s.

The catch is part of the controller's name, so that a log replays it: ``energy`` catches with
the tuned upright-balance LQR; ``energy-FAMILY`` (``CATCH_SPECS``) with that family's tuned
upright-balance gains, on the Python engine (its law is another object's, not the step's).
``ipmj run --controller energy --catch FAMILY`` names it so.

It may import ``ipmj.controllers``, ``ipmj.build``, ``ipmj.gainsets``, ``ipmj.params``,
``ipmj.plugins`` and, in ``step`` only, numba through ``ipmj.native.compiling``; never mujoco.
"""

from __future__ import annotations

__all__ = ["CATCHES", "CATCH_SPECS", "DEFAULT_CATCH", "spec_with_catch"]

#: The catching controllers ``--catch`` takes: the paper's five families and ipmj's MPC.
CATCHES = ("lqr", "pid", "mrac", "fuzzy", "hybrid", "mpc")
#: The default catch: the tuned upright-balance LQR.
DEFAULT_CATCH = "lqr"
#: The registered name of the energy controller with each catch.
CATCH_SPECS = {c: "energy" if c == DEFAULT_CATCH else f"energy-{c}" for c in CATCHES}


def spec_with_catch(catch: str) -> str:
    """The controller spec of the energy controller catching with ``catch`` (``CATCHES``);
    ``ValueError`` (one line) naming the choices otherwise."""
    if catch not in CATCH_SPECS:
        raise ValueError(f"catch must be one of {', '.join(CATCHES)}; got {catch!r}")
    return CATCH_SPECS[catch]

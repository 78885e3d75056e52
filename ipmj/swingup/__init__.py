"""The swing-up's controller as a plug-in (``ipmj.gains.plugins``), registered as ``energy``.

Its job: build ``ipmj.controllers.energy.EnergyController`` for a run (the factory the
entry points name, ``ipmj.swingup.plugin``) with its catching controller, and give it its
native engine's step (``ipmj.swingup.step``: the same law compiled by numba) where the catch
runs inside that step (the LQR, the default). The task itself (start, track, bands) is
``ipmj.problem.tasks.SWINGUP``; its index is ``ipmj.indices.evaluation``'s.

The catch is part of the controller's name, so that a log replays it: ``energy`` catches with
the tuned upright-balance LQR; ``energy-FAMILY`` (``CATCH_SPECS``) with that family's tuned
upright-balance gains, on the Python engine (its law is another object's, not the step's).
``ipmj run --controller energy --catch FAMILY`` names it so.

It may import ``ipmj.controllers``, ``ipmj.gains.build``, ``ipmj.gains.sets``, ``ipmj.plant.parameters``,
``ipmj.gains.plugins`` and, in ``step`` only, numba through ``ipmj.loop.native.compiling``; never mujoco.
"""

from __future__ import annotations

from ipmj.gains.records import CATCH_SPECS, CATCHES, DEFAULT_CATCH, spec_with_catch

__all__ = ["CATCHES", "CATCH_SPECS", "DEFAULT_CATCH", "spec_with_catch"]

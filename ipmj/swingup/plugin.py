"""The factories of the energy controller (``ipmj.gains.plugins``' contract): ``Energy`` (the LQR
catch, registered as ``energy``) and one per other catch (``energy-pid``...: ``ipmj.swingup``).

``Energy(*, task, configuration, params, control_period, gains, force_limit)``: the upright
configuration only (its angle is the upright one); ``gains`` by name (``DEFAULTS``, all
tunable, fill what they leave out). A run gets the shipped tuned gains unless told
(``ipmj.gains.sets.default_gain_set``: ``energy``'s, tuned on the swing-up, which the other
catches but the hybrid share, ``ipmj.gains.sets.SHARED_GAINS``); ``--gains default`` runs
``DEFAULTS``. The catch is built with its family's tuned gains for the upright balance task,
designed on ``params`` (an MPC catch: its tuned upright-balance gains where the tuned-gains
file has them, else its defaults).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ipmj.gains.plugins import Tunable, with_defaults
from ipmj.swingup import CATCHES, DEFAULT_CATCH

__all__ = ["Energy", "DEFAULTS", "make_factory", "build_catch"] + [f"Energy_{c}" for c in CATCHES if c != DEFAULT_CATCH]

#: The untuned gains (a coarse grid on Table I under 20 N and the paper's noise; ``ipmj tune``
#: tunes them, and the tuned ones ship in ipmj's tuned-gains file): energy gain (m/s^2 per J),
#: pumping acceleration limit (m/s^2), the track term's gains (1/s^2, 1/s), the catch and
#: release angles (rad).
DEFAULTS: dict[str, float] = {"k_energy": 20.0, "accel_limit": 6.0, "k_x": 10.0, "k_v": 5.0, "theta_catch": 0.4,
                              "theta_release": 0.9}

#: What ``ipmj tune`` searches; the catch and release ranges do not overlap, so that every
#: candidate keeps the hysteresis.
TUNABLE = (
    Tunable("k_energy", 1.0, 500.0, default=DEFAULTS["k_energy"]),
    Tunable("accel_limit", 0.5, 14.0, default=DEFAULTS["accel_limit"]),
    Tunable("k_x", 0.1, 200.0, default=DEFAULTS["k_x"]),
    Tunable("k_v", 0.05, 100.0, default=DEFAULTS["k_v"]),
    Tunable("theta_catch", 0.05, 0.6, default=DEFAULTS["theta_catch"]),
    Tunable("theta_release", 0.65, 2.0, default=DEFAULTS["theta_release"]),
)


def build_catch(catch: str, *, params: Any, control_period: float, force_limit: float):
    """The catching controller ``catch`` (``ipmj.swingup.CATCHES``) for the upright balance,
    with its tuned gains (module docstring)."""
    from ipmj.gains.build import build_controller
    from ipmj.gains.sets import FAMILIES, has_plugin_gains, plugin_gains, resolve

    if catch in FAMILIES:
        gains = resolve(catch, "tuned", "balance", "upright")
    else:
        gains = plugin_gains(catch, "upright", "balance") if has_plugin_gains(catch, "upright", "balance") else {}
    return build_controller(catch, gains, task_name="balance", configuration="upright", params=params,
                            sample_time=control_period, force_limit=force_limit)


def make_factory(catch: str):
    """The factory of the energy controller catching with ``catch``."""
    if catch not in CATCHES:
        raise ValueError(f"catch must be one of {', '.join(CATCHES)}; got {catch!r}")

    def factory(*, task: str, configuration: str, params: Any, control_period: float,
                gains: Mapping[str, Any], force_limit: float = math.inf):
        from ipmj.controllers.energy import EnergyController

        if configuration != "upright":
            raise ValueError(f"energy: configuration must be 'upright' (the swing-up's angle is the upright one), "
                             f"got {configuration!r}")
        g = {k: float(v) for k, v in with_defaults("energy", DEFAULTS, gains).items()}
        caught = build_catch(catch, params=params, control_period=control_period, force_limit=force_limit)
        controller = EnergyController(params, catch=caught, force_limit=force_limit, control_period=control_period,
                                      **g)
        if controller.catch_inside:
            from ipmj.swingup.step import energy_step

            controller.compiled_step = energy_step
        return controller

    factory.__name__ = factory.__qualname__ = "Energy" if catch == DEFAULT_CATCH else f"Energy_{catch}"
    factory.__doc__ = f"The energy controller catching with {catch} (module docstring)."
    factory.tunable_parameters = TUNABLE
    return factory


Energy = make_factory(DEFAULT_CATCH)
Energy_pid = make_factory("pid")
Energy_mrac = make_factory("mrac")
Energy_fuzzy = make_factory("fuzzy")
Energy_hybrid = make_factory("hybrid")
Energy_mpc = make_factory("mpc")

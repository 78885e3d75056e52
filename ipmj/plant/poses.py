"""A logged state written into a MuJoCo model's ``qpos`` and ``qvel``: what a video renders and
what a log's ``/scene`` draws, from the same positions.

The state is ``[theta, theta_dot, x, x_dot]`` of the run's configuration (``theta`` measured
from upright, or from hanging: ``ipmj.plant.equations.hinge_offset``); the model's hinge coordinate is
``theta + offset``, as ``ipmj.plant.mjcf.CartPolePlant.set_state`` writes it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ipmj.plant.equations import hinge_offset
from ipmj.plant.parameters import check_configuration

__all__ = ["Poser"]


class Poser:
    """Writes states of ``configuration`` into ``data`` of ``model`` (models/cartpole.xml's joints
    ``cart_slide`` and ``pole_hinge``)."""

    def __init__(self, model: mujoco.MjModel, configuration: str) -> None:
        self.offset = hinge_offset(check_configuration(configuration))
        slide, hinge = model.joint("cart_slide"), model.joint("pole_hinge")
        self._ix, self._it = int(slide.qposadr[0]), int(hinge.qposadr[0])
        self._vx, self._vt = int(slide.dofadr[0]), int(hinge.dofadr[0])

    def set(self, data: mujoco.MjData, state: np.ndarray, time: float) -> None:
        """``state`` (4,) ``[theta rad, theta_dot rad/s, x m, x_dot m/s]`` at ``time`` s into ``data``."""
        data.qpos[self._ix] = state[2]
        data.qpos[self._it] = state[0] + self.offset
        data.qvel[self._vx] = state[3]
        data.qvel[self._vt] = state[1]
        data.time = float(time)

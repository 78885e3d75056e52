"""The dm_control environment (dm_env API) of ipmj's cart-pole: ``CartPoleTask`` and ``load``.

``ipmj.envs.dm_env(task="balance", seed=0, **options)`` returns a
``dm_control.rl.control.Environment`` of a ``CartPoleTask`` on a ``dm_control.mujoco.Physics``
that wraps the episode's own plant (``ipmj.envs.core``: the same options, observation, reward
and endings as the Gymnasium environment; the action spec is the Gymnasium action space, float32,
and an action of another shape than (1,) is a ``ValueError``).
Named observations: ``theta``, ``theta_dot``, ``x``, ``x_dot`` (what the sensors measure, on
every step, the last included) and ``reference``, float64 scalars; the swing-up's
``cos_theta`` and ``sin_theta`` in place of ``theta``
(``ipmj.envs.core.SWINGUP_OBSERVATION_NAMES``). An episode that ends at a fall, a non-finite
state or a non-finite action is LAST with discount 0; at the horizon (or
where an observation would leave ``EnvOptions.observation_bounds``) LAST with discount 1. All
randomness is one ``numpy.random.Generator`` seeded with ``seed``, drawn on across episodes.
"""

from __future__ import annotations

import collections
import warnings
from typing import Any

import numpy as np

with warnings.catch_warnings():
    # dm_control picks its renderer when first imported, from MUJOCO_GL (GLFW where it is
    # unset: no OpenGL library until a frame; its failed display probe on a headless machine
    # is only a warning). To render frames through physics.render(), set MUJOCO_GL=egl.
    warnings.filterwarnings("ignore", message=".*DISPLAY environment variable is missing")
    from dm_control.mujoco import Physics
    from dm_control.mujoco.wrapper import MjData
    from dm_control.rl import control
from dm_env import specs

from ipmj.envs.core import TASK_NAMES, EnvOptions, Episode

__all__ = ["CartPoleTask", "load"]


class CartPoleTask(control.Task):
    """The episode of ``ipmj.envs.core`` as a dm_control task (module docstring)."""

    def __init__(self, episode: Episode, rng: np.random.Generator) -> None:
        self.episode = episode
        self.rng = rng
        self.names = episode.options.observation_names
        self._observation = np.zeros(len(self.names))
        self._result: tuple | None = None

    def initialize_episode(self, physics: Physics) -> None:
        self._observation, _ = self.episode.reset(self.rng)
        self._result = None

    def before_step(self, action, physics: Physics) -> None:
        self._result = self.episode.act(action)

    def after_step(self, physics: Physics) -> None:
        if self._result is None:
            self._result = self.episode.finish()
        self._observation = self._result[0]

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        options = self.episode.options
        limit = 1.0 if options.action_scale == "normalized" else float(options.force_limit)
        return specs.BoundedArray((1,), np.float32, -limit, limit, name="force")

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        return collections.OrderedDict((name, specs.Array((), np.float64, name=name)) for name in self.names)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        return collections.OrderedDict((name, np.float64(v)) for name, v in zip(self.names, self._observation))

    def get_reward(self, physics: Physics) -> float:
        return float(self._result[1]) if self._result is not None else 0.0

    def get_termination(self, physics: Physics) -> float | None:
        if self._result is None:
            return None
        _, _, terminated, truncated, _ = self._result
        return 0.0 if terminated else (1.0 if truncated else None)


def load(task: str = "balance", *, seed: int | None = None, **options: Any) -> control.Environment:
    """A dm_env environment of ``task`` (one of ``ipmj.envs.core.TASK_NAMES``) with the
    options of ``ipmj.envs.core.EnvOptions`` (``configuration`` defaults to the Gymnasium id's:
    hanging for position and velocity, upright otherwise)."""
    if task not in TASK_NAMES:
        raise ValueError(f"task must be one of {', '.join(TASK_NAMES)}, got {task!r}")
    options.setdefault("configuration", "hanging" if task in ("position", "velocity") else "upright")
    episode = Episode(EnvOptions.from_kwargs(task=task, **options))
    physics = Physics(MjData(episode.plant.data))
    return control.Environment(physics, CartPoleTask(episode, np.random.default_rng(seed)),
                               n_sub_steps=episode.steps)

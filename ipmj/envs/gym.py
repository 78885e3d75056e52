"""The Gymnasium environment (Gymnasium 1.x API) of ipmj's cart-pole: ``CartPoleEnv``.

``gymnasium.make("ipmj/CartPoleBalance-v0", **options)`` (the ids: ``ipmj.envs``); the
options, observation, action, reward and endings are ``ipmj.envs.core``'s. ``reset(seed=s)``
determines the whole episode (the condition drawn, the disturbance, the sensor noise) from
Gymnasium's ``np_random``, seeded with ``s`` as ``numpy.random.default_rng(s)`` is: an episode
of a seed is the ``ipmj.simulate`` run of that seed; an unseeded ``reset()`` goes on drawing
from the same generator (Gymnasium's ``Env.reset``), and any integral seed (``numpy.int64``
too) is taken. The action space is float32 (what stable-baselines3's checker asks for; an
action of any real dtype is taken as it is), the observation float64 (the measured state bit
for bit, as ``ipmj.simulate``'s controller sees it), bounded by
``ipmj.envs.core.EnvOptions.observation_bounds``. ``render_mode="rgb_array"`` renders the
plant offscreen (``ipmj.output.render``: EGL by default, as ``ipmj video``), 480x640.
"""

from __future__ import annotations

import numbers
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ipmj.envs import core
from ipmj.envs.core import EnvOptions, Episode

__all__ = ["CartPoleEnv", "OBSERVATION_BOUNDS", "seed_value"]

#: The observation space's least bounds (``ipmj.envs.core.OBSERVATION_BOUNDS``; an
#: environment's own: ``EnvOptions.observation_bounds``).
OBSERVATION_BOUNDS = np.array(core.OBSERVATION_BOUNDS)


def seed_value(seed: Any, name: str = "seed") -> int | None:
    """``seed`` as Gymnasium's seeding takes it: None, or a Python int from any integral
    number (``numpy.int64``); anything else is a ``ValueError``."""
    if seed is None or (isinstance(seed, int) and not isinstance(seed, bool)):
        return seed
    if isinstance(seed, numbers.Integral) and not isinstance(seed, (bool, np.bool_)):
        return int(seed)
    raise ValueError(f"{name} must be None or a non-negative integer, got {seed!r}")


class CartPoleEnv(gymnasium.Env):
    """ipmj's cart-pole as a Gymnasium environment (module docstring); keyword options as
    ``ipmj.envs.core.EnvOptions``, plus ``render_mode`` (None or ``rgb_array``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, *, render_mode: str | None = None, **options: Any) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.options = EnvOptions.from_kwargs(**options)
        self.episode = Episode(self.options)
        self.render_mode = render_mode
        limit = 1.0 if self.options.action_scale == "normalized" else float(self.options.force_limit)
        self.action_space = spaces.Box(-limit, limit, shape=(1,), dtype=np.float32)
        bounds = self.episode.space_bounds
        self.observation_space = spaces.Box(-bounds, bounds, dtype=np.float64)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / float(self.options.control_period))}
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed_value(seed))
        if options:
            raise ValueError(f"reset takes no options (set them when making the environment), got {sorted(options)}")
        return self.episode.reset(self.np_random)

    def step(self, action):
        return self.episode.step(action)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the environment with render_mode='rgb_array'")
            return None
        from ipmj.output import render as ipmj_render

        if self._renderer is None:
            self._renderer = ipmj_render.make_renderer(self.episode.plant.model, width=640, height=480)
        self._renderer.update_scene(self.episode.plant.data, camera=ipmj_render.DEFAULT_CAMERA)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

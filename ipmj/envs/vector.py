"""The vector environment: N episodes stepped together in one MuJoCo model.

``gymnasium.make_vec(ID, num_envs=N, **options)`` returns a ``CartPoleVectorEnv`` (each id's
``vector_entry_point``, ``ipmj.envs``): copy i of the cart-pole in one
``ipmj.loop.native.batch.BatchPlant`` (the tuner's batch plant) runs copy i's episode
(``ipmj.envs.core.Episode`` on a ``BatchCopy``), and one ``mj_step`` call advances them all
over the control period. Gymnasium 1.x's conventions: ``reset(seed=s)`` seeds copy i with
``s + i`` (any integral ``s``; a list gives each its own, None in it: that copy's generator
goes on), ``reset()`` goes on drawing from each copy's generator (as ``SyncVectorEnv`` of
``Env.reset``), and the autoreset is ``NEXT_STEP``: the step after a
copy's episode ends resets it (its action ignored; reward 0, not terminated, not truncated,
the reset's observation and info). Copy i equals a single environment reset with copy i's seed
and stepped with copy i's actions, bit for bit, autoresets included. With dry friction
(``cart_coulomb`` > 0, a constraint MuJoCo's solver iterates on with every other) the copies
run on a plant each, for the same guarantee.

A reset costs a copy, not the model: a copy's parameters are written only where its episode's
differ from the last ones, and the model's constants (``mj_setConst``, whose cost grows faster
than the copies) are recomputed once after all of a step's resets, where any changed
(``ipmj.envs.core.BatchConstants``). An action array of another shape than ``(num_envs, 1)``
or ``(num_envs,)`` is a ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ipmj.envs.core import BatchConstants, BatchCopy, EnvOptions, Episode, SinglePlant
from ipmj.envs.gym import CartPoleEnv, seed_value

__all__ = ["CartPoleVectorEnv", "MAX_ENVS"]

#: The most copies of one vector environment.
MAX_ENVS = 4096


class CartPoleVectorEnv(VectorEnv):
    """``num_envs`` episodes of ipmj's cart-pole in one model (module docstring); the keyword
    options are the single environment's (``ipmj.envs.core.EnvOptions``)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, *, render_mode: str | None = None, **options: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or not 1 <= num_envs <= MAX_ENVS:
            raise ValueError(f"num_envs must be an integer from 1 to {MAX_ENVS}, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"the vector environment does not render (render_mode None), got {render_mode!r}")
        single = CartPoleEnv(**options)  # the spaces, and the options checked once
        self.options: EnvOptions = single.options
        self.num_envs = num_envs
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        single.close()
        if self.options.cart_coulomb > 0.0:
            self._batch = self.constants = None
            bodies = [SinglePlant(self.options.configuration) for _ in range(num_envs)]
        else:
            from ipmj.loop.native.batch import BatchPlant

            self._batch = BatchPlant(num_envs, configuration=self.options.configuration)
            self.constants = BatchConstants(self._batch.model)
            bodies = [BatchCopy(self._batch, j, self.constants) for j in range(num_envs)]
        self.episodes = [Episode(self.options, body) for body in bodies]
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"reset takes no options (set them when making the environment), got {sorted(options)}")
        if seed is None or isinstance(seed, (int, np.integer)):
            first = seed_value(seed)
            seeds = [None if first is None else first + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple, np.ndarray)):
            seeds = [seed_value(s, "seed's entry") for s in seed]
        else:
            raise ValueError(f"seed must be None, an integer or a list of {self.num_envs} (num_envs), got {seed!r}")
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or a list of {self.num_envs} (num_envs), got {len(seeds)}")
        observations = np.zeros(self.observation_space.shape, dtype=np.float64)
        infos: dict[str, Any] = {}
        for i, (episode, s) in enumerate(zip(self.episodes, seeds)):
            if s is not None or self._rngs[i] is None:  # unseeded: the copy's generator goes on
                self._rngs[i], _ = seeding.np_random(s)
            observations[i], info = episode.reset(self._rngs[i])
            infos = self._add_info(infos, info, i)
        if self.constants is not None:
            self.constants.update()
        self._autoreset[:] = False
        return observations, infos

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape not in ((self.num_envs, 1), (self.num_envs,)):
            raise ValueError(f"actions must have shape ({self.num_envs}, 1) (one force a copy), got {actions.shape}")
        actions = actions.reshape(self.num_envs).tolist()  # floats: each copy's action as one number
        results: list[tuple | None] = [None] * self.num_envs
        stepping = []
        for i, episode in enumerate(self.episodes):
            if self._autoreset[i]:
                continue  # reset after the shared step: stepping a fresh copy would move it
            ended = episode.act(actions[i])
            if ended is None:
                stepping.append(i)
            else:
                results[i] = ended
        steps = self.episodes[0].steps
        if self._batch is not None:
            data = self._batch.data
            mujoco.mj_step(self._batch.model, data, nstep=steps)
            qpos, qvel = data.qpos.tolist(), data.qvel.tolist()  # one read for every copy
            for i in stepping:
                episode = self.episodes[i]
                results[i] = episode.finish(episode.state_from(qpos, qvel), state_info=False)
        else:
            for i in stepping:
                self.episodes[i].body.advance(steps)
                results[i] = self.episodes[i].finish(state_info=False)
        for i in np.flatnonzero(self._autoreset):
            observation, info = self.episodes[i].reset(self._rngs[i])
            results[i] = (observation, 0.0, False, False, info)
        if self.constants is not None:
            self.constants.update()  # one mj_setConst for the copies whose parameters changed
        observations = np.stack([r[0] for r in results])
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terminations = np.array([r[2] for r in results], dtype=np.bool_)
        truncations = np.array([r[3] for r in results], dtype=np.bool_)
        # Every copy's true state in one array; the rest of an info (an episode's end, a reset)
        # where a copy has one.
        infos: dict[str, Any] = {"true_state": np.array([e.last_true for e in self.episodes]),
                                 "_true_state": np.ones(self.num_envs, dtype=np.bool_)}
        for i, r in enumerate(results):
            if r[4] is not None and len(r[4]) > 1:
                infos = self._add_info(infos, {k: v for k, v in r[4].items() if k != "true_state"}, i)
        self._autoreset = terminations | truncations
        return observations, rewards, terminations, truncations, infos

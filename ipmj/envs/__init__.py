"""Learning environments on ipmj's verified cart-pole (issue 23).

Importing ``ipmj.envs`` registers these Gymnasium ids (``gymnasium.make(ID, **options)``;
the options, observation, action and reward: ``ipmj.envs.core``):

- ``ipmj/CartPoleBalance-v0``: upright, the paper's VI.B (hold the pendulum, cart to 0.3 m);
- ``ipmj/CartPolePosition-v0`` and ``ipmj/CartPoleVelocity-v0``: hanging, VI.A (a 0.3 m or
  0.3 m/s step);
- ``ipmj/CartPoleSwingup-v0``: from hanging to upright, beyond the paper.

The environment class is ``ipmj.envs.gym.CartPoleEnv``; ``gymnasium.make_vec(ID,
num_envs=N)`` gives ``ipmj.envs.vector.CartPoleVectorEnv``, N copies in one MuJoCo model; the
episode they share is ``ipmj.envs.core.Episode``. ``ipmj.envs.dm_env(task=..., **options)`` is the dm_control
environment (dm_env API) on the same episode. Gymnasium is an optional dependency (``pip
install ipmj[envs]``).

It may import the plant, the problem, the loop, the indices and ``ipmj.output`` (rendering);
nothing above ``ipmj.runs``.
"""

from __future__ import annotations

__all__ = ["IDS", "register", "dm_env"]

#: Each id's default options (any may be overridden at ``make``).
IDS = {
    "ipmj/CartPoleBalance-v0": {"task": "balance", "configuration": "upright"},
    "ipmj/CartPolePosition-v0": {"task": "position", "configuration": "hanging"},
    "ipmj/CartPoleVelocity-v0": {"task": "velocity", "configuration": "hanging"},
    "ipmj/CartPoleSwingup-v0": {"task": "swingup", "configuration": "upright"},
}


def dm_env(task: str = "balance", *, seed: int | None = None, **options):
    """The dm_control environment (dm_env API) of ``task``: ``ipmj.envs.dm.load``."""
    from ipmj.envs.dm import load

    return load(task, seed=seed, **options)


def register() -> None:
    """Register ``IDS`` with Gymnasium (done on import where Gymnasium is installed; again is a
    no-op)."""
    try:
        import gymnasium
    except ImportError:  # the dm_env interface needs no Gymnasium
        return

    for env_id, defaults in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="ipmj.envs.gym:CartPoleEnv",
                               vector_entry_point="ipmj.envs.vector:CartPoleVectorEnv", kwargs=dict(defaults))


register()

"""Environments a researcher can trust (issue 45): resets that cost a copy (the model's constants
recomputed once per step, only where a copy's parameters changed; the episode's evaluation
opt-in), seeding as Gymnasium's own environments do it, observations through the sensors on
the last step too, spaces that hold, errors for a wrong-shaped action, seeded initial-state
noise, a float32 action space."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")  # the `envs` extra; the test extra installs it

import mujoco  # noqa: E402

import ipmj.envs  # noqa: E402  (registers the ids)
from ipmj.envs.core import INITIAL_NOISE  # noqa: E402

RANDOM = {"condition": ["nominal", "disturbance", "mass_variation"], "sensor_noise": 0.01}


def count_set_const(monkeypatch) -> list[int]:
    """Patch ``mujoco.mj_setConst`` to record the bodies of each model it is called on."""
    calls: list[int] = []
    real = mujoco.mj_setConst

    def counting(model, data):
        calls.append(model.nbody)
        real(model, data)

    monkeypatch.setattr(mujoco, "mj_setConst", counting)
    return calls


def test_resets_recompute_the_batch_s_constants_once_a_step_and_only_where_parameters_changed(monkeypatch):
    calls = count_set_const(monkeypatch)
    vec = gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=16, horizon=0.02)  # 2-step episodes
    calls.clear()  # the models' compiles
    vec.reset(seed=0)
    assert len(calls) == 1  # the first parameters of all 16 copies, one call
    for _ in range(9):  # every copy autoresets three times: nominal again, nothing to recompute
        vec.step(np.zeros((16, 1)))
    assert len(calls) == 1
    vec.close()
    calls.clear()
    vec = gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=16, horizon=0.02,
                             condition=["nominal", "mass_variation"])
    calls.clear()
    vec.reset(seed=0)
    steps = 9
    for _ in range(steps):
        vec.step(np.zeros((16, 1)))
    assert 1 < len(calls) <= 1 + steps // 3  # at most one a step with resets (every third step)
    vec.close()


def test_the_episode_s_evaluation_is_opt_in(monkeypatch):
    import ipmj.indices.evaluation

    def refuse(*args, **kwargs):
        raise AssertionError("evaluate called without evaluate_episodes")

    env = gymnasium.make("ipmj/CartPoleBalance-v0", horizon=0.05)
    env.reset(seed=0)
    monkeypatch.setattr(ipmj.indices.evaluation, "evaluate", refuse)
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
    assert truncated and not terminated and info["status"] == "completed" and "indices" not in info
    monkeypatch.undo()
    env = gymnasium.make("ipmj/CartPoleBalance-v0", horizon=0.05, evaluate_episodes=True)
    env.reset(seed=0)
    for _ in range(5):
        *_, info = env.step(np.zeros(1, dtype=np.float32))
    assert set(info["indices"]) == {"cart position", "pendulum angle"}
    with pytest.raises(ValueError, match="evaluate_episodes must be True or False, got 'yes'"):
        gymnasium.make("ipmj/CartPoleBalance-v0", evaluate_episodes="yes")


def run_vector(vec, resets: int, steps: int = 3, seed=0) -> list[np.ndarray]:
    """``reset(seed=seed)``, then ``resets`` unseeded resets, each followed by ``steps`` zero
    actions: every observation, and the conditions drawn."""
    out = [vec.reset(seed=seed)[0]]
    for r in range(resets + 1):
        if r:
            obs, info = vec.reset()
            out += [obs, np.array([hash(c) for c in info["condition"]])]
        for _ in range(steps):
            out.append(vec.step(np.zeros((vec.num_envs, 1)))[0])
    return out


def test_an_unseeded_reset_goes_on_with_each_copy_s_generator_as_a_single_env_does():
    n = 4
    runs = []
    for _ in range(2):
        vec = gymnasium.make_vec("ipmj/CartPolePosition-v0", num_envs=n, **RANDOM)
        runs.append(run_vector(vec, resets=3))
        vec.close()
    assert all(np.array_equal(a, b) for a, b in zip(*runs))  # reset(seed=0); reset() ... is one run
    assert not np.array_equal(runs[0][0], runs[0][4])  # and the unseeded reset drew anew
    observations = np.stack([o for o in runs[0] if o.ndim == 2])  # (resets, n, 5)
    for i in range(n):  # copy i is a single environment of seed i through the unseeded resets
        env = gymnasium.make("ipmj/CartPolePosition-v0", **RANDOM)
        single = [env.reset(seed=i)[0]]
        for r in range(4):
            if r:
                single.append(env.reset()[0])
            single += [env.step(np.zeros(1))[0] for _ in range(3)]
        assert np.array_equal(observations[:, i], np.stack(single))
    vec = gymnasium.make_vec("ipmj/CartPolePosition-v0", num_envs=n, **RANDOM)
    assert np.array_equal(vec.reset(seed=np.int64(3))[0], vec.reset(seed=3)[0])  # any integral seed
    assert np.array_equal(vec.reset(seed=[np.int64(7), None, 1, 2])[0][0], vec.reset(seed=7)[0][0])
    env = gymnasium.make("ipmj/CartPolePosition-v0", **RANDOM)
    assert np.array_equal(env.reset(seed=np.int64(3))[0], env.reset(seed=3)[0])
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer, got 0.5"):
        env.reset(seed=0.5)


SENSED = {"delay": 0.05, "sensor_noise": 0.002}  # 5 ticks late, and noisy


def falling_episode(make_step, reset):
    """Full force one way until the balance episode ends: the observations and the last info."""
    observations = [reset()]
    for _ in range(500):
        obs, done, info = make_step(np.array([1.0], dtype=np.float32))
        observations.append(obs)
        if done:
            return np.array(observations), info
    raise AssertionError("the pendulum did not fall")


def test_the_last_observation_is_the_measured_one_in_both_apis():
    env = gymnasium.make("ipmj/CartPoleBalance-v0", **SENSED)

    def gym_step(a):
        obs, _, terminated, truncated, info = env.step(a)
        return obs, terminated or truncated, info

    observations, info = falling_episode(gym_step, lambda: env.reset(seed=1)[0])
    assert info["status"] == "fell"
    measured = env.unwrapped.episode.recorder.measured_state()
    assert np.array_equal(observations[:, :4], measured)  # every step's, the last one's too
    assert not np.allclose(observations[-1, :4], info["true_state"], atol=1e-3)  # 50 ms late: far from it
    dm = ipmj.envs.dm_env("balance", seed=1, **SENSED)

    def dm_step(a):
        step = dm.step(a)
        return np.array(list(step.observation.values())), step.last(), None

    dm_observations, _ = falling_episode(dm_step, lambda: np.array(list(dm.reset().observation.values())))
    assert np.array_equal(dm_observations, observations)
    # A non-finite action still ends the episode: its observation is the one last measured.
    env.reset(seed=2)
    for _ in range(3):
        last, *_ = env.step(np.array([0.3]))
    obs, reward, terminated, truncated, info = env.step(np.array([np.inf]))
    assert terminated and reward == 0.0 and info["status"] == "error" and np.array_equal(obs, last)


def test_every_id_s_observations_stay_in_its_space_at_the_longest_horizon():
    # Extreme actions for 100 s at 100 ms steps, on each id at the 3600 s horizon (before the
    # fix the velocity task, with no track, passed the 1e4 m bound at about 50 s at half force).
    for env_id in ipmj.envs.IDS:
        env = gymnasium.make(env_id, horizon=3600, control_period=0.1)
        space = env.observation_space
        for policy in (lambda k: 1.0, lambda k: 0.5, lambda k: 1.0 if (k // 20) % 2 else -1.0):
            obs, _ = env.reset(seed=0)
            assert space.contains(obs)
            for k in range(1000):
                obs, _, terminated, truncated, info = env.step(np.array([policy(k)], dtype=np.float32))
                assert space.contains(obs), (env_id, k, obs)
                if terminated or truncated:
                    assert info["status"] != "out_of_bounds", info  # the derived bounds held
                    break
        env.close()
    # The velocity task's default horizon ends at the horizon, inside its (narrower) space.
    env = gymnasium.make("ipmj/CartPoleVelocity-v0", control_period=0.1)
    env.reset(seed=0)
    truncated = False
    while not truncated:
        obs, _, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
        assert not terminated and env.observation_space.contains(obs)
    assert info["status"] == "completed" and obs[2] > 1e3


def test_an_observation_beyond_the_space_truncates_the_episode_there():
    env = gymnasium.make("ipmj/CartPoleBalance-v0", sensor_noise=(0.0, 0.0, 5e3, 0.0))  # x measured +-5 km
    assert env.observation_space.high[2] == 1e4 + 8 * 5e3  # the space holds 8 standard deviations
    env = gymnasium.make("ipmj/CartPoleBalance-v0")
    episode = env.unwrapped.episode
    episode.bounds = np.array([7.0, 1e3, 0.05, 1e3, 1e3])  # no motor reaches the others: a narrow one
    env.reset(seed=0)
    for k in range(200):
        obs, _, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
        if truncated:
            break
    assert truncated and not terminated and info["status"] == "out_of_bounds" and k < 199
    assert abs(obs[2]) > 0.05 and info["reason"].startswith("observation x = ")
    assert info["reason"].endswith(" m beyond the observation space's bound 0.05")


def test_a_wrong_shaped_action_is_a_value_error_in_every_api():
    env = gymnasium.make("ipmj/CartPoleBalance-v0")
    env.reset(seed=0)
    for bad, says in ((np.array([0.1, 0.2]), r"action must be one number, shape \(1,\), got shape \(2,\)"),
                      (np.zeros((1, 1)), r"got shape \(1, 1\)"), (np.array(["0.5"]), "action must be a real number")):
        with pytest.raises(ValueError, match=says):
            env.step(bad)
    obs, _, terminated, truncated, _ = env.step(np.array([0.1], dtype=np.float32))  # the episode goes on
    assert not terminated and not truncated
    dm = ipmj.envs.dm_env("balance", seed=0)
    dm.reset()
    with pytest.raises(ValueError, match="action must be one number"):
        dm.step(np.array([0.1, 0.2]))
    vec = gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=3)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 1\)"):
        vec.step(np.zeros((3, 2)))


def first_true_state(env_id: str, seed: int, **options) -> np.ndarray:
    env = gymnasium.make(env_id, **options)
    return env.reset(seed=seed)[1]["true_state"]


def test_initial_state_noise_is_seeded_off_by_default_and_draws_dm_control_s_start():
    assert all(np.array_equal(first_true_state("ipmj/CartPoleBalance-v0", s), np.zeros(4)) for s in range(3))
    starts = np.array([first_true_state("ipmj/CartPoleBalance-v0", s, initial_noise=1.0) for s in range(40)])
    theta, theta_dot, x, x_dot = starts.T
    assert np.all(np.abs(x) <= INITIAL_NOISE["uniform_x"]) and np.abs(x).max() > 0.05  # U(-0.1, 0.1) m
    assert np.all(np.abs(theta) <= INITIAL_NOISE["uniform_theta"]) and np.abs(theta).max() > 0.017
    assert 0.005 < np.std(np.r_[theta_dot, x_dot]) < 0.02  # N(0, 0.01)
    assert np.array_equal(starts[3], first_true_state("ipmj/CartPoleBalance-v0", 3, initial_noise=1.0))
    swing = np.array([first_true_state("ipmj/CartPoleSwingup-v0", s, initial_noise=2.0) for s in range(40)])
    assert 0.01 < np.std(np.angle(np.exp(1j * (swing[:, 0] - np.pi)))) < 0.04 and 0.01 < np.std(swing[:, 2]) < 0.04  # 2 N(0, 0.01)
    # Drawn after everything else: the episode's disturbance is the one without the noise.
    runs = []
    for s in (0.0, 1.0):
        env = gymnasium.make("ipmj/CartPoleBalance-v0", condition="disturbance", initial_noise=s)
        env.reset(seed=5)
        env.step(np.zeros(1))
        runs.append(env.unwrapped.episode.run())
    assert np.array_equal(runs[0].disturbance, runs[1].disturbance) and runs[0].state[0, 2] != runs[1].state[0, 2]
    with pytest.raises(ValueError, match="initial_noise must be a number from 0 .* got -1"):
        gymnasium.make("ipmj/CartPoleBalance-v0", initial_noise=-1)


def test_the_vector_copies_with_initial_noise_and_changing_masses_are_single_envs():
    n, options = 5, {"horizon": 0.05, "initial_noise": 1.0, "condition": ["nominal", "mass_variation"]}
    vec = gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=n, **options)
    singles = [gymnasium.make("ipmj/CartPoleBalance-v0", **options) for _ in range(n)]
    v_obs, _ = vec.reset(seed=20)
    assert np.array_equal(v_obs, np.stack([e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]))
    rng, done = np.random.default_rng(0), np.zeros(n, dtype=bool)
    for _ in range(30):  # five episodes each, with the masses redrawn
        actions = rng.uniform(-1, 1, size=(n, 1))
        v_obs, v_rew, *_ = vec.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                (obs, _), rew, done[i] = env.reset(), 0.0, False
            else:
                obs, rew, terminated, truncated, _ = env.step(actions[i])
                done[i] = terminated or truncated
            assert np.array_equal(v_obs[i], obs) and v_rew[i] == rew


def test_the_action_spaces_are_float32():
    env = gymnasium.make("ipmj/CartPoleBalance-v0")
    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float64
    assert gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=2).single_action_space.dtype == np.float32
    assert ipmj.envs.dm_env("balance").action_spec().dtype == np.float32

"""The Gymnasium environments (issue 23): Gymnasium's checker on every id, an episode driven by
the tuned LQR equal to ``ipmj.simulate`` of it (1e-12, every sample: one machine's promise is
bit for bit, the test's is the issue's tolerance), seeding, the options' errors, the action's
clipping and a non-finite action, the reward against dm_control's, randomised conditions."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")  # the `envs` extra; the test extra installs it

import ipmj.envs  # noqa: E402  (registers the ids)
from ipmj.envs.core import ANGLE_MARGIN, EnvOptions, tolerance  # noqa: E402
from ipmj.runs.scenario import Scenario, run_scenario, scenario_run  # noqa: E402


@pytest.mark.parametrize("env_id", list(ipmj.envs.IDS))
def test_gymnasium_s_checker_passes_every_id_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    for options in ({}, {"condition": ["nominal", "disturbance"], "sensor_noise": 0.001, "delay": 0.02,
                         "initial_noise": 1.0, "horizon": 120}):
        env = gymnasium.make(env_id, **options)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert [str(w.message) for w in caught] == []
        env.close()


def lqr_episode(seed: int, *, condition: str = "disturbance", horizon: float = 2.0, **options):
    """An episode of the balance task at 1 ms driven by the tuned LQR, and the simulate run of
    the same scenario."""
    s = Scenario(controller="lqr", task="balance", condition=condition, configuration="upright", force_limit=20.0,
                 seed=seed, duration=horizon)
    controller = scenario_run(s).controller
    env = gymnasium.make("ipmj/CartPoleBalance-v0", control_period=0.001, condition=condition,
                         action_scale="newtons", horizon=horizon, **options)
    obs, _ = env.reset(seed=seed)
    controller.reset()
    observations, rewards, k, done = [obs], [], 0, False
    while not done:
        u = controller(k * 0.001, obs[:4], obs[4])
        obs, r, terminated, truncated, info = env.step(np.array([u]))
        observations.append(obs)
        rewards.append(r)
        k += 1
        done = terminated or truncated
    episode = env.unwrapped.episode.run()
    env.close()
    return np.array(observations), np.array(rewards), info, episode, run_scenario(s)


def test_an_lqr_episode_at_1_ms_is_the_simulate_run_of_that_lqr():
    observations, rewards, info, episode, run = lqr_episode(3, evaluate_episodes=True)
    assert run.status == "completed" and info["status"] == "completed" and len(observations) == 2001
    for name in ("state", "force_commanded", "force_applied", "disturbance", "reference"):
        a, b = getattr(episode, name), getattr(run, name)
        assert a.shape == b.shape and np.allclose(a, b, rtol=0, atol=1e-12 * max(1.0, float(np.abs(b).max()))), name
    assert np.allclose(observations[:-1, :4], run.state, rtol=0, atol=1e-12)
    assert np.allclose(episode.final_state, run.final_state, rtol=0, atol=1e-12)
    assert info["indices"]["cart position"]["settling_time"] == pytest.approx(
        __import__("ipmj").evaluate(run, __import__("ipmj.problem.tasks").problem.tasks.task("balance"),
                                    "cart position")["indices"]["settling_time"], rel=1e-12)
    assert np.all((0.0 <= rewards) & (rewards <= 1.0))


def test_a_seed_is_its_episode_and_another_seed_another():
    a, ra, _, _, _ = lqr_episode(5, horizon=0.5)
    b, rb, _, _, _ = lqr_episode(5, horizon=0.5)
    c, _, _, _, _ = lqr_episode(6, horizon=0.5)
    assert np.array_equal(a, b) and np.array_equal(ra, rb)
    assert not np.array_equal(a, c)


def test_domain_randomisation_draws_a_condition_per_episode_from_the_seed():
    env = gymnasium.make("ipmj/CartPolePosition-v0", condition=["nominal", "mass_variation", "disturbance"])
    drawn = {seed: env.reset(seed=seed)[1]["condition"] for seed in range(12)}
    assert set(drawn.values()) == {"nominal", "mass_variation", "disturbance"}
    assert all(env.reset(seed=seed)[1]["condition"] == c for seed, c in drawn.items())
    masses = {c: env.unwrapped.episode.options.plant_params(c).M for c in drawn.values()}
    assert masses["mass_variation"] == pytest.approx(1.2 * masses["nominal"], rel=1e-15)


def test_an_action_beyond_the_space_is_clipped_by_the_motor_and_a_non_finite_one_ends_the_episode():
    env = gymnasium.make("ipmj/CartPolePosition-v0", action_scale="newtons")
    env.reset(seed=0)
    env.step(np.array([1e6]))
    run = env.unwrapped.episode.run()
    assert run.force_commanded[0] == 1e6 and run.force_applied[0] == 20.0
    obs, reward, terminated, truncated, info = env.step(np.array([np.nan]))
    assert terminated and not truncated and reward == 0.0
    assert info["status"] == "error" and "non-finite force nan" in info["reason"]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.array([0.0]))
    normalized = gymnasium.make("ipmj/CartPolePosition-v0")
    normalized.reset(seed=0)
    normalized.step(np.array([0.5]))
    assert normalized.unwrapped.episode.run().force_applied[0] == 10.0  # half the 20 N limit


def test_a_fall_terminates_with_the_task_s_reason():
    env = gymnasium.make("ipmj/CartPoleBalance-v0")
    env.reset(seed=0)
    terminated = False
    for _ in range(1000):
        _, _, terminated, truncated, info = env.step(np.array([1.0]))  # full force one way
        if terminated:
            break
    assert terminated and info["status"] == "fell" and "pendulum angle" in info["reason"]


def test_the_swingup_starts_hanging_with_no_angle_limit():
    env = gymnasium.make("ipmj/CartPoleSwingup-v0")
    obs, info = env.reset(seed=0)
    # [cos theta, sin theta, theta_dot, x, x_dot, reference]: hanging, the cart at 0.
    assert obs[0] == -1.0 and obs[1] == pytest.approx(0.0, abs=1e-12) and obs[3] == 0.0
    assert info["true_state"][0] == pytest.approx(math.pi, abs=1e-12)
    for _ in range(25):  # 0.25 s at 6 N: the cart stays on the +-0.4 m track
        obs, *_ = env.step(np.array([0.3]))
    assert env.unwrapped.episode.recorder.stop is None
    assert env.unwrapped.options.reward == "dm_control" and env.observation_space.shape == (6,)


@pytest.mark.parametrize("options, says", [
    ({"task": "juggle"}, "task must be one of position, velocity, balance, swingup, got 'juggle'"),
    ({"condition": "storm"}, "condition must be one of nominal, disturbance, mass_variation"),
    ({"condition": []}, "a non-empty sequence of them"),
    ({"force_limit": 0}, "force_limit must be a positive finite number of N"),
    ({"control_period": 0.0015}, "is not an integer multiple of the timestep"),
    ({"horizon": 0.001}, "horizon must be a number of s from control_period"),
    ({"cart_damping": -1.0}, "cart_damping"),
    ({"delay": 0.015}, "delay"),
    ({"action_scale": "volts"}, "action_scale must be one of normalized, newtons"),
    ({"swing": 1}, "unknown option 'swing'; the options are task, configuration"),
    ({"task": "swingup", "configuration": "hanging"}, "configuration must be 'upright'"),
    ({"task": "swingup", "reward": "sparse"}, "reward must be one of tracking, dm_control"),
])
def test_a_bad_option_is_a_value_error_naming_it(options, says):
    with pytest.raises(ValueError, match=None) as info:
        EnvOptions.from_kwargs(**options)
    assert says in str(info.value)


def test_the_reward_terms_are_dm_control_s_tolerance():
    from dm_control.utils import rewards

    for x in (0.0, 0.01, -0.2, 0.3, 0.5, -1.7, 5.0):
        for margin in (0.3, ANGLE_MARGIN, 20.0):
            expected = rewards.tolerance(x, bounds=(0.0, 0.0), margin=margin, sigmoid="gaussian", value_at_margin=0.1)
            assert tolerance(x, margin) == pytest.approx(float(expected), rel=1e-12, abs=1e-300)


def test_render_gives_an_rgb_frame_of_the_plant():
    from ipmj.output import render

    ok, why = render.gl_available()
    if not ok:
        pytest.skip(f"no OpenGL backend: {why}")
    env = gymnasium.make("ipmj/CartPoleBalance-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def singles_and_vector(env_id: str, n: int, steps: int, **options):
    """Step a vector environment of ``n`` copies and ``n`` single environments (seeds 10 + i)
    with the same seeded random actions; every step's results of both."""
    vec = gymnasium.make_vec(env_id, num_envs=n, **options)
    singles = [gymnasium.make(env_id, **options) for _ in range(n)]
    rng = np.random.default_rng(0)
    v_obs, _ = vec.reset(seed=10)
    s_obs = [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)]
    assert np.array_equal(v_obs, np.stack(s_obs))
    done = np.zeros(n, dtype=bool)
    ended = 0
    for _ in range(steps):
        actions = rng.uniform(-1.0, 1.0, size=(n, 1))
        v_obs, v_rew, v_term, v_trunc, _ = vec.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                obs, rew, term, trunc = env.reset()[0], 0.0, False, False
            else:
                obs, rew, term, trunc, _ = env.step(actions[i])
            assert np.array_equal(v_obs[i], obs) and v_rew[i] == rew, (i, v_obs[i], obs)
            assert (v_term[i], v_trunc[i]) == (term, trunc)
            done[i] = term or trunc
            ended += done[i]
    vec.close()
    return ended


@pytest.mark.parametrize("n", [1, 7, 64])
def test_the_vector_environment_is_n_single_ones_bit_for_bit_autoreset_included(n):
    assert type(gymnasium.make_vec("ipmj/CartPoleBalance-v0", num_envs=2).unwrapped).__name__ == "CartPoleVectorEnv"
    ended = singles_and_vector("ipmj/CartPoleBalance-v0", n, 60, horizon=0.2, condition=["nominal", "disturbance"],
                               sensor_noise=0.001)
    assert ended >= n  # every copy's episode ended at least once: its autoreset was compared too


def test_the_vector_swingup_and_dry_friction_copies_are_single_ones():
    singles_and_vector("ipmj/CartPoleSwingup-v0", 3, 25, horizon=0.1)
    singles_and_vector("ipmj/CartPolePosition-v0", 3, 25, horizon=0.1, cart_coulomb=0.5)


from dm_env import test_utils as dm_env_test_utils  # noqa: E402
from absl.testing import absltest  # noqa: E402


class TestDmEnvironment(dm_env_test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's own conformance tests on the dm_control environment (short episodes, so that
    their runs of many steps cross episode ends), on the balance task; its subclasses below on
    every other task."""

    task = "balance"

    def make_object_under_test(self):
        return ipmj.envs.dm_env(self.task, seed=0, horizon=0.05, condition="disturbance", sensor_noise=0.001,
                                delay=0.02, initial_noise=1.0)


class TestDmEnvironmentPosition(TestDmEnvironment):
    task = "position"


class TestDmEnvironmentVelocity(TestDmEnvironment):
    task = "velocity"


class TestDmEnvironmentSwingup(TestDmEnvironment):
    task = "swingup"


def test_the_dm_env_and_the_gymnasium_env_give_the_same_episode():
    dm = ipmj.envs.dm_env("balance", seed=4, horizon=0.3, condition="disturbance", sensor_noise=0.001)
    gym = gymnasium.make("ipmj/CartPoleBalance-v0", horizon=0.3, condition="disturbance", sensor_noise=0.001)
    step = dm.reset()
    obs, _ = gym.reset(seed=4)
    assert np.array_equal(np.array(list(step.observation.values())), obs)
    actions = np.random.default_rng(1).uniform(-1, 1, size=40)
    for a in actions:
        step = dm.step(np.array([a]))
        obs, reward, terminated, truncated, _ = gym.step(np.array([a]))
        assert np.array_equal(np.array(list(step.observation.values())), obs) and step.reward == reward
        if terminated or truncated:
            assert step.last() and step.discount == (0.0 if terminated else 1.0)
            break
        assert step.mid()
    assert truncated or terminated


def test_the_docs_training_loop_and_its_judgement_run_as_written(tmp_path, monkeypatch, capsys):
    import re
    import runpy
    import shlex
    from pathlib import Path

    from ipmj.cli import main

    root = Path(__file__).resolve().parents[1]
    section = (root / "docs" / "learning.md").read_text()
    (code,) = re.findall(r"^```python\n(.*?)^```", section, flags=re.S | re.M)
    namespace: dict = {}
    exec(compile(code, "docs/learning.md", "exec"), namespace)
    assert namespace["observations"].shape == (8, 5) and namespace["rewards"].shape == (8,)
    (commands,) = re.findall(r"^```sh\n(.*?)^```", section, flags=re.S | re.M)
    train, judge = (shlex.split(line) for line in commands.strip().splitlines())
    monkeypatch.chdir(root)
    out = tmp_path / "trained_policy.json"
    assert train[:2] == ["python", "examples/train_policy.py"]
    monkeypatch.setattr("sys.argv", [train[1], "--out", str(out), "--iterations", "2", "--directions", "2",
                                     "--horizon", "1"])  # the same script, a short training
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(root / train[1]), run_name="__main__")
    assert done.value.code == 0 and out.is_file()
    argv = [str(out) if a == "trained_policy.json" else a for a in judge[1:]]
    assert main([*argv, "--out", str(tmp_path / "rep"), "--no-progress", "--logs", "none"]) == 0
    assert "examples.policy:linear_policy (tuned gains) against the tuned controllers" in capsys.readouterr().out

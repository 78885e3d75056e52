"""The swing-up task (issue 47): the protocol's task, the energy controller on both engines,
its catch and fall back, its index, and the environments on the same task definition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipmj.indices import metrics
from ipmj.cli import main
from ipmj.controllers.energy import EnergyController, energy_step, pack, pendulum_energy
from ipmj.plant.equations import energy
from ipmj.indices.evaluation import evaluate, measures_for, swingup_energy_error
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import SWINGUP, TRACK_HALF_TRAVEL, task
from ipmj.runs.scenario import Scenario, run_scenario, scenario_run
from ipmj.loop.simulation import simulate
from ipmj.swingup.plugin import DEFAULTS, build_catch

#: How far the two engines' runs may differ (state, forces): they run one law, so 0 is measured.
ENGINE_TOLERANCE = 1e-9
#: The swing-up must be done by then, s (measured 3.9 s, docs/controllers.md), with this much
#: track left, m.
SWUNG_BY, TRACK_MARGIN = 6.0, 0.05


@pytest.mark.parametrize("condition", ["nominal", "disturbance"])
def test_the_energy_controller_swings_up_within_the_track_on_both_engines(condition):
    runs = {e: run_scenario(Scenario(controller="energy", task="swingup", condition=condition), engine=e)
            for e in ("native", "python")}
    for engine, run in runs.items():
        idx = evaluate(run, SWINGUP, "swing-up")["indices"]
        assert run.status == "completed", (engine, run.reason)
        assert idx["swingup_time"] is not None and 1.0 < idx["swingup_time"] < SWUNG_BY, (engine, idx)
        assert idx["peak_travel"] < TRACK_HALF_TRAVEL - TRACK_MARGIN and idx["peak_force"] <= 20.0
        assert abs(run.state[-1, 0]) < SWINGUP.bands.angle and abs(run.state[-1, 2]) < SWINGUP.bands.cart
    native, python = runs["native"], runs["python"]
    assert len(native) == len(python)
    for name in ("state", "force_applied", "internals"):
        assert np.max(np.abs(getattr(native, name) - getattr(python, name))) <= ENGINE_TOLERANCE, name


def test_the_catch_takes_over_and_a_failed_catch_falls_back_to_pumping():
    def controller(catch):
        return EnergyController(TABLE_I, catch=catch, force_limit=20.0, **DEFAULTS)

    def run(c):
        plant = CartPolePlant(TABLE_I.replace(force_limit=20.0))
        return simulate(plant, c, reference=SWINGUP.reference, duration=6.0, initial_state=SWINGUP.initial_state(),
                        angle_limit=SWINGUP.angle_limit, track_limit=SWINGUP.track_limit, engine="python")

    lqr = build_catch("lqr", params=TABLE_I, control_period=0.001, force_limit=20.0)
    caught = run(controller(lqr))
    mode, catches = caught.signal("energy_mode"), caught.signal("energy_catches")
    assert caught.status == "completed" and catches[-1] == 1.0 and mode[-1] == 1.0
    first = int(np.argmax(mode))
    assert abs(caught.state[first, 0]) < DEFAULTS["theta_catch"] <= abs(caught.state[first - 1, 0])

    class Limp:  # a catch that does nothing: the pendulum falls through the release angle
        name, signal_names = "limp", ()

        def reset(self):
            self.resets = getattr(self, "resets", 0) + 1

        def __call__(self, t, state, reference):
            return 0.0

        def signals(self):
            return ()

    limp = Limp()
    failed = run(controller(limp))
    mode = failed.signal("energy_mode")
    back = np.flatnonzero(np.diff(mode) < 0) + 1  # catch -> pump
    assert back.size >= 1 and failed.signal("energy_catches")[-1] >= 2
    assert all(abs(failed.state[k, 0]) > DEFAULTS["theta_release"] for k in back)
    assert limp.resets >= 3  # at the run's start and at every catch


def test_the_pumped_energy_is_the_analytic_model_s():
    rng = np.random.default_rng(0)
    states = rng.uniform([-math.pi, -10, -0.4, 0], [math.pi, 10, 0.4, 0], size=(200, 4))  # cart at rest
    e = pendulum_energy(states[:, 0], states[:, 1], TABLE_I)
    assert np.allclose(e, energy(states, TABLE_I, "upright"), rtol=0, atol=1e-12)
    mgl = TABLE_I.m * TABLE_I.g * TABLE_I.l
    assert pendulum_energy(math.pi, 0.0, TABLE_I) == pytest.approx(-mgl, abs=1e-15)
    par = pack(TABLE_I, force_limit=20.0, **DEFAULTS)
    for s, expected in zip(states[:20], e[:20]):
        sig = np.zeros(3)
        energy_step(par, np.array([0.0, 0.0]), s, 0.0, 0.0, sig)
        assert sig[0] == pytest.approx(expected - mgl, abs=1e-12)


def test_the_energy_error_index_follows_the_run():
    run = run_scenario(Scenario(controller="energy", task="swingup"), engine="python")
    error = swingup_energy_error(run)
    assert error[0] == pytest.approx(-2 * TABLE_I.m * TABLE_I.g * TABLE_I.l, rel=1e-12)  # hanging at rest
    assert abs(error[-1]) < 1e-6 and np.allclose(error, run.signal("energy_error"), atol=1e-12)


@pytest.mark.parametrize("engine", ["native", "python"])
def test_leaving_the_track_is_fell_with_the_reason(engine):
    no_track_term = {"k_x": 0.0, "k_v": 0.0, "accel_limit": 14.0, "k_energy": 200.0}
    run = run_scenario(Scenario(controller="energy", task="swingup"), gains=no_track_term, engine=engine)
    assert run.status == "fell" and f"beyond the track limit of +-{TRACK_HALF_TRAVEL:g} m" in run.reason
    assert abs(run.final_state[2]) > TRACK_HALF_TRAVEL
    assert evaluate(run, SWINGUP, "swing-up")["indices"] is None


def test_the_swingup_time_is_when_both_bands_hold_to_the_end():
    t = np.arange(0, 5.0, 0.001)
    theta = np.where(t < 2.0, 3.0, 0.01)
    x = np.where(t < 3.0, 0.1, 0.001)
    assert metrics.swingup_time(t, theta, x, angle_band=0.05, cart_band=0.008) == pytest.approx(3.0, abs=1e-9)
    assert metrics.swingup_time(t, theta, x, angle_band=0.05, cart_band=0.2) == pytest.approx(2.0, abs=1e-9)
    assert metrics.swingup_time(t, theta + (t > 4.9), x, angle_band=0.05, cart_band=0.2) == math.inf
    with pytest.raises(ValueError, match="angle_band must be positive"):
        metrics.swingup_time(t, theta, x, angle_band=0.0, cart_band=0.2)


def test_the_task_is_one_definition_for_the_protocol_and_the_environments():
    import gymnasium

    import ipmj.envs
    from ipmj.envs import core

    assert task("swingup") is SWINGUP and measures_for("swingup") == ("swing-up",)
    spec = scenario_run(Scenario(controller="energy", task="swingup"))
    assert np.array_equal(spec.initial_state, SWINGUP.start) and spec.track_limit == SWINGUP.track_limit
    assert spec.angle_limit == SWINGUP.angle_limit and spec.metadata["task"]["bands"]["cart"] == SWINGUP.bands.cart
    assert core.SWINGUP is SWINGUP and core.EnvOptions(task="swingup").task_def is SWINGUP
    env = gymnasium.make("ipmj/CartPoleSwingup-v0")
    _, info = env.reset(seed=0)
    episode = env.unwrapped.episode
    assert episode.task is SWINGUP and np.array_equal(info["true_state"], SWINGUP.start)
    assert (episode.recorder.track_limit, episode.recorder.angle_limit) == (SWINGUP.track_limit, SWINGUP.angle_limit)
    dm = ipmj.envs.dm_env("swingup", seed=0)
    assert dm.task.episode.task is SWINGUP
    assert TRACK_HALF_TRAVEL == 0.4 and SWINGUP.bands.angle == pytest.approx(0.02 * math.pi)


def test_a_random_policy_earns_a_reward_and_the_observation_does_not_jump():
    import gymnasium

    import ipmj.envs  # noqa: F401

    env = gymnasium.make("ipmj/CartPoleSwingup-v0")
    rewards, jumps, wrapped = [], [], False
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        assert obs.shape == (6,) and obs[0] == -1.0 and abs(obs[1]) < 1e-12  # cos, sin of pi
        rng, theta = np.random.default_rng(seed), info["true_state"][0]
        for _ in range(1000):
            new, r, term, trunc, info = env.step(rng.uniform(-1, 1, size=1))
            rewards.append(r)
            jumps.append(np.max(np.abs(new[:2] - obs[:2])))
            if abs(info["true_state"][0] - theta) > 6.0:  # theta crossed +-pi: jumped by about 2 pi
                wrapped = True
                assert np.max(np.abs(new[:2] - obs[:2])) < 0.1  # its cosine and sine moved on smoothly
            obs, theta = new, info["true_state"][0]
            if term or trunc:
                break
    assert wrapped and max(jumps) < 0.1  # at most the pendulum's turn in one 10 ms step
    # dm_control's shaping: (1 + cos theta) / 2 ... > 0 once the pendulum moves (the old reward
    # earned at most 3e-8 here).
    assert np.mean(rewards) > 1e-3 and max(rewards) > 1e-2 and all(0.0 <= r <= 1.0 for r in rewards)
    from ipmj.envs.core import dm_control_reward
    assert dm_control_reward(0.0, 0.0, 0.0, 0.0) == 1.0 and dm_control_reward(math.pi, 0.0, 0.0, 0.0) == 0.0


def test_a_catch_that_does_not_exist_is_one_line_and_status_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--task", "swingup", "--controller", "energy", "--catch", "juggler"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "--catch" in err and "'juggler'" in err
    assert main(["run", "--task", "swingup", "--controller", "lqr", "--catch", "pid"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--catch pid needs --controller energy" in err


def test_under_noise_an_offset_cart_or_a_swinging_pendulum_is_not_swung_up():
    # The noisy bands widen to five times the final window's fluctuation about its own mean:
    # an offset is not noise (about 0, a cart held 15 mm off centre would get a 75 mm band),
    # and a pendulum still swinging is not a noise floor (its band would cover every angle).
    import dataclasses

    run = run_scenario(Scenario(controller="energy", task="swingup", condition="disturbance", seed=1))
    indices = evaluate(run, SWINGUP, "swing-up")["indices"]
    assert indices["swingup_time"] < SWUNG_BY and indices["cart_band"] == SWINGUP.bands.cart  # the noise is small
    late = run.time > indices["swingup_time"]
    offset = run.state.copy()
    offset[late, 2] += 0.015
    not_swung = lambda state: evaluate(dataclasses.replace(run, state=state), SWINGUP, "swing-up")["indices"]  # noqa: E731
    assert not_swung(offset)["swingup_time"] is None  # not swung up (inf is None in the indices)
    swinging = run.state.copy()
    swinging[:, 0] = np.angle(np.exp(1j * (math.pi + 2.5 * np.sin(2 * math.pi * 0.8 * run.time))))
    assert not_swung(swinging)["swingup_time"] is None

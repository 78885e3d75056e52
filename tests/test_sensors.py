"""Sensors (issue 12): noise, quantisation and delay of what the controller sees, on known signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipmj.controllers.base import Controller
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.plant.sensors import IDEAL, SensorModel, delay_ticks, quantise
from ipmj.plant.mjcf import shared_plant
from ipmj.problem.tasks import Step
from ipmj.loop.record import Run
from ipmj.gains.sets import FAMILIES
from ipmj.loop.simulation import simulate

TRAJECTORY = Run.ARRAY_FIELDS


class Recording:
    """A controller that records what it sees and pushes with a known force."""

    name = "recording"
    signal_names: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.seen: list[list[float]] = []

    def reset(self) -> None:
        self.seen = []

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        self.seen.append(state.tolist())
        return 0.5 * math.sin(20.0 * t)

    def signals(self) -> tuple[float, ...]:
        return ()


def _run(sensors, seed=3, duration=0.3):
    c = Recording()
    assert isinstance(c, Controller)
    run = simulate(shared_plant("hanging"), c, reference=Step(0.0), duration=duration, seed=seed,
                   initial_state=np.array([0.3, 0.0, 0.0, 0.0]), engine="python", sensors=sensors)
    return run, np.array(c.seen)


def test_quantise_rounds_half_up_to_multiples():
    assert quantise(0.25, 0.5) == 0.5 and quantise(-0.25, 0.5) == 0.0 and quantise(0.74, 0.5) == 0.5
    assert quantise(1.3, 0.0) == 1.3


def test_no_sensor_model_is_bit_identical_and_measured_is_the_state():
    plain, seen = _run(None)
    ideal, _ = _run(IDEAL)
    assert plain.measured is None and ideal.measured is None and plain.equals(ideal)
    assert np.array_equal(seen, plain.state[: len(seen)])
    assert plain.measured_state is plain.state and "sensors" not in plain.metadata


@pytest.mark.parametrize("d", [1, 7])
def test_delay_hands_the_controller_the_state_d_ticks_earlier(d):
    run, seen = _run(SensorModel(delay_ticks=d))
    state = run.state[: len(seen)]
    assert np.array_equal(seen[d:], state[:-d])
    assert np.array_equal(seen[:d], np.repeat(state[:1], d, axis=0))  # before tick d: tick 0's state
    assert np.array_equal(run.measured[: len(seen)], seen)
    assert not np.array_equal(seen, state)  # the pendulum swings: a delay is seen


def test_quantisation_gives_multiples_within_half_a_step():
    q = (0.01, 0.05, 0.002, 0.02)
    run, seen = _run(SensorModel(quantization=q))
    state = run.state[: len(seen)]
    for i in range(4):
        assert np.array_equal(seen[:, i], q[i] * np.round(seen[:, i] / q[i]))  # q times a whole number
        assert np.all(np.abs(seen[:, i] - state[:, i]) <= q[i] / 2 + 1e-15)
        assert np.array_equal(seen[:, i], q[i] * np.floor(state[:, i] / q[i] + 0.5))


def test_noise_has_the_stated_std_is_seeded_and_leaves_the_disturbance_alone():
    std = (0.01, 0.1, 0.001, 0.02)
    run, seen = _run(SensorModel(noise_std=std), duration=2.0)
    again, seen2 = _run(SensorModel(noise_std=std), duration=2.0)
    assert np.array_equal(seen, seen2) and run.equals(again)
    diff = seen - run.state[: len(seen)]
    n = len(diff)
    for i in range(4):
        # the sample std of n Gaussians: std * (1 +- 4 / sqrt(2 n))
        assert abs(diff[:, i].std() / std[i] - 1) < 4 / math.sqrt(2 * n)
    other, _ = _run(SensorModel(noise_std=std), seed=4, duration=2.0)
    assert not np.array_equal(other.measured - other.state, diff)


def test_noise_is_drawn_after_the_disturbance():
    s = Scenario("pid", "position", "disturbance", "upright", "tuned", 5, duration=0.5)
    noisy = Scenario("pid", "position", "disturbance", "upright", "tuned", 5, duration=0.5, sensor_noise=0.001)
    a, b = run_scenario(s, engine="python"), run_scenario(noisy, engine="python")
    assert np.array_equal(a.disturbance, b.disturbance) and np.any(a.disturbance != 0)


def test_bad_sensor_options_are_refused():
    with pytest.raises(ValueError, match="noise_std"):
        SensorModel(noise_std=(0.1, -1, 0, 0))
    with pytest.raises(ValueError, match="quantization"):
        SensorModel(quantization=(0.1, 0.1))
    with pytest.raises(ValueError, match="delay_ticks"):
        SensorModel(delay_ticks=1.5)
    with pytest.raises(ValueError, match="whole number"):
        delay_ticks(0.0015, 0.001)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        delay_ticks(2.0, 0.001)
    assert delay_ticks(0.005, 0.001) == 5
    with pytest.raises(ValueError, match="whole number"):
        Scenario("pid", "position", delay=0.0005)


@pytest.mark.parametrize("family", FAMILIES)
def test_native_equals_python_with_every_sensor_option(family):
    for conf, gains in (("upright", "tuned"), ("hanging", "tuned"), ("upright", "paper")):
        s = Scenario(family, "position", "disturbance", conf, gains, 2, duration=1.0,
                     sensor_noise=(0.002, 0.02, 0.001, 0.01), quantization=(0.001, 0.0, 0.0005, 0.0), delay=0.003)
        py, nat = run_scenario(s, engine="python"), run_scenario(s, engine="native")
        for f in TRAJECTORY:
            x, y = getattr(py, f), getattr(nat, f)
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), (family, conf, f)
        assert (py.status, py.reason, py.end_time) == (nat.status, nat.reason, nat.end_time)
        assert py.metadata == nat.metadata and py.measured is not None
        m = py.measured
        assert np.array_equal(m[:, 0], 0.001 * np.round(m[:, 0] / 0.001))


def test_native_delay_alone_reads_the_recorded_rows():
    s = Scenario("lqr", "velocity", "nominal", "upright", "tuned", 0, duration=0.5, delay=0.004)
    nat = run_scenario(s, engine="native")
    assert np.array_equal(nat.measured[4:], nat.state[:-4]) and np.array_equal(nat.measured[:4], nat.state[[0] * 4])
    assert nat.equals(run_scenario(s, engine="python"))


def test_scenario_sensor_fields_key_and_stem():
    base = Scenario("pid", "position")
    assert "sensor_noise" not in base.as_dict() and base.stem == "position_nominal_upright_tuned_pid_s0"
    s = Scenario("pid", "position", sensor_noise=0.01, quantization=[0.001, 0, 0.0005, 0], delay=0.002)
    assert s.sensor_noise == (0.01,) * 4 and s.quantization == (0.001, 0.0, 0.0005, 0.0)
    assert s.stem.endswith("_sn0.01_q0.001x0x0.0005x0_dl0.002")
    assert Scenario.from_dict(s.as_dict()) == s and s.key != base.key
    assert s.sensor_model == SensorModel((0.01,) * 4, (0.001, 0, 0.0005, 0), 2)


SENSOR_FLAGS = ("--sensor-noise", "0.001,0.01,0.0005,0.005", "--quantization", "0.0005", "--delay", "0.002")


def test_cli_run_with_every_sensor_option_replays_exactly(tmp_path, capsys):
    from ipmj.cli import main

    assert main(["run", "--controller", "pid", "--gains", "paper", "--task", "position", "--configuration",
                 "hanging", "--out", str(tmp_path), "--duration", "1", *SENSOR_FLAGS]) == 0
    s = Scenario("pid", "position", "nominal", "hanging", "paper", 0, duration=1.0,
                 sensor_noise=(0.001, 0.01, 0.0005, 0.005), quantization=0.0005, delay=0.002)
    assert s.stem == "position_nominal_hanging_paper_pid_s0_d1_sn0.001x0.01x0.0005x0.005_q0.0005_dl0.002"
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{s.stem}.json", f"{s.stem}.mcap"]
    capsys.readouterr()
    assert main(["replay", str(tmp_path / f"{s.stem}.mcap")]) == 0
    out = capsys.readouterr().out
    assert "largest difference from the logged trajectory: 0\n" in out


@pytest.mark.parametrize("flag, value", [("--delay", "0.0015"), ("--delay", "2"), ("--sensor-noise", "1,2"),
                                         ("--quantization", "-1"), ("--sensor-noise", "nan")])
def test_cli_refuses_bad_sensor_options(flag, value, tmp_path, capsys):
    from ipmj.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["run", "--controller", "pid", "--task", "position", "--out", str(tmp_path), flag, value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and value in err


def test_log_keeps_true_and_measured_state_apart(tmp_path):
    from ipmj import log
    from ipmj.log.reader import channel_by_topic, read_log_bytes
    from ipmj.log.scanner import scan

    s = Scenario("hybrid", "position", "disturbance", "upright", "tuned", 1, duration=0.6,
                 sensor_noise=0.001, quantization=(0.001, 0, 0, 0), delay=0.002)
    run = run_scenario(s)
    path = log.write(run, tmp_path / "sensed.mcap", chunk_ticks=100)
    back = log.read(path)
    assert back.equals(run) and np.array_equal(back.measured, run.measured)
    assert not np.array_equal(back.measured, back.state)
    found = scan(read_log_bytes(path), True)
    assert channel_by_topic(found, log.TOPIC_MEASURED_STATE) is not None
    plain = run_scenario(Scenario("hybrid", "position", duration=0.6))
    plain_path = log.write(plain, tmp_path / "plain.mcap")
    assert channel_by_topic(scan(read_log_bytes(plain_path), True), log.TOPIC_MEASURED_STATE) is None
    again = log.read(plain_path)
    assert again.measured is None and again.measured_state is again.state and again.equals(plain)


def test_cli_run_with_every_plant_and_sensor_option_replays_exactly(tmp_path, capsys):
    # Issue 12's "replay of a run with every option reports a difference of 0": the plant's
    # friction, damping and actuator limit and the sensors' noise, resolution and delay at once,
    # on a run that saturates (the hybrid's tuned balance, a 15 N limit: it saturates on 65% of
    # the ticks; at 12 N the gains tuned for 20 N drop the pendulum).
    from ipmj import log
    from ipmj.cli import main

    flags = ["--cart-damping", "0.3", "--pivot-damping", "0.002", "--cart-coulomb", "0.5", "--force-limit", "15",
             *SENSOR_FLAGS]
    assert main(["run", "--controller", "hybrid", "--task", "balance", "--configuration", "upright",
                 "--condition", "disturbance", "--seed", "3", "--out", str(tmp_path), "--duration", "2",
                 *flags]) == 0
    (path,) = tmp_path.glob("*.mcap")
    assert "_cd0.3_pd0.002_cc0.5_fl15_sn" in path.name
    run = log.read(path)
    assert run.status == "completed" and np.max(np.abs(run.force_applied)) == 15.0
    assert not np.array_equal(run.measured_state, run.state)  # the controller saw the sensors
    capsys.readouterr()
    assert main(["replay", str(path)]) == 0
    out = capsys.readouterr().out
    assert "largest difference in measured_state: 0\n" in out
    assert "largest difference from the logged trajectory: 0\n" in out

"""The settling band of a noisy regulated signal (``ipmj.indices.settling``; issue 14, item 4), on
synthetic signals with closed forms, and where ``ipmj.indices.evaluation`` uses it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipmj.indices import metrics

from ipmj.indices import settling
from ipmj.indices.evaluation import evaluate
from ipmj.plant.parameters import ACTUATOR_LIMIT
from ipmj.problem.tasks import TASKS
from ipmj.runs.scenario import Scenario, run_scenario

DT = 0.001
T = np.arange(0.0, 10.0, DT)


@pytest.mark.parametrize("seed", range(5))
def test_a_decaying_exponential_in_white_noise_settles_where_it_crosses_the_band(seed):
    amplitude, tau, sigma = 0.1, 0.3, 1e-3
    rng = np.random.default_rng(seed)
    y = amplitude * np.exp(-T / tau) + rng.normal(0.0, sigma, T.size)
    # The noise level is the RMS of the last 20% (the exponential is 1e-11 there): sigma.
    assert settling.noise_level(T, y) == pytest.approx(sigma, rel=0.05)
    h = settling.noise_band(T, y)
    assert h == pytest.approx(settling.NOISE_MULTIPLE * settling.noise_level(T, y), rel=1e-12)
    assert h > 0.02 * np.max(np.abs(y))  # the noise term decides the band here
    ts = settling.noisy_regulation_settling_time(T, y)
    # Closed form: the exponential enters the band at tau ln(A / h); a noise sample can lift
    # it out again only while the exponential is above h - 4 sigma (a 4-sigma sample).
    enters = tau * math.log(amplitude / h)
    last_lift = tau * math.log(amplitude / (h - 4 * sigma))
    assert enters - 2 * DT <= ts <= last_lift + DT
    # The 2% band of the excursion lies inside the noise (2 sigma): the noise decides it.
    assert metrics.regulation_settling_time(T, y) > 5.0
    assert metrics.regulation_info(T, y, noisy=True).settling_time == ts


def test_without_noise_the_band_is_the_two_percent_band():
    amplitude, tau = 0.1, 0.3
    y = amplitude * np.exp(-T / tau)
    # Noise level 0 (to rounding): the band is 2% of the peak, entered at tau ln(50).
    assert settling.noise_band(T, y) == pytest.approx(0.02 * amplitude, rel=1e-12)
    expected = tau * math.log(50.0)
    assert settling.noisy_regulation_settling_time(T, y) == pytest.approx(expected, abs=1.5 * DT)
    assert settling.noisy_regulation_settling_time(T, y) == metrics.regulation_settling_time(T, y)


@pytest.mark.parametrize("seed", range(3))
def test_pure_noise_and_oscillations_that_do_not_decay_are_not_settled(seed):
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1e-3, T.size)
    # Pure noise: nothing rises above the noise floor, nothing settles (documented).
    assert settling.noisy_regulation_settling_time(T, noise) == math.inf
    # A growing oscillation, a sustained one, with noise or without.
    growing = 0.01 * np.exp(T / 4.0) * np.sin(2 * np.pi * T)
    sustained = 0.05 * np.sin(2 * np.pi * 0.7 * T)
    for y in (growing, growing + noise, sustained, sustained + noise):
        assert settling.noisy_regulation_settling_time(T, y) == math.inf
    # A kick far smaller than the noise floor is no transient either.
    small = 2e-3 * np.exp(-T / 0.3) + noise
    assert settling.noisy_regulation_settling_time(T, small) == math.inf
    # A kick well above it settles.
    assert settling.noisy_regulation_settling_time(T, 0.1 * np.exp(-T / 0.3) + noise) < 2.0


def test_sample_conventions_and_bad_input():
    t = np.arange(11.0)
    y = np.array([0, 4, -2, 1, 0, 0, 0, 0, 0, 0, 0], dtype=float)
    # Noise level 0 at the end: h = 2% of 4; the last sample outside is k = 3: settled at t[4].
    assert settling.noisy_regulation_settling_time(t, y) == 4.0
    assert settling.noisy_regulation_settling_time(t, y, disturbance_start=1.0) == 3.0
    assert settling.noisy_regulation_settling_time(t, np.zeros(11)) == 0.0
    with pytest.raises(ValueError, match="window must be in"):
        settling.noise_level(t, y, window=0.0)
    with pytest.raises(ValueError, match="multiple must be a positive number"):
        settling.noise_band(t, y, multiple=-1.0)
    with pytest.raises(ValueError, match="band must be in the open interval"):
        settling.noisy_regulation_settling_time(t, y, band=1.0)


def test_evaluation_uses_the_noise_band_only_under_a_random_disturbance():
    def angle(condition: str) -> tuple[float | None, np.ndarray, np.ndarray]:
        s = Scenario("lqr", "balance", condition, "upright", "design", seed=1, force_limit=ACTUATOR_LIMIT)
        run = run_scenario(s)
        assert run.status == "completed"
        return evaluate(run, TASKS["balance"], "pendulum angle")["indices"]["settling_time"], run.time, \
            run.signal("theta")

    noisy_ts, t, theta = angle("disturbance")
    assert noisy_ts == pytest.approx(settling.noisy_regulation_settling_time(t, theta), abs=1e-12)
    nominal_ts, t, theta = angle("nominal")
    assert nominal_ts == pytest.approx(metrics.regulation_settling_time(t, theta), abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_a_noisy_first_order_step_settles_where_it_enters_the_noise_band(seed):
    step, tau, sigma = 0.3, 0.5, 2e-3
    rng = np.random.default_rng(seed)
    y = step * (1.0 - np.exp(-T / tau)) + rng.normal(0.0, sigma, T.size)
    final = float(y[T >= T[-1] - 0.05 * T[-1]].mean())
    rel = settling.noisy_step_band(T, y, step=step, final_value=final)
    h = rel * step
    # The noise term decides: 5 sigma = 10 mm against the 2% band's 6 mm.
    assert h == pytest.approx(settling.NOISE_MULTIPLE * sigma, rel=0.06) and rel > 0.02
    ts = metrics.settling_time(T, y, band=rel, final_value=final)
    # Closed form as for the regulation band: enters at tau ln(step / h), can be lifted out
    # again by a 4-sigma sample only while the exponential is above h - 4 sigma.
    enters = tau * math.log(step / (h + abs(final - step)))
    last_lift = tau * math.log(step / (h - 4 * sigma - abs(final - step)))
    assert enters - 2 * DT <= ts <= last_lift + DT
    # The 2% band (6 mm = 3 sigma) is crossed by the noise all through the record.
    assert metrics.settling_time(T, y, band=0.02, final_value=final) > 5.0


def test_a_noisy_step_without_a_noise_floor_is_not_settled_and_bad_input_is_refused():
    y = 0.3 + 0.1 * np.sin(2 * math.pi * T)  # a sustained oscillation about the final value
    assert settling.noisy_step_band(T, y, step=0.3, final_value=0.3) == math.inf
    quiet = 0.3 * (1.0 - np.exp(-T / 0.5))
    assert settling.noisy_step_band(T, quiet, step=0.3, final_value=0.3) == 0.02  # no noise: 2%
    for bad in (0.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="step must be"):
            settling.noisy_step_band(T, quiet, step=bad, final_value=0.3)
    with pytest.raises(ValueError, match="multiple"):
        settling.noisy_step_band(T, quiet, step=0.3, final_value=0.3, multiple=-1.0)


def test_a_tracked_step_under_a_random_disturbance_uses_the_noise_band():
    # The design LQR's cart position under Table VI's input noise: its final window's noise
    # (about 1.4 mm) times 5 exceeds the 2% band (6 mm), so the band is the noise band.
    sc = Scenario("lqr", "position", "disturbance", "hanging", "design", seed=0, force_limit=ACTUATOR_LIMIT)
    run = run_scenario(sc)
    got = evaluate(run, TASKS["position"], "cart position")["indices"]["settling_time"]
    t, y = run.time, run.signal("x")
    final = float(y[t >= t[-1] - 0.05 * (t[-1] - t[0])].mean())
    rel = settling.noisy_step_band(t, y, step=0.3, final_value=final)
    assert rel > 0.02
    start = TASKS["position"].reference.start
    k0 = int(np.searchsorted(t, start))
    assert got == pytest.approx(metrics.settling_time(t[k0:], y[k0:], band=rel, final_value=final,
                                                      reference_start=start), abs=1e-12)
    assert got <= metrics.settling_time(t[k0:], y[k0:], band=0.02, final_value=final, reference_start=start)


def test_a_noisy_step_that_never_settles_is_not_settled_not_an_error():
    # The paper's PID on the hanging cart (the Position row alone: unstable, a growing swing)
    # under input noise: its final window is the response itself, no noise floor.
    sc = Scenario("pid", "position", "disturbance", "hanging", "paper", seed=0, duration=6.0,
                  force_limit=ACTUATOR_LIMIT)
    run = run_scenario(sc)
    t, y = run.time, run.signal("x")
    final = float(y[t >= t[-1] - 0.05 * (t[-1] - t[0])].mean())
    assert settling.noisy_step_band(t, y, step=0.3, final_value=final) == math.inf
    out = evaluate(run, TASKS["position"], "cart position")
    assert out["status"] == "completed" and out["indices"]["settling_time"] is None

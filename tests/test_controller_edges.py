"""Controller laws at their edges: both sides of the PID saturation, unwinding out of it, which
loop gets the reference, and the adaptive PID's full law and clamps, sample by sample."""

import numpy as np
import pytest

from ipmj.controllers.fuzzy import CompiledFuzzyInference, FuzzyPIDController
from ipmj.controllers.lqr import LQRController
from ipmj.controllers.mrac import DEFAULTS, AdaptivePID
from ipmj.controllers.pid import PID, LoopSum

DT = 0.001


# ------------------------------------------------------------------ PID saturation


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_pid_saturates_on_both_sides_and_stops_integrating(sign):
    pid = PID(kp=10.0, ki=100.0, kd=0.0, output_index=2, sample_time=0.01, output_limit=2.0)
    outs = [pid.update(sign * 1.0) for _ in range(100)]
    assert outs == [sign * 2.0] * 100
    assert pid.integral == 0.0  # saturated from the first sample, in the direction of the error


def test_pid_integrates_back_out_of_saturation():
    # The derivative kick saturates the output upwards while the error is negative: the
    # integrator then moves towards unsaturating, so it is advanced.
    pid = PID(kp=0.0, ki=10.0, kd=1.0, output_index=2, sample_time=0.01, derivative_filter_time=0.0,
              output_limit=1.0)
    assert pid.update(-1.0) == pytest.approx(-0.1, abs=1e-15)  # 10 * (-0.01), unsaturated
    assert pid.integral == pytest.approx(-0.01, abs=1e-15)
    assert pid.update(-0.5) == 1.0  # kd * 50 = 50 N: saturated upwards
    assert pid.integral == pytest.approx(-0.015, abs=1e-15)  # integrated while saturated
    # Saturated in the direction of the error: frozen.
    pid = PID(kp=0.0, ki=10.0, kd=1.0, output_index=2, sample_time=0.01, derivative_filter_time=0.0,
              output_limit=1.0)
    pid.update(1.0)
    assert pid.update(1.5) == 1.0 and pid.integral == pytest.approx(0.01, abs=1e-15)


def test_loop_sum_gives_the_reference_to_the_tracking_loops_only():
    angle = PID(kp=20.0, ki=0.0, kd=0.0, output_index=0)
    cart = PID(kp=3.0, ki=0.0, kd=0.0, output_index=2)
    joined = LoopSum([(angle, -1.0, False), (cart, -1.0, True)], name="two")
    state = np.array([0.05, 0.0, 0.1, 0.0])
    u = joined(0.0, state, 0.3)
    assert u == pytest.approx(-20.0 * (0.0 - 0.05) - 3.0 * (0.3 - 0.1), rel=1e-15)


def test_lqr_velocity_reference_position_integrates_the_reference():
    c = LQRController([0.0, 0.0, 2.0, 0.0], task_output="velocity", sample_time=0.01)
    s = np.zeros(4)
    for k in range(50):
        u = c(k * 0.01, s, 0.4)
        assert u == pytest.approx(2.0 * k * 0.01 * 0.4, rel=1e-12, abs=1e-15)
    assert c.signals() == pytest.approx((50 * 0.01 * 0.4,), rel=1e-12)


# ------------------------------------------------------------------ adaptive PID


@pytest.mark.parametrize("tf", [0.0, 0.01])
@pytest.mark.parametrize("normalised", [True, False])
def test_adaptive_pid_law_sample_by_sample(rng, tf, normalised):
    """u and every parameter update reconstructed from the logged signals (module docstring)."""
    gammas = dict(gamma_p=0.7, gamma_i=1.3, gamma_d=0.4, gamma_feedback=0.9)
    kp, ki, kd = 2.0, 1.5, 0.3
    ctrl = AdaptivePID(kp=kp, ki=ki, kd=kd, output_index=2, sample_time=DT, derivative_filter_time=tf,
                       normalised=normalised, **gammas)
    n = 3000
    r = 0.3 + 0.2 * np.sin(np.arange(n) * DT * 3.0)
    y = 0.25 * np.sin(np.arange(n) * DT * 2.0 + 0.4) + 0.01 * rng.normal(size=n)
    u = np.empty(n)
    sig = np.empty((n, 7))
    for k in range(n):
        u[k] = ctrl.step(r[k], y[k])
        sig[k] = ctrl.signals()
    params_after = sig[:, :4]
    params_used = np.vstack([np.ones(4), params_after[:-1]])  # sample k uses those after k - 1
    ym, em, phi = sig[:, 4], sig[:, 5], sig[:, 6]
    assert np.array_equal(em, y - ym)
    norm = DEFAULTS.normalisation_constant + ym**2 + phi**2 if normalised else np.ones(n)
    rates = np.column_stack([-gammas["gamma_p"] * em * ym, -gammas["gamma_i"] * em * ym,
                             -gammas["gamma_d"] * em * ym, gammas["gamma_feedback"] * em * phi]) / norm[:, None]
    np.testing.assert_allclose(params_after - params_used, DT * rates, rtol=0, atol=1e-15)
    # The control law with the parameters of each sample.
    t1, t2, t3, tfb = params_used.T
    lam1, lam2, lam3 = t1 * r - tfb * y, t2 * r - tfb * y, t3 * r - tfb * y
    integral = np.cumsum(lam2) * DT
    alpha = DT / (tf + DT)
    d = np.empty(n)
    acc = 0.0
    for k in range(n):
        raw = 0.0 if k == 0 else (lam3[k] - lam3[k - 1]) / DT
        acc += alpha * (raw - acc)
        d[k] = acc
    np.testing.assert_allclose(u, kp * lam1 + ki * integral + kd * d, rtol=1e-9, atol=1e-9)
    assert np.all(np.abs(params_after[-1] - 1.0) > 1e-3)  # every parameter moved


def test_every_adaptive_parameter_is_clamped_both_ways():
    ctrl = AdaptivePID(kp=1.0, ki=1.0, kd=1.0, output_index=2, gamma_p=1e6, gamma_i=1e6, gamma_d=1e6,
                       gamma_feedback=1e6, parameter_limit=3.0, normalised=False)
    for _ in range(5000):
        ctrl.step(1.0, 5.0)  # above the model: feed-forward down, feedback up
    assert ctrl.parameters() == (-3.0, -3.0, -3.0, 3.0)
    for _ in range(5000):
        ctrl.step(1.0, 0.5)  # below the model
    assert ctrl.parameters() == (3.0, 3.0, 3.0, -3.0)


# ------------------------------------------------------------------ fuzzy PI+D


def test_fuzzy_pid_change_of_error_sign_and_scaling():
    T = 0.002
    c = FuzzyPIDController(kp=0.0, ki=0.0, kd=0.01, sample_time=T, de_scale=0.05)
    ev = CompiledFuzzyInference()
    c(0.0, np.zeros(4), 0.0)
    u = c(T, np.array([0.0, 0.0, -0.004, 0.0]), 0.0)  # error rises by 0.004 in one sample
    de = 0.01 * 0.004 / T * 0.05
    assert c.signals()[1] == pytest.approx(de, rel=1e-12) and de > 0
    assert u == c.output_scale * ev(0.0, de) and u > 0

"""Tests of the MIT-rule model-reference adaptive PID (ipmj.controllers.mrac).

The textbook plants are simulated here, exactly discretised with a zero-order hold at 1 ms:
the controller's output is held over each sample, as the testbed's 1 kHz loop holds it.
The loop ``b Ki / (s (s + a))`` with ``a = 2 zeta omega_n = 2.7 1/s`` and
``Ki = omega_n^2 = 2.25`` follows the default reference model exactly at the nominal ``b = 1``;
it is built in two ways, a first-order plant ``b / (s + a)`` under pure integral action
(``theta_2`` adapts) and an integrating plant ``b / (s (s + a))`` (a cart with viscous friction)
under pure proportional action (``theta_1`` adapts). A plant gain ``b`` off nominal needs
``theta = 1 / b`` for both adapted parameters.
"""

from __future__ import annotations

import subprocess
import sys

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete, tf2ss

from ipmj.controllers.base import Controller
from ipmj.controllers.mrac import DEFAULTS, AdaptivePID, ReferenceModel
from ipmj.controllers.pid import PID, LoopSum

DT = 0.001
A_POLE = 2.0 * DEFAULTS.damping * DEFAULTS.natural_frequency  # 2.7 1/s
K_NOMINAL = DEFAULTS.natural_frequency ** 2  # 2.25: Ki (first-order plant) or Kp (integrating plant)
GAMMA = 0.5  # 1/s, normalised MIT rule
AMPLITUDE = 0.3  # reference amplitude (the paper's 0.3 m step)
PERIOD = 10.0  # s, square-wave period: each half (5 s) outlasts the model's ~3 s settling
DURATION = 60.0  # s
CONVERGED_BY = 50.0  # s: |e_m| < TOLERANCE * AMPLITUDE from here to the end
TOLERANCE = 0.02


class ZOHPlant:
    """SISO ``num(s) / den(s)`` under a zero-order hold at ``dt`` (exact discretisation)."""

    def __init__(self, num, den, dt: float = DT) -> None:
        ad, bd, cd, dd, _ = cont2discrete(tf2ss(num, den), dt, method="zoh")
        assert np.allclose(dd, 0.0)
        self.ad, self.bd, self.cd = ad, bd[:, 0], cd[0]
        self.x = np.zeros(ad.shape[0])

    def output(self) -> float:
        return float(self.cd @ self.x)

    def step(self, u: float) -> None:
        self.x = self.ad @ self.x + self.bd * u


def first_order_loop(b: float, gamma: float, **kw):
    """``b / (s + a)`` under integral action: the adapted parameters are theta_2 and theta_fb."""
    plant = ZOHPlant([b], [1.0, A_POLE])
    ctrl = AdaptivePID(kp=0.0, ki=K_NOMINAL, kd=0.0, output_index=2, gamma_p=0.0, gamma_i=gamma,
                       gamma_d=0.0, gamma_feedback=gamma, **kw)
    return plant, ctrl


def integrating_loop(b: float, gamma: float, **kw):
    """``b / (s (s + a))`` under proportional action: theta_1 and theta_fb adapt."""
    plant = ZOHPlant([b], [1.0, A_POLE, 0.0])
    ctrl = AdaptivePID(kp=K_NOMINAL, ki=0.0, kd=0.0, output_index=2, gamma_p=gamma, gamma_i=0.0,
                       gamma_d=0.0, gamma_feedback=gamma, **kw)
    return plant, ctrl


def square_wave(duration: float = DURATION, amplitude: float = AMPLITUDE, period: float = PERIOD):
    t = np.arange(int(round(duration / DT))) * DT
    return t, np.where((t % period) < period / 2, amplitude, -amplitude)


def simulate(plant: ZOHPlant, ctrl: AdaptivePID, reference: np.ndarray):
    """Closed loop, one controller call per sample. Returns (y, u, signals (n, 7))."""
    n = len(reference)
    y = np.empty(n)
    u = np.empty(n)
    sig = np.empty((n, len(ctrl.signal_names)))
    for k in range(n):
        y[k] = plant.output()
        u[k] = ctrl.step(reference[k], y[k])
        sig[k] = ctrl.signals()
        plant.step(u[k])
    return y, u, sig


def _index(ctrl: AdaptivePID, suffix: str) -> int:
    return ctrl.signal_names.index(f"{ctrl.name}_{suffix}")


# ------------------------------------------------------------------ 1. zero gains = PID


@pytest.mark.parametrize("tf", [0.01, 0.0])
def test_zero_adaptation_gains_is_exactly_pid(rng, tf):
    kw = dict(kp=3.0, ki=1.7, kd=0.4, output_index=2, sample_time=DT, derivative_filter_time=tf)
    pid = PID(**kw)
    mrac = AdaptivePID(**kw, gamma_p=0.0, gamma_i=0.0, gamma_d=0.0, gamma_feedback=0.0)
    r = rng.normal(size=3000)
    y = rng.normal(size=3000)
    state = np.zeros(4)
    for run in range(2):  # the second run after reset() must repeat the first
        u_pid = np.empty(len(r))
        u_mrac = np.empty(len(r))
        for k in range(len(r)):
            u_pid[k] = pid.update(r[k] - y[k])
            state[2] = y[k]
            u_mrac[k] = mrac(k * DT, state, r[k])
        np.testing.assert_allclose(u_mrac, u_pid, rtol=0, atol=1e-12)
        assert mrac.parameters() == (1.0, 1.0, 1.0, 1.0)
        assert mrac.integral == pytest.approx(pid.integral, abs=1e-12)
        pid.reset()
        mrac.reset()


def test_first_sample_has_no_derivative_kick():
    mrac = AdaptivePID(kp=0.0, ki=0.0, kd=5.0, output_index=2, gamma_p=0.0, gamma_i=0.0, gamma_d=0.0,
                       gamma_feedback=0.0)
    assert mrac.step(1.0, 0.0) == 0.0
    assert mrac.step(1.0, 0.0) == 0.0
    assert mrac.step(2.0, 0.0) > 0.0


# ------------------------------------------------------------------ 2. the model error converges


@pytest.mark.parametrize("b", [0.5, 2.0])
@pytest.mark.parametrize("loop", [first_order_loop, integrating_loop])
def test_model_error_converges_on_a_plant_with_the_wrong_gain(loop, b):
    t, r = square_wave()
    late = t >= CONVERGED_BY
    _, ctrl = loop(b, GAMMA)
    em = _index(ctrl, "model_error")
    _, _, sig = simulate(*loop(b, GAMMA), r)
    _, _, sig0 = simulate(*loop(b, 0.0), r)
    late_error = np.abs(sig[late, em]).max() / AMPLITUDE
    assert late_error < TOLERANCE, f"adaptive: max |e_m| / A = {late_error:.4f} after {CONVERGED_BY} s"
    assert np.abs(sig0[late, em]).max() / AMPLITUDE > 0.25  # fixed PID: the model error stays large
    # the adapted parameters end at the model-following values 1 / b
    theta = sig[-1, _index(ctrl, "theta1" if loop is integrating_loop else "theta2")]
    assert theta == pytest.approx(1.0 / b, rel=0.02)
    assert sig[-1, _index(ctrl, "theta_fb")] == pytest.approx(1.0 / b, rel=0.02)


def test_nominal_plant_follows_the_model_and_leaves_the_parameters_alone():
    t, r = square_wave(duration=20.0)
    plant, ctrl = integrating_loop(1.0, GAMMA)
    _, _, sig = simulate(plant, ctrl, r)
    assert np.abs(sig[:, _index(ctrl, "model_error")]).max() < 1e-3 * AMPLITUDE
    assert np.abs(sig[:, :4] - 1.0).max() < 1e-3


def test_unfiltered_feedback_sensitivity_cannot_find_the_gain():
    """With ``phi = y`` near model following the two updates nearly cancel (module docstring)."""
    t, r = square_wave()
    plant, ctrl = first_order_loop(0.5, GAMMA, feedback_sensitivity="output")
    _, _, sig = simulate(plant, ctrl, r)
    assert np.abs(sig[t >= CONVERGED_BY, _index(ctrl, "model_error")]).max() > TOLERANCE * AMPLITUDE


# ------------------------------------------------------------------ 3. direction of adaptation


@pytest.mark.parametrize("b, faster", [(0.5, False), (2.0, True)])
def test_parameters_move_as_the_mit_rule_says(b, faster):
    t, _ = square_wave(duration=2.0)
    r = np.full(len(t), AMPLITUDE)  # a step: the output lags (b < 1) or leads (b > 1) the model
    plant, ctrl = first_order_loop(b, GAMMA)
    _, _, sig = simulate(plant, ctrl, r)
    th2, thfb = sig[:, _index(ctrl, "theta2")], sig[:, _index(ctrl, "theta_fb")]
    ym, em, phi = (sig[:, _index(ctrl, s)] for s in ("model_output", "model_error", "feedback_signal"))
    # the logged increments are exactly the normalised MIT rule of the logged signals
    norm = DEFAULTS.normalisation_constant + ym ** 2 + phi ** 2
    np.testing.assert_allclose(np.diff(th2), (-DT * GAMMA * em * ym / norm)[1:], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.diff(thfb), (DT * GAMMA * em * phi / norm)[1:], rtol=0, atol=1e-15)
    moving = ym > 0.01 * AMPLITUDE
    assert np.all(ym >= 0) and np.all(phi >= 0)
    if faster:  # y ahead of the model: e_m > 0, less feed-forward, more feedback
        assert np.all(em[moving] > 0)
        assert th2[-1] < 1.0 and thfb[-1] > 1.0
    else:  # y lags the model: e_m < 0, more feed-forward, less feedback
        assert np.all(em[moving] < 0)
        assert th2[-1] > 1.0 and thfb[-1] < 1.0


@pytest.mark.parametrize("b", [0.5, 2.0])
def test_mit_sensitivities_have_the_sign_of_the_true_gradient(b):
    """Finite differences on the frozen loop: raising a feed-forward parameter raises y
    (d e_m / d theta_2 ~ +y_m), raising the feedback parameter lowers it (~ -phi), and the
    MIT step goes down the gradient of J = sum(e_m^2) / 2."""
    t, _ = square_wave(duration=4.0)
    r = np.full(len(t), AMPLITUDE)
    delta = 1e-4

    def run(attr=None):
        plant, ctrl = first_order_loop(b, 0.0)
        if attr:
            setattr(ctrl, attr, 1.0 + delta)
        return simulate(plant, ctrl, r), ctrl

    ((y0, _, sig), ctrl) = run()
    ym, em, phi = (sig[:, _index(ctrl, s)] for s in ("model_output", "model_error", "feedback_signal"))
    for attr, regressor in (("theta2", ym), ("theta_fb", -phi)):
        (y1, _, _), _ = run(attr)
        sensitivity = (y1 - y0) / delta  # d e_m / d theta = d y / d theta
        cosine = sensitivity @ regressor / np.linalg.norm(sensitivity) / np.linalg.norm(regressor)
        assert cosine > 0.9, (attr, cosine)
        gradient = em @ sensitivity  # dJ / d theta
        mit_direction = -(em @ regressor)  # sum over the run of the MIT rule's d theta / dt / gamma
        assert gradient != 0 and np.sign(mit_direction) == -np.sign(gradient), attr


# ------------------------------------------------------------------ 4. bookkeeping, validation


def test_reset_signals_describe_and_protocol():
    ctrl = AdaptivePID(kp=2.0, ki=1.0, kd=0.1, output_index=3, gamma_p=1.0, gamma_i=1.0, gamma_d=1.0,
                       gamma_feedback=1.0, name="vel")
    assert isinstance(ctrl, Controller)
    assert ctrl.signal_names == ("vel_theta1", "vel_theta2", "vel_theta3", "vel_theta_fb",
                                 "vel_model_output", "vel_model_error", "vel_feedback_signal")
    first = [ctrl(k * DT, np.array([0.0, 0.0, 0.0, 0.2 * np.sin(k * DT)]), 0.5) for k in range(500)]
    s = ctrl.signals()
    assert len(s) == len(ctrl.signal_names)
    assert s[:4] == ctrl.parameters() == (ctrl.theta1, ctrl.theta2, ctrl.theta3, ctrl.theta_fb)
    assert s[4:] == (ctrl.model_output, ctrl.model_error, ctrl.feedback_signal)
    assert ctrl.model_error == pytest.approx(0.2 * np.sin(499 * DT) - ctrl.model_output, abs=1e-15)
    assert ctrl.parameters() != (1.0, 1.0, 1.0, 1.0)
    ctrl.reset()
    assert ctrl.parameters() == (1.0, 1.0, 1.0, 1.0)
    assert ctrl.signals()[4:] == (0.0, 0.0, 0.0) and ctrl.integral == 0.0 and ctrl.derivative == 0.0
    again = [ctrl(k * DT, np.array([0.0, 0.0, 0.0, 0.2 * np.sin(k * DT)]), 0.5) for k in range(500)]
    assert again == first
    d = ctrl.describe()
    assert d["name"] == "vel" and d["gamma_feedback"] == 1.0 and d["output_index"] == 3
    assert d["reference_model"] == {"damping": 0.9, "natural_frequency": 1.5}


def test_parameters_are_clamped():
    ctrl = AdaptivePID(kp=1.0, ki=0.0, kd=0.0, output_index=2, gamma_p=1e6, gamma_i=0.0, gamma_d=0.0,
                       gamma_feedback=1e6, parameter_limit=3.0, normalised=False)
    for _ in range(5000):
        ctrl.step(1.0, 5.0)  # far above the model: less feed-forward, more feedback, without bound
    assert ctrl.theta1 == -3.0 and ctrl.theta_fb == 3.0
    for _ in range(5000):
        ctrl.step(1.0, 0.5)  # below the model (y > 0): more feed-forward, less feedback
    assert ctrl.theta1 == 3.0 and ctrl.theta_fb == -3.0


def test_works_as_a_loop_of_loopsum():
    kw = dict(kp=2.0, ki=0.5, kd=0.1, output_index=2, gamma_p=1.0, gamma_i=1.0, gamma_d=1.0,
              gamma_feedback=1.0)
    alone, inner = AdaptivePID(**kw), AdaptivePID(**kw)
    joined = LoopSum([(inner, -1.0, True)], name="joined")
    assert joined.signal_names == inner.signal_names
    for k in range(300):
        state = np.array([0.0, 0.0, 0.1 * np.cos(k * DT), 0.0])
        assert joined(k * DT, state, 0.3) == -alone.step(0.3, state[2])


GOOD = dict(kp=1.0, ki=1.0, kd=1.0, output_index=2, gamma_p=1.0, gamma_i=1.0, gamma_d=1.0, gamma_feedback=1.0)


@pytest.mark.parametrize("name, value", [
    ("kp", float("nan")), ("ki", "1"), ("kd", float("inf")), ("output_index", 4), ("output_index", True),
    ("gamma_p", -1.0), ("gamma_i", float("nan")), ("gamma_d", -0.1), ("gamma_feedback", -2.0),
    ("sample_time", 0.0), ("derivative_filter_time", -0.01), ("parameter_limit", 0.5),
    ("normalised", "yes"), ("normalisation_constant", 0.0), ("feedback_sensitivity", "raw"),
    ("reference_model", (0.9, 1.5)), ("name", ""),
])
def test_bad_arguments_raise_value_error_naming_them(name, value):
    with pytest.raises(ValueError) as info:
        AdaptivePID(**{**GOOD, name: value})
    assert name in str(info.value) and repr(value) in str(info.value)


@pytest.mark.parametrize("name, value", [("damping", 0.0), ("natural_frequency", float("nan"))])
def test_bad_reference_model_raises(name, value):
    with pytest.raises(ValueError, match=name):
        ReferenceModel(**{name: value})


def test_non_finite_inputs_raise():
    ctrl = AdaptivePID(**GOOD)
    with pytest.raises(ValueError, match="measured"):
        ctrl.step(0.3, float("nan"))
    assert ctrl.parameters() == (1.0, 1.0, 1.0, 1.0)


def test_module_does_not_import_mujoco():
    code = "import sys, ipmj.controllers.mrac; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False"]


# ------------------------------------------------------------------ 5. reference model


@pytest.mark.parametrize("model", [ReferenceModel(), ReferenceModel(damping=0.4, natural_frequency=6.0)])
def test_reference_model_step_response_matches_python_control(model):
    t = np.arange(5000) * DT
    num, den = model.transfer_function()
    expected = control.step_response(control.tf(list(num), list(den)), T=t).outputs
    got = model.discretise(DT).response(np.ones(len(t)))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # and the controller steps the same model once per call, logging y_m at the sample time
    ctrl = AdaptivePID(**{**GOOD, "reference_model": model})
    logged = np.empty(len(t))
    for k in range(len(t)):
        ctrl.step(1.0, 0.0)
        logged[k] = ctrl.model_output
    np.testing.assert_array_equal(logged, got)


def test_default_reference_model_settles_in_about_three_seconds():
    model = ReferenceModel()
    t = np.arange(10000) * DT
    y = model.discretise(DT).response(np.ones(len(t)))
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    settling = t[outside[-1] + 1]
    assert 2.5 < settling < 3.5 and model.settling_time_estimate() == pytest.approx(2.96, abs=0.01)
    assert y.max() - 1.0 < 0.002  # 0.15 % overshoot


@pytest.mark.parametrize("damping,natural_frequency,dt", [(0.9, 1.5, 0.001), (0.2, 7.0, 0.003), (1.5, 0.3, 0.01)])
def test_zero_order_hold_is_scipy_signals_bit_for_bit(damping, natural_frequency, dt):
    # ipmj discretises the reference model without importing scipy.signal (its import costs
    # half a second per worker); it must stay cont2discrete's result to the last bit.
    from scipy.signal import cont2discrete

    from ipmj.controllers.mrac import ReferenceModel, zero_order_hold

    ss = ReferenceModel(damping=damping, natural_frequency=natural_frequency).state_space()
    ad, bd, _, _, _ = cont2discrete(ss, dt, method="zoh")
    ad2, bd2 = zero_order_hold(ss[0], ss[1], dt)
    assert np.array_equal(ad, ad2) and np.array_equal(bd, bd2)
    # The discretised model a controller holds is that result too, remembered or not, and its
    # own copy (one controller's arrays are never another's).
    first, again = (ReferenceModel(damping=damping, natural_frequency=natural_frequency).discretise(dt)
                    for _ in range(2))
    assert np.array_equal(first.Ad, ad) and np.array_equal(first.Bd, bd) and np.array_equal(again.Ad, ad)
    first.Ad[0, 0] = 7.0
    assert np.array_equal(again.Ad, ad) and np.array_equal(
        ReferenceModel(damping=damping, natural_frequency=natural_frequency).discretise(dt).Ad, ad)

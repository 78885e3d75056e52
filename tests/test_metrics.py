"""Tests for ipmj.indices.metrics: agreement with control.step_info, closed forms, validation."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.optimize import brentq

from ipmj.indices import metrics as m

DT = 1e-3  # s; sampling period of all step responses
TIME_TOL = DT * (1 + 1e-9)  # "within one sample period"


def _second(zeta: float, wn: float, k: float = 1.0, zero: float | None = None):
    """k*wn^2 (s/zero + 1) / (s^2 + 2 zeta wn s + wn^2); zero < 0 is non-minimum phase."""
    num = [k * wn**2] if zero is None else [k * wn**2 / zero, k * wn**2]
    return control.tf(num, [1.0, 2 * zeta * wn, wn**2])


# (label, system, record length in s): long enough to settle within the 2 % band.
SYSTEMS = [
    ("first tau=0.5", control.tf([1.0], [0.5, 1.0]), 5.0),
    ("first tau=2 K=3.5", control.tf([3.5], [2.0, 1.0]), 20.0),
    ("first tau=0.1 K=-2", control.tf([-2.0], [0.1, 1.0]), 1.5),
    ("first tau=1 K=0.01", control.tf([0.01], [1.0, 1.0]), 8.0),
    *[
        (f"second zeta={z}", _second(z, 5.0), 12.0 if z >= 0.2 else 18.0)
        for z in (0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0, 1.2, 1.5)
    ],
    ("second zeta=0.4 K=-3", _second(0.4, 3.0, k=-3.0), 10.0),
    ("second zeta=0.6 K=250", _second(0.6, 10.0, k=250.0), 3.0),
    ("second zeta=0.15 K=-0.2", _second(0.15, 8.0, k=-0.2), 10.0),
    ("lhp zero zeta=0.5", _second(0.5, 4.0, zero=2.0), 8.0),
    ("lhp zero zeta=1.2 K=-1.5", _second(1.2, 4.0, k=-1.5, zero=1.0), 10.0),
    ("rhp zero zeta=0.7", _second(0.7, 2.0, zero=-1.5), 12.0),
    ("rhp zero zeta=0.3 K=2", _second(0.3, 3.0, k=2.0, zero=-4.0), 12.0),
    ("third order", control.tf([6.0], [1.0, 6.0, 11.0, 6.0]), 12.0),
    # (s + 2)(s^2 + 0.6 s + 4): lightly damped pair (zeta = 0.15) plus a real pole.
    ("third order lightly damped", control.tf([8.0], [1.0, 2.6, 5.2, 8.0]), 25.0),
]


def _response(sys, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, t_end + DT / 2, DT)
    resp = control.step_response(sys, t)
    return np.asarray(resp.time), np.asarray(resp.outputs)


def test_enough_varied_systems():
    assert len(SYSTEMS) >= 20


@pytest.mark.parametrize("label,sys,t_end", SYSTEMS, ids=[s[0] for s in SYSTEMS])
def test_step_indices_match_python_control(label, sys, t_end):
    t, y = _response(sys, t_end)
    yf = float(control.dcgain(sys))
    ref = control.step_info(y, t, yfinal=yf)
    assert y[0] == 0.0  # step_info measures from 0; ours from y[0]: equal here

    assert abs(m.settling_time(t, y, final_value=yf) - ref["SettlingTime"]) <= TIME_TOL
    assert abs(m.rise_time(t, y, final_value=yf) - ref["RiseTime"]) <= TIME_TOL
    assert abs(m.peak_time(t, y) - ref["PeakTime"]) <= TIME_TOL
    # Same formulas up to rounding; abs 1e-9 % for responses whose overshoot is ~0.
    assert m.overshoot(t, y, final_value=yf) == pytest.approx(ref["Overshoot"], rel=1e-9, abs=1e-9)
    assert m.peak(y) == pytest.approx(ref["Peak"], rel=1e-12)
    assert ref["SteadyStateValue"] == yf
    # The record is long enough that the last 5 % sits inside the band around dcgain.
    assert abs(m.steady_state_error(t, y, yf)) <= 0.02 * abs(yf)

    info = m.step_info(t, y, reference=yf, final_value=yf)
    assert info.settling_time == m.settling_time(t, y, final_value=yf)
    assert info.overshoot_pct == m.overshoot(t, y, final_value=yf)
    assert info.iae == m.iae(t, y, yf)


@pytest.mark.parametrize("label,sys,t_end", SYSTEMS[::4], ids=[s[0] for s in SYSTEMS[::4]])
def test_default_final_value_is_last_sample_like_step_info(label, sys, t_end):
    t, y = _response(sys, t_end)
    ref = control.step_info(y, t)  # time-series data: yfinal = y[-1]
    assert abs(m.settling_time(t, y) - ref["SettlingTime"]) <= TIME_TOL
    assert abs(m.rise_time(t, y) - ref["RiseTime"]) <= TIME_TOL
    assert m.overshoot(t, y) == pytest.approx(ref["Overshoot"], rel=1e-9, abs=1e-9)


def test_biproper_system_with_initial_value_zero_matches_step_info():
    # (s + 2)/(s + 1) jumps to 1 at t=0; step_info's band is relative to the final value.
    sys = control.tf([1.0, 2.0], [1.0, 1.0])
    t, y = _response(sys, 8.0)
    ref = control.step_info(y, t, yfinal=2.0)
    got = m.settling_time(t, y, final_value=2.0, initial_value=0.0)
    assert abs(got - ref["SettlingTime"]) <= TIME_TOL
    assert abs(m.rise_time(t, y, final_value=2.0, initial_value=0.0) - ref["RiseTime"]) <= TIME_TOL


def test_step_from_nonzero_initial_value_uses_step_size():
    t = np.linspace(0.0, 10.0, 10001)
    y = 5.0 + 2.0 * (1.0 - np.exp(-t))  # step from 5 to 7
    # |y - 7| = 2 e^{-t} >= 0.02 * 2  <=>  t <= ln 50
    ts = m.settling_time(t, y, final_value=7.0)
    assert abs(ts - math.log(50.0)) <= 1e-3 + 1e-12
    assert abs(m.rise_time(t, y, final_value=7.0) - math.log(9.0)) <= 1e-3 + 1e-12
    assert m.overshoot(t, y, final_value=7.0) == 0.0


def test_reference_start_shifts_time_origin():
    t = np.linspace(0.0, 10.0, 10001)
    y = np.where(t < 2.0, 0.0, 1.0 - np.exp(-(t - 2.0)))
    ts = m.settling_time(t, y, final_value=1.0, reference_start=2.0)
    assert abs(ts - math.log(50.0)) <= 1e-3 + 1e-12
    info = m.step_info(t, y, reference=1.0, final_value=1.0, reference_start=2.0)
    assert info.settling_time == ts
    assert info.itae == pytest.approx(1.0 - 9.0 * math.exp(-8.0), rel=1e-5)


def test_not_settled_returns_inf_and_settled_from_start_returns_zero():
    t = np.linspace(0.0, 1.0, 101)
    assert m.settling_time(t, t, final_value=2.0) == math.inf
    assert m.rise_time(t, t, final_value=2.0, initial_value=0.0) == math.inf
    assert m.settling_time(t, np.ones_like(t), final_value=1.0, initial_value=0.0) == 0.0


def test_overshoot_of_negative_step():
    t = np.linspace(0.0, 1.0, 5)
    y = np.array([0.0, -1.5, -0.8, -1.1, -1.0])
    assert m.overshoot(t, y) == pytest.approx(50.0)
    assert m.peak(y) == 1.5 and m.peak_time(t, y) == 0.25


# ---------------------------------------------------------------- regulation

@pytest.mark.parametrize("zeta", [0.05, 0.1, 0.2, 0.35, 0.5, 0.7])
@pytest.mark.parametrize("amp", [0.3, -0.05])
def test_regulation_indices_on_damped_sine(zeta, amp):
    wn, dt = 4.0, 1e-3
    wd = wn * math.sqrt(1 - zeta**2)
    sigma = zeta * wn
    t_end = math.log(1e4) / sigma  # envelope falls to 1e-4: well inside the 2 % band
    t = np.arange(0.0, t_end, dt)

    def f(s):
        return amp * np.exp(-sigma * s) * np.sin(wd * s)

    y = f(t)
    band = 0.02

    # Overshoot: successive opposite peaks are in the ratio e^{-zeta pi / sqrt(1 - zeta^2)}.
    expected_ratio = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.regulation_overshoot(t, y) / 100.0 == pytest.approx(expected_ratio, abs=1e-3)
    assert m.regulation_overshoot(t, y) / 100.0 == pytest.approx(expected_ratio, rel=1e-5)

    # Peak: first extremum at wd t1 = atan(wd / sigma), where |y| = |A| sqrt(1-zeta^2) e^{-sigma t1}.
    t1 = math.atan2(wd, sigma) / wd
    y_peak = abs(amp) * math.sqrt(1 - zeta**2) * math.exp(-sigma * t1)
    info = m.regulation_info(t, y, band=band)
    assert info.peak == pytest.approx(y_peak, rel=1e-5)  # sampling error ~(wn dt)^2 / 8
    assert abs(info.peak_time - t1) <= dt

    # Settling: the continuous last crossing of |y| = band * peak, found by root finding on
    # the closed form inside the last half period where the extrema curve is above it.
    thr = band * y_peak
    # Extrema of |y| lie on |A| sqrt(1 - zeta^2) e^{-sigma t}; it meets thr at t_env. The last
    # crossing follows the last extremum above thr (within half a period before t_env) and
    # precedes the next zero (within half a period after that extremum).
    t_env = math.log(abs(amp) * math.sqrt(1 - zeta**2) / thr) / sigma
    half = math.pi / wd
    ts = m.regulation_settling_time(t, y, band=band)
    assert t_env - half - dt <= ts <= t_env + half + dt
    # Last extremum at or before t_env, then |y| falls through thr before the next zero.
    n_last = math.floor((t_env - t1) / half + 1e-12)
    t_ext = t1 + n_last * half
    t_zero = (n_last + 1) * half
    t_star = brentq(lambda s: abs(f(s)) - thr, t_ext, t_zero, xtol=1e-12)
    assert abs(ts - t_star) <= dt
    assert info.settling_time == ts

    # Integrals against closed forms over the record: ISE = A^2 ∫ e^{-2 sigma t} sin^2(wd t) dt.
    a = 2 * sigma
    T = t[-1]
    ise_exact = amp**2 * (
        (1 - math.exp(-a * T)) / (2 * a)
        - (a + math.exp(-a * T) * (2 * wd * math.sin(2 * wd * T) - a * math.cos(2 * wd * T)))
        / (2 * (a**2 + 4 * wd**2))
    )
    assert info.ise == pytest.approx(ise_exact, rel=1e-5)


def test_regulation_overshoot_definition_on_samples():
    t = np.arange(6.0)
    y = np.array([0.0, -2.0, 0.5, 1.0, -0.3, 0.1])  # largest excursion -2, opposite swing +1
    assert m.regulation_overshoot(t, y) == pytest.approx(50.0)
    # Threshold 0.2 * 2 = 0.4: last sample with |y| >= 0.4 is index 3 -> t[4].
    assert m.regulation_settling_time(t, y, band=0.2) == 4.0
    assert m.regulation_settling_time(t, y, band=0.2, disturbance_start=0.5) == 3.5


def test_regulation_of_zero_and_unsettled_signals():
    t = np.linspace(0.0, 1.0, 11)
    assert m.regulation_settling_time(t, np.zeros(11)) == 0.0
    assert m.regulation_overshoot(t, np.zeros(11)) == 0.0
    assert m.regulation_settling_time(t, t) == math.inf
    assert m.regulation_overshoot(t, t) == 0.0  # never crosses to the other side


# ----------------------------------------------------------------- integrals

def test_integral_indices_of_decaying_exponential():
    T = 8.0
    t = np.linspace(0.0, T, 80001)
    e = np.exp(-t)
    y = 1.0 - e  # reference 1, error e^{-t}
    assert m.iae(t, y, 1.0) == pytest.approx(1 - math.exp(-T), rel=1e-7)
    assert m.ise(t, y, 1.0) == pytest.approx((1 - math.exp(-2 * T)) / 2, rel=1e-7)
    assert m.itae(t, y, 1.0) == pytest.approx(1 - (1 + T) * math.exp(-T), rel=1e-7)
    # Reference as an array and error sign do not matter for the absolute/squared indices.
    assert m.iae(t, -e, np.zeros_like(t)) == pytest.approx(m.iae(t, y, 1.0), rel=1e-12)


def test_trapezoid_is_exact_for_piecewise_linear_and_effort():
    t = np.array([0.0, 1.0, 3.0])
    u = np.array([0.0, 2.0, -2.0])
    # |u| is not linear on [1, 3] (crosses 0 at t=2): trapezoid gives 1 + 2*(2+2)/2 = 5.
    assert m.iae(t, u, 0.0) == pytest.approx(5.0)
    assert m.control_effort(t, u) == pytest.approx(0.5 * 4 + 2 * (4 + 4) / 2)
    assert m.peak_force(u) == 2.0
    ts = np.linspace(0.0, 2.0, 20001)
    assert m.control_effort(ts, 3.0 * np.sin(np.pi * ts)) == pytest.approx(9.0, rel=1e-7)


def test_steady_state_error_window():
    t = np.linspace(0.0, 10.0, 1001)  # dt = 0.01
    y = np.where(t >= 9.5, 0.9, 0.0)
    assert m.steady_state_error(t, y, 1.0) == pytest.approx(0.1)  # last 5 %: t >= 9.5
    assert m.steady_state_error(t, y, 1.0, window_s=1.0) == pytest.approx(1.0 - 0.9 * 51 / 101)
    r = np.full_like(t, 2.0)
    assert m.steady_state_error(t, y, r, window=0.05) == pytest.approx(1.1)


def test_dataclasses_are_frozen_and_serialisable():
    t = np.linspace(0.0, 5.0, 501)
    y = 1.0 - np.exp(-2 * t)
    info = m.step_info(t, y, reference=1.0)
    d = info.as_dict()
    assert list(d) == [
        "settling_time", "overshoot_pct", "steady_state_error", "rise_time",
        "peak", "peak_time", "iae", "ise", "itae",
    ]
    with pytest.raises(Exception):
        info.peak = 0.0  # type: ignore[misc]
    reg = m.regulation_info(t, np.exp(-t) * np.sin(3 * t))
    assert list(reg.as_dict()) == [
        "settling_time", "overshoot_pct", "peak", "peak_time", "iae", "ise", "itae",
    ]


# ---------------------------------------------------------------- validation

def test_validation_messages():
    t = np.linspace(0.0, 1.0, 100)
    y = np.zeros(100)
    with pytest.raises(ValueError, match=r"t and y must have the same length, got 100 and 99"):
        m.iae(t, y[:99], 0.0)
    with pytest.raises(ValueError, match=r"t must not be empty"):
        m.settling_time([], [])
    with pytest.raises(ValueError, match=r"y must not be empty"):
        m.peak([])
    with pytest.raises(ValueError, match=r"t and u must have the same length, got 100 and 3"):
        m.control_effort(t, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"y must be 1-D, got shape \(2, 50\)"):
        m.ise(t, y.reshape(2, 50), 0.0)
    with pytest.raises(ValueError, match=r"y must contain only finite values, found 1"):
        m.ise(t, np.r_[y[:-1], np.nan], 0.0)
    with pytest.raises(ValueError, match=r"t must be strictly increasing, but t\[1\]"):
        m.iae(np.r_[0.0, 0.5, 0.5, t[3:]], y, 0.0)
    with pytest.raises(ValueError, match=r"band must be in the open interval \(0, 1\), got 1.5"):
        m.regulation_settling_time(t, t, band=1.5)
    with pytest.raises(ValueError, match=r"band must be in the open interval \(0, 1\), got 0"):
        m.settling_time(t, t, band=0)
    with pytest.raises(ValueError, match=r"reference must be a scalar or have the same length"):
        m.steady_state_error(t, y, np.ones(5))
    with pytest.raises(ValueError, match=r"step size final_value - initial_value is zero"):
        m.settling_time(t, y)
    with pytest.raises(ValueError, match=r"reference_start must not be after the last sample"):
        m.settling_time(t, t, reference_start=2.0)
    with pytest.raises(ValueError, match=r"window must be in \(0, 1\]"):
        m.steady_state_error(t, y, 0.0, window=0.0)


# MATLAB's documented stepinfo examples (Control System Toolbox), the published numbers:
# - sys = tf([1 5 5],[1 1.65 5 6.5 2]): https://www.mathworks.com/help/control/ref/stepinfo.html
#   (R2021a and earlier); the same numbers are python-control's fixture "siso_tf_step_matlab"
#   (python-control/python-control, control/tests/timeresp_test.py).
# - H = tf([8 18 32],[1 6 14 24]), and its 0.5 % settling time 4.8896 s:
#   https://www.mathworks.com/help/control/ug/obtain-system-characteristics.html
# For a model MATLAB uses yinit = 0 and yfinal = the DC gain, the band 2 % of the step (its
# definition, 2 % of the peak error, is the same here: the largest error is |yfinal| at t = 0,
# asserted below) and RiseTimeLimits [0.1 0.9]; ipmj.indices.metrics matches with final_value = DC
# gain (its default is the last sample), initial_value = 0, band 0.02 and limits (0.1, 0.9).
MATLAB_STEPINFO = [
    ("tf([1 5 5],[1 1.65 5 6.5 2])", [1.0, 5.0, 5.0], [1.0, 1.65, 5.0, 6.5, 2.0], 30.0,
     {"RiseTime": 3.8456, "SettlingTime": 27.9762, "Overshoot": 7.4915, "Peak": 2.6873, "PeakTime": 8.0530,
      "SteadyStateValue": 2.5}),
    ("tf([8 18 32],[1 6 14 24])", [8.0, 18.0, 32.0], [1.0, 6.0, 14.0, 24.0], 6.0,
     {"RiseTime": 0.2087, "SettlingTime": 3.4972, "SettlingTime0.5%": 4.8896, "Overshoot": 26.5302,
      "Peak": 1.6871, "PeakTime": 0.5987, "SteadyStateValue": 32.0 / 24.0}),
]
HALF_DIGIT = 5e-5  # half a unit of the published fourth decimal


def _exact_step(num, den, t):
    """The step response in closed form: the partial fractions of H(s)/s (distinct poles)."""
    from scipy.signal import residue

    r, p, _ = residue(num, np.polymul(den, [1.0, 0.0]))
    return np.sum([(ri * np.exp(pi * t)).real for ri, pi in zip(r, p)], axis=0)


@pytest.mark.parametrize("label,num,den,t_end,published", MATLAB_STEPINFO, ids=[e[0] for e in MATLAB_STEPINFO])
def test_step_indices_match_matlabs_documented_stepinfo_examples(label, num, den, t_end, published):
    sys = control.tf(num, den)
    yf = float(control.dcgain(sys))
    assert yf == pytest.approx(published["SteadyStateValue"], abs=HALF_DIGIT)
    ends = dict(final_value=yf, initial_value=0.0)

    # 1. python-control's fixture test: on python-control's own time grid for the model,
    #    times within one sample period, overshoot and peak within 0.5 % (its tolerances).
    resp = control.step_response(sys)
    t, y = np.asarray(resp.time), np.asarray(resp.outputs)
    dt = t[1] - t[0]
    assert np.max(np.abs(y - _exact_step(num, den, t))) < 1e-9 * yf  # the closed form is the response
    assert abs(m.rise_time(t, y, **ends) - published["RiseTime"]) <= dt
    assert abs(m.settling_time(t, y, **ends) - published["SettlingTime"]) <= dt
    assert abs(m.peak_time(t, y) - published["PeakTime"]) <= dt
    assert m.overshoot(t, y, **ends) == pytest.approx(published["Overshoot"], rel=5e-3)
    assert m.peak(y) == pytest.approx(published["Peak"], rel=5e-3)

    # 2. On the exact response sampled every 20 us (past the settling time: the final value is given). MATLAB's numbers come from its own
    #    simulation grid: its Peak is the response at its PeakTime (a grid point), to the
    #    published digits, and so at most the true peak; its interpolated rise and settling
    #    times are within 0.1 % of the exact ones.
    t = np.arange(0.0, t_end, 2e-5)
    y = _exact_step(num, den, t)
    assert np.max(np.abs(y - yf)) == pytest.approx(abs(yf), rel=1e-12)  # largest error at t = 0
    assert abs(_exact_step(num, den, np.array([published["PeakTime"]]))[0] - published["Peak"]) <= HALF_DIGIT
    assert m.rise_time(t, y, **ends) == pytest.approx(published["RiseTime"], rel=1e-3)
    assert m.settling_time(t, y, **ends) == pytest.approx(published["SettlingTime"], rel=1e-3)
    if "SettlingTime0.5%" in published:
        assert m.settling_time(t, y, band=0.005, **ends) == pytest.approx(published["SettlingTime0.5%"], rel=1e-3)
    peak = m.peak(y)
    assert published["Peak"] - HALF_DIGIT <= peak <= published["Peak"] * (1 + 1e-3)
    # Overshoot is the peak over the final value, in percent of the step, for both.
    assert published["Overshoot"] == pytest.approx(100 * (published["Peak"] - yf) / yf, abs=100 * HALF_DIGIT / yf)
    assert m.overshoot(t, y, **ends) == pytest.approx(100 * (peak - yf) / yf, rel=1e-12)
    assert m.overshoot(t, y, **ends) >= published["Overshoot"] - 100 * HALF_DIGIT / yf

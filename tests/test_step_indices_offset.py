"""Step indices of steps that do not start at zero, against closed-form second-order responses.

The underdamped response from ``y0`` to ``yf`` is
``y(t) = y0 + (yf - y0) (1 - e^{-zeta wn t} (cos wd t + zeta / sqrt(1 - zeta^2) sin wd t))``;
its first peak is at ``t_p = pi / wd`` and its percent overshoot, relative to the step size
``|yf - y0|``, is ``100 exp(-zeta pi / sqrt(1 - zeta^2))`` whatever ``y0`` and the sign of the
step. The sampling period is ``t_p / 400``, so the peak is a sample and the sampled overshoot
equals the closed form to rounding.
"""

import math

import numpy as np
import pytest

from ipmj.indices import metrics as m
from ipmj.indices.evaluation import evaluate
from ipmj.problem.tasks import Step, Task
from ipmj.loop.simulation import Run

WN = 4.0  # rad/s

# (initial, final): a shifted positive step, a negative step from a positive value, a step
# between negative values, and a step ending at zero (relative-to-final would divide by 0).
STEPS = [(5.0, 7.0), (2.0, -1.0), (-3.0, -4.5), (0.4, 0.0), (-0.25, 1.0)]


def second_order(t, y0, yf, zeta, wn=WN):
    wd = wn * math.sqrt(1 - zeta**2)
    s = zeta * wn * t
    return y0 + (yf - y0) * (1 - np.exp(-s) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))


def grid(zeta, settle_to=1e-13, wn=WN):
    """Sample times: t_p is sample 400; long enough that the envelope falls below settle_to."""
    t_p = math.pi / (wn * math.sqrt(1 - zeta**2))
    dt = t_p / 400
    n = int(math.ceil(math.log(1 / settle_to) / (zeta * wn) / dt)) + 1
    return np.arange(n) * dt


def percent(zeta):
    return 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7])
@pytest.mark.parametrize("y0, yf", STEPS)
def test_overshoot_of_shifted_and_negative_steps(y0, yf, zeta):
    t = grid(zeta)
    y = second_order(t, y0, yf, zeta)
    expected = percent(zeta)
    assert m.overshoot(t, y, final_value=yf, initial_value=y0) == pytest.approx(expected, rel=1e-9)
    # The initial value defaults to the first sample, which is y0 here.
    assert m.overshoot(t, y, final_value=yf) == pytest.approx(expected, rel=1e-9)
    info = m.step_info(t, y, reference=yf, final_value=yf, initial_value=y0)
    assert info.overshoot_pct == pytest.approx(expected, rel=1e-9)
    # Peak time is that of the closed form (a sample by construction).
    t_p = math.pi / (WN * math.sqrt(1 - zeta**2))
    if abs(yf) > abs(y0):  # the peak of |y| is the first overshoot only when moving away from 0
        assert info.peak_time == pytest.approx(t_p, rel=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.6])
@pytest.mark.parametrize("y0, yf", STEPS)
def test_overshoot_and_settling_of_a_delayed_step(y0, yf, zeta):
    # The same response, starting at t0 = 1.5 s after a flat stretch at y0.
    t = grid(zeta)
    dt = t[1]
    lead = np.arange(int(round(1.5 / dt))) * dt
    t0 = len(lead) * dt
    tt = np.r_[lead, t0 + t]
    yy = np.r_[np.full(len(lead), y0), second_order(t, y0, yf, zeta)]
    got = m.overshoot(tt, yy, final_value=yf, initial_value=y0, reference_start=t0)
    assert got == pytest.approx(percent(zeta), rel=1e-9)
    ts_delayed = m.settling_time(tt, yy, final_value=yf, initial_value=y0, reference_start=t0)
    ts = m.settling_time(t, second_order(t, y0, yf, zeta), final_value=yf, initial_value=y0)
    assert ts_delayed == pytest.approx(ts, abs=1e-9)


@pytest.mark.parametrize("zeta", [0.15, 0.45])
@pytest.mark.parametrize("y0, yf", [(5.0, 7.0), (2.0, -1.0), (-3.0, -4.5)])
def test_evaluate_reports_the_overshoot_of_a_step_with_an_initial_value(y0, yf, zeta):
    # A hand-made run whose cart position makes that response to Step(yf, start, initial=y0).
    t = grid(zeta)
    dt = t[1]
    start = 400 * dt  # one peak time of flat record first
    tt = np.arange(len(t) + 400) * dt
    x = np.where(tt < start, y0, second_order(np.maximum(tt - start, 0.0), y0, yf, zeta))
    ref = Step(yf, start=start, initial=y0)
    n = len(tt)
    state = np.zeros((n, 4))
    state[:, 2] = x
    run = Run(time=tt, state=state, reference=ref.sample(tt), force_commanded=np.zeros(n),
              force_applied=np.zeros(n), disturbance=np.zeros(n), internals=np.zeros((n, 0)),
              internal_names=(), status="completed", reason="", end_time=float(tt[-1] + dt),
              final_state=state[-1].copy())
    task = Task("shifted", "position", ref, float(tt[-1]), math.pi / 2, math.inf, "test")
    idx = evaluate(run, task, "cart position")["indices"]
    assert idx["final_value"] == pytest.approx(yf, abs=1e-12)
    assert idx["overshoot_pct"] == pytest.approx(percent(zeta), rel=1e-9)
    assert idx["steady_state_error"] == pytest.approx(0.0, abs=1e-12)
    assert idx["settling_time"] is not None and 0 < idx["settling_time"] < 4.0 / (zeta * WN) + 1.0


def test_sample_on_the_band_edge_is_outside():
    # |y - final| >= band * |step| is outside (step_info's convention): 1.25 is on the edge.
    t = np.arange(6.0)
    y = np.array([0.0, 0.5, 1.25, 1.0, 1.0, 1.0])
    assert m.settling_time(t, y, final_value=1.0, initial_value=0.0, band=0.25) == 3.0
    y[2] = 1.125  # strictly inside
    assert m.settling_time(t, y, final_value=1.0, initial_value=0.0, band=0.25) == 2.0
    # Regulation: |y| >= band * max|y| is outside.
    r = np.array([0.0, -2.0, 0.5, 0.25, 0.0, 0.0])
    assert m.regulation_settling_time(t, r, band=0.125) == 4.0


def test_regulation_overshoot_counts_only_swings_after_the_largest_excursion():
    t = np.arange(6.0)
    y = np.array([0.0, 1.0, -3.0, 0.6, -0.3, 0.0])  # a +1 before the peak -3, +0.6 after
    assert m.regulation_overshoot(t, y) == pytest.approx(20.0, rel=1e-12)


def test_peak_time_is_measured_from_the_reference_start():
    t = np.arange(10.0)
    y = np.array([0.0, 9.0, 0.0, 0.0, 1.0, 2.0, 4.0, 3.0, 2.0, 2.0])  # 9 before the start is ignored
    assert m.peak_time(t, y, reference_start=3.0) == 3.0  # peak at t = 6
    assert m.peak_time(t, y, reference_start=2.5) == 3.5
    assert m.peak_time(t, y) == 1.0

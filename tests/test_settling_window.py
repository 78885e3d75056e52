"""``ipmj.indices.evaluation``'s final-window rule: a response still moving in the last 5 % has not settled.

The final value is the mean over the last ``FINAL_WINDOW`` of the record, and a response that
enters the band only inside that window reports ``settling_time`` None; one that enters just
before it reports the number. Hand-made runs on a time grid of 1/128 s, so that every time,
the window edge included, is exact in binary.
"""

import math

import numpy as np
import pytest

from ipmj.indices import metrics
from ipmj.indices.evaluation import FINAL_WINDOW, evaluate
from ipmj.problem.tasks import Step, Task
from ipmj.loop.simulation import Run

DT = 1.0 / 128  # s
T_END = 10.0  # s, last sample
TIME = np.arange(int(T_END / DT) + 1) * DT
WINDOW_START = T_END - FINAL_WINDOW * T_END  # 9.5 s
START = 2.0  # s, time of the reference step


def run_with(column: int, values: np.ndarray) -> Run:
    n = len(TIME)
    state = np.zeros((n, 4))
    state[:, column] = values
    return Run(time=TIME.copy(), state=state, reference=Step(1.0, start=START).sample(TIME),
               force_commanded=np.zeros(n), force_applied=np.zeros(n), disturbance=np.zeros(n),
               internals=np.zeros((n, 0)), internal_names=(), status="completed", reason="",
               end_time=T_END + DT, final_state=state[-1].copy())


TASK = Task("window", "position", Step(1.0, start=START), T_END, math.pi / 2, math.inf, "test")


def step_response(entry: float) -> np.ndarray:
    """0 up to the step, 1.05 (outside the 2 % band) after it, exactly 1 from ``entry``."""
    return np.where(TIME <= START, 0.0, np.where(TIME < entry, 1.05, 1.0))


def test_window_edge_is_where_the_module_says():
    assert FINAL_WINDOW == 0.05 and WINDOW_START == 9.5 and TIME[-1] == T_END


def test_entering_the_band_inside_the_final_window_is_not_settled():
    entry = WINDOW_START + 13 * DT  # 9.6015625 s, a sample inside the window
    y = step_response(entry)
    idx = evaluate(run_with(2, y), TASK, "cart position")["indices"]
    # The final value is the window mean (not the last sample), 1 < final < 1.05 ...
    window = y[TIME >= WINDOW_START]
    assert idx["final_value"] == float(window.mean())
    assert 1.0 < idx["final_value"] < 1.05
    # ... with the samples at 1.0 inside its band and those at 1.05 outside, so the plain
    # settling time would be entry - START; the rule makes it "not settled".
    band = 0.02 * idx["final_value"]
    assert abs(1.0 - idx["final_value"]) < band < abs(1.05 - idx["final_value"])
    plain = metrics.step_info(TIME, y, reference=1.0, final_value=idx["final_value"], reference_start=START)
    assert plain.settling_time == entry - START
    assert idx["settling_time"] is None


def test_entering_the_band_just_before_the_final_window_is_settled():
    entry = WINDOW_START - DT  # the last sample before the window
    idx = evaluate(run_with(2, step_response(entry)), TASK, "cart position")["indices"]
    assert idx["final_value"] == 1.0
    assert idx["settling_time"] == entry - START  # measured from the step
    assert idx["steady_state_error"] == 0.0


def test_entering_exactly_at_the_window_edge_is_settled():
    idx = evaluate(run_with(2, step_response(WINDOW_START)), TASK, "cart position")["indices"]
    assert idx["settling_time"] == WINDOW_START - START


@pytest.mark.parametrize("entry, settled", [(9.75, False), (WINDOW_START - DT, True)])
def test_regulated_angle_follows_the_same_rule(entry, settled):
    # Kicked to 0.1 rad, then 0.01 rad (outside 2 % of the largest excursion) until entry, then 0.
    theta = np.where(TIME < 1.0, 0.0, np.where(TIME < 2.0, 0.1, np.where(TIME < entry, 0.01, 0.0)))
    idx = evaluate(run_with(0, theta), TASK, "pendulum angle")["indices"]
    assert metrics.regulation_info(TIME, theta).settling_time == entry  # before the rule
    if settled:
        assert idx["settling_time"] == entry  # measured from t[0] = 0
    else:
        assert idx["settling_time"] is None


def test_unfinished_run_has_no_indices():
    run = run_with(2, step_response(5.0))
    run.status, run.reason = "fell", "pendulum angle 2 rad beyond the limit"
    out = evaluate(run, TASK, "cart position")
    assert out["indices"] is None and out["status"] == "fell" and out["reason"] == run.reason

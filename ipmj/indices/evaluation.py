"""The paper's indices of a run: what each table measures, computed from a ``Run``.

Step indices (settling time, overshoot, steady-state error...) follow MATLAB's and
python-control's ``step_info`` conventions (2% band relative to the step around the final
value), with one change for finite records: the final value is the mean over the last
``FINAL_WINDOW`` (5%) of the record rather than the last sample, and a response counts as
settled only if it stays in the band over that whole window. (With the last sample as the
final value every record "settles" by its end, a growing oscillation included.) The pendulum
angle, regulated to zero, uses the regulation indices of ``ipmj.indices.metrics`` (band relative to
the largest excursion), with the same rule; under a random disturbance its band is the larger
of that and five times the RMS of the last 20% of the record (``ipmj.indices.settling``), so that the
noise cannot keep a settled angle out of it; a step under a random disturbance likewise gets
the larger of 2% of the step and five times the RMS of the last 20% about the final value
(``settling.noisy_step_band``). A run that did not complete has no indices: its
status and reason stand in their place.

The swing-up (``ipmj.problem.tasks.SWINGUP``) is judged on its own measure, ``swing-up``: the
swing-up time (``ipmj.indices.metrics.swingup_time``: the pendulum in the task's upright band and the
cart in its band about 0, both to the end of the record; under a random disturbance each band
is the larger of the task's and five times the signal's fluctuation over the last 20% of the
record, its RMS about its own mean there (``settling.fluctuation_level``: an offset is not
noise, and a cart held off centre is not swung up), and a fluctuation of half the swing or
half the track is the motion itself, not a swing-up),
reported as ``settling_time`` too (the name the tables and sweeps read), with the same rule
that a swing-up first reached inside the final window is not one; beside it the peak cart
travel (m), the peak force (N), the control effort and the energy error
(``swingup_energy_error``: the pendulum's energy less the upright one, J, over time) as its
integral of magnitude (J s) and its mean over the final window (J).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ipmj.indices import metrics

from ipmj.indices import settling
from ipmj.problem.tasks import Task, task as get_task
from ipmj.loop.simulation import Run

__all__ = ["evaluate", "measures_for", "swingup_energy_error", "MEASURES", "TASK_MEASURES", "FINAL_WINDOW"]

#: Fraction of the record at its end that defines the final value and must lie in the band.
FINAL_WINDOW = 0.05

#: What a table can measure: the signal of the run and whether it is a step or a regulation.
MEASURES = {
    "cart position": ("x", "step"),
    "cart velocity": ("x_dot", "step"),
    "pendulum angle": ("theta", "regulation"),
    "swing-up": ("theta", "swingup"),
}

#: The signals each task is judged on (keys of ``MEASURES``); the first is its tracked output.
TASK_MEASURES = {
    "position": ("cart position",),
    "velocity": ("cart velocity",),
    "balance": ("cart position", "pendulum angle"),
    "swingup": ("swing-up",),
}


def measures_for(task_name: str) -> tuple[str, ...]:
    """The measures (keys of ``MEASURES``) a run of task ``task_name`` is judged on, the tracked
    output's first; ``ValueError`` naming the tasks for an unknown one."""
    get_task(task_name)
    return TASK_MEASURES[task_name]


def _clean(d: dict[str, float]) -> dict[str, float | None]:
    # JSON has no inf/NaN: a response that never settles is reported as None ("not settled").
    return {k: (v if isinstance(v, (int, float)) and math.isfinite(v) else None) for k, v in d.items()}


def evaluate(run: Run, task: Task, measure: str, *, band: float | None = None) -> dict[str, Any]:
    """Indices of ``measure`` (a key of ``MEASURES``) in ``run`` for ``task``, judged in
    ``band`` (a fraction; None: the task's own, ``Task.band``).

    Returns ``{"status", "reason", "indices": {...} | None}``; indices also include the peak
    force and control effort. A step that never settles within the record has
    ``settling_time`` None.
    """
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {', '.join(MEASURES)}; got {measure!r}")
    out: dict[str, Any] = {"status": run.status, "reason": run.reason, "end_time": run.end_time, "indices": None}
    if run.status != "completed":
        return out
    signal, kind = MEASURES[measure]
    band = task.band if band is None else band
    if kind == "swingup":
        out["indices"] = _clean(_swingup_indices(run, task))
        return out
    y = run.signal(signal)
    t = run.time
    window_start = t[-1] - FINAL_WINDOW * (t[-1] - t[0])
    final = float(y[t >= window_start].mean())
    # Under a random disturbance a response settles into its own noise: a band the noise
    # cannot keep it out of (ipmj.indices.settling); a noise-free record keeps the 2% band.
    noisy = bool(np.any(run.disturbance[np.isfinite(run.disturbance)] != 0.0))
    if kind == "step":
        step_band = band
        if noisy:
            step = task.reference.final - task.reference.initial
            step_band = settling.noisy_step_band(t, y, step=step, final_value=final, band=band)
        start = int(np.searchsorted(t, task.reference.start, side="left"))
        if start < t.size and final == float(y[start]):
            # It never left where it started (a law that ignores the reference): no step, so
            # no settling time, overshoot or rise time; the indices that do not use the final
            # value (the errors to the reference, the peak) are step_info's with any other one.
            idx = metrics.step_info(t, y, reference=run.reference, final_value=final + 1.0,
                                    reference_start=task.reference.start, window=FINAL_WINDOW).as_dict()
            idx.update(settling_time=math.inf, overshoot_pct=math.nan, rise_time=math.nan)
        else:
            idx = metrics.step_info(t, y, reference=run.reference, band=band if math.isinf(step_band) else step_band,
                                    final_value=final, reference_start=task.reference.start,
                                    window=FINAL_WINDOW).as_dict()
        if math.isinf(step_band):
            idx["settling_time"] = math.inf  # the final window is not a noise floor
        idx["final_value"] = final
    else:
        idx = metrics.regulation_info(t, y, band=band, noisy=noisy).as_dict()
    settled_at = idx["settling_time"] + (task.reference.start if kind == "step" else t[0])
    if math.isfinite(settled_at) and settled_at > window_start:
        idx["settling_time"] = math.inf  # still moving in the final window: not settled
    idx["peak_force"] = metrics.peak_force(run.force_applied)
    idx["control_effort"] = metrics.control_effort(run.time, run.force_applied)
    out["indices"] = _clean(idx)
    return out


def _run_params(run: Run):
    """The parameters the run's plant had (its metadata's ``params``; Table I without them)."""
    from ipmj.plant.parameters import TABLE_I, CartPoleParams

    params = run.metadata.get("params") if isinstance(run.metadata, dict) else None
    return TABLE_I if params is None else CartPoleParams.from_mapping(params)


def swingup_energy_error(run: Run) -> np.ndarray:
    """(N,) the pendulum's energy less the upright one, J, at each tick of ``run`` (upright
    angle): ``ipmj.controllers.energy.pendulum_energy`` with the parameters the run's plant
    had, minus ``m g l``; negative below the top, 0 upright at rest."""
    from ipmj.controllers.energy import pendulum_energy

    p = _run_params(run)
    return pendulum_energy(run.state[:, 0], run.state[:, 1], p) - p.gravity_moment


def _swingup_indices(run: Run, task: Task) -> dict[str, float]:
    """The swing-up's indices of a completed run (module docstring)."""
    if task.bands is None:
        raise ValueError(f"the swing-up measure needs a task with bands (ipmj.problem.tasks.SWINGUP), got {task.name!r}")
    t, theta, x = run.time, run.state[:, 0], run.state[:, 2]
    reference = float(task.reference.amplitude)
    angle_band, cart_band = task.bands.angle, task.bands.cart
    floor = True  # whether the final window is a noise floor (always, without noise)
    if np.any(run.disturbance[np.isfinite(run.disturbance)] != 0.0):
        m = settling.NOISE_MULTIPLE
        angle_noise = m * settling.fluctuation_level(t, theta)
        cart_noise = m * settling.fluctuation_level(t, x)
        # A fluctuation of half the swing or half the track is the motion itself (a pendulum
        # still swinging, a cart still travelling), not noise: nothing has swung up.
        floor = angle_noise <= math.pi / 2 and cart_noise <= task.track_limit / 2
        angle_band, cart_band = max(angle_band, angle_noise), max(cart_band, cart_noise)
    swung = metrics.swingup_time(t, theta, x, angle_band=angle_band, cart_band=cart_band, reference=reference)
    if not floor:
        swung = math.inf
    window_start = t[-1] - FINAL_WINDOW * (t[-1] - t[0])
    if math.isfinite(swung) and t[0] + swung > window_start:
        swung = math.inf  # reached only in the final window: not shown to stay
    error = swingup_energy_error(run)
    return {"swingup_time": swung, "settling_time": swung, "peak_travel": float(np.max(np.abs(x))),
            "peak_force": metrics.peak_force(run.force_applied),
            "control_effort": metrics.control_effort(t, run.force_applied),
            "energy_error_iae": metrics.iae(t, error, 0.0),
            "energy_error_final": float(error[t >= window_start].mean()),
            "angle_band": angle_band, "cart_band": cart_band}

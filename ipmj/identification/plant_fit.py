"""The last step of identification: the fit refined on the MuJoCo plant itself.

The analytic model (``ipmj.identification.model``) has no closed form for MuJoCo's dry friction
(a soft friction-loss constraint: ``ipmj.plant.equations``), and a percent of bias in the masses comes
of it. So the simulation error is minimised once more through the plant ipmj simulates: the
recording's force played open loop on ``CartPolePlant`` models of the candidate parameters by
MuJoCo's ``rollout`` (the Jacobian's forward differences as one batch of models, on every
core), from the output-error estimate. For a real rig this fits the model every later run,
tune and reproduction runs on.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import scipy.optimize

from ipmj.identification.model import PARAMETERS
from ipmj.plant.parameters import TABLE_I

__all__ = ["refine_on_plant", "simulate_on_plant", "steps_per_sample", "STEP", "PLANT_TIMESTEP"]

#: Relative step of the Jacobian's forward differences.
STEP = 1e-5
#: The plant's physics step, s (models/cartpole.xml).
PLANT_TIMESTEP = 0.001


def steps_per_sample(period: float) -> tuple[int, float]:
    """How the plant is stepped over one recorded sample of ``period`` s, the force held:
    ``(steps, timestep)``, whole physics steps of the plant's own 1 ms where the period is a
    whole number of them (100 Hz: 10), else one step of the period itself (2 kHz: 0.5 ms)."""
    steps = int(round(period / PLANT_TIMESTEP))
    if steps >= 1 and abs(steps * PLANT_TIMESTEP - period) <= 1e-9 * period:
        return steps, PLANT_TIMESTEP
    return 1, float(period)


class _Rollouts:
    """``k + 1`` plants of one configuration, stepped at the recording's ``period`` (s), and
    MuJoCo data for each core."""

    def __init__(self, configuration: str, count: int, period: float = PLANT_TIMESTEP):
        import mujoco

        from ipmj.plant.mjcf import CartPolePlant

        self.steps, self.timestep = steps_per_sample(period)
        self.plants = [CartPolePlant(TABLE_I, configuration=configuration) for _ in range(count)]
        self.data = [mujoco.MjData(self.plants[0].model) for _ in range(max(1, min(count, os.cpu_count() or 1)))]
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS

    def run(self, values: list[np.ndarray], forces: np.ndarray, start: np.ndarray) -> np.ndarray:
        """(len(values), n, 2) the cart position and hinge angle after each of the n forces."""
        import mujoco
        from mujoco import rollout

        models = []
        for plant, v in zip(self.plants, values):
            plant.set_params(TABLE_I.replace(**dict(zip(PARAMETERS, (float(a) for a in v)))))
            plant.model.opt.timestep = self.timestep
            models.append(plant.model)
        m, d = models[0], self.plants[0].data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = [start[2], start[0]]
        d.qvel[:] = [start[3], start[1]]
        state0 = np.empty(mujoco.mj_stateSize(m, self.spec))
        mujoco.mj_getState(m, d, state0, self.spec)
        held = np.repeat(forces, self.steps)  # each recorded force held over its sample
        states, _ = rollout.rollout(models, self.data, state0[None], held[None, :, None])
        return states[:, self.steps - 1::self.steps, 1:3]


def refine_on_plant(rec, values: dict[str, float], delay: int, *, fixed: dict[str, float], end: int,
                    start: np.ndarray, hinge: np.ndarray) -> tuple[dict[str, float], np.ndarray, np.ndarray, Any]:
    """``values`` refined through the MuJoCo plant (module docstring). Returns the values, the
    final residuals, the Jacobian (in the scaled free parameters) and the free names' scales."""
    free = [n for n in PARAMETERS if n not in fixed]
    k = len(free)
    scale = np.array([max(abs(values[n]), 1e-3) for n in free])
    ro = _Rollouts(rec.configuration, k + 1, rec.period)
    n = end - delay
    forces = np.ascontiguousarray(rec.force[:end], dtype=float)
    sx, sq = float(np.std(rec.x[:end])), float(np.std(hinge[:end]))
    x_meas, q_meas = rec.x[delay:delay + n], hinge[delay:delay + n]

    def full(z: np.ndarray) -> np.ndarray:
        v = dict(values)
        v.update(fixed)
        v.update(zip(free, z * scale))
        return np.array([v[p] for p in PARAMETERS])

    def residuals_of(sim: np.ndarray) -> np.ndarray:
        # sim[j] is the state after force j: the measurement of sample j + 1 (+ the delay).
        xs = np.concatenate([[start[2]], sim[:n - 1, 0]])
        qs = np.concatenate([[start[0]], sim[:n - 1, 1]])
        return np.concatenate([(xs - x_meas) / sx, (qs - q_meas) / sq])

    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def both(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.asarray(z).tobytes()
        if key not in cache:
            h = STEP * np.maximum(np.abs(z), 1.0)
            points = [z] + [z + h[i] * np.eye(k)[i] for i in range(k)]
            sims = ro.run([full(p) for p in points], forces, start)
            r0 = residuals_of(sims[0])
            jac = np.column_stack([(residuals_of(sims[i + 1]) - r0) / h[i] for i in range(k)])
            cache.clear()
            cache[key] = (r0, jac)
        return cache[key]

    z0 = np.array([values[n] for n in free]) / scale
    lower = np.array([1e-6 if p in ("M", "m", "l") else 0.0 for p in free]) / scale
    fit = scipy.optimize.least_squares(lambda z: both(z)[0], z0, jac=lambda z: both(z)[1],
                                       bounds=(lower, np.inf), x_scale="jac", method="trf", max_nfev=30)
    r, jac = both(fit.x)
    out = dict(zip(PARAMETERS, full(fit.x)))
    return out, r, jac, {"scale": scale, "free": free, "nfev": int(fit.nfev), "cost": float(0.5 * r @ r),
                         "status": int(fit.status), "message": str(fit.message)}


def simulate_on_plant(configuration: str, values: dict[str, float], forces: np.ndarray, start: np.ndarray,
                      period: float = PLANT_TIMESTEP) -> np.ndarray:
    """(n + 1, 2) the cart position and hinge angle from ``start`` ([q, q_dot, x, x_dot]) and
    after each of ``forces``, each held over a sample of ``period`` s, on the MuJoCo plant of
    ``values``."""
    sim = _Rollouts(configuration, 1, period).run([np.array([values[p] for p in PARAMETERS])],
                                          np.ascontiguousarray(forces, dtype=float), start)[0]
    return np.vstack([[start[2], start[0]], sim])

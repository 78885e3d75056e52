"""A designed input to record a rig with: a multisine within a force limit.

``multisine`` sums sines at ``FREQUENCIES`` (Hz, spread over the band where a hanging cart-pole
moves: the pendulum's swing near 0.8 Hz, the cart's motion below and above it) with phases
from a seeded Generator (Schroeder-like: a low crest factor), scaled so that its peak is the
force amplitude, faded in and out over ``FADE`` s so that the rig starts and ends at rest. It
has no mean: the cart wanders, but comes back. ``write_csv`` writes it as ``t,force`` for a rig
to play; ``simulate`` plays it on the MuJoCo plant (with the rig's sensor model) and returns
the ``Run``, which an ipmj log of it holds for ``ipmj identify``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ipmj.plant.parameters import CartPoleParams

__all__ = ["FREQUENCIES", "FADE", "DEFAULT_AMPLITUDE", "multisine", "write_csv", "simulate"]

#: The multisine's frequencies, Hz.
FREQUENCIES = (0.3, 0.45, 0.7, 0.95, 1.3, 1.8, 2.5, 3.4, 4.6)
#: Fade in and out, s.
FADE = 1.0
#: Peak force of the excitation, N: the cart moves a few tenths of a metre, the pendulum a few
#: tens of degrees, on Table I's plant.
DEFAULT_AMPLITUDE = 6.0


def multisine(duration: float, *, amplitude: float = DEFAULT_AMPLITUDE, seed: int = 0,
              period: float = 0.001) -> np.ndarray:
    """The excitation's force per tick (N), ``round(duration / period)`` of them, peak
    ``amplitude`` (module docstring)."""
    if not (isinstance(duration, (int, float)) and 2 * FADE < duration <= 3600):
        raise ValueError(f"duration must be more than {2 * FADE:g} s and at most 3600 s, got {duration!r}")
    if not (isinstance(amplitude, (int, float)) and 0 < amplitude < math.inf):
        raise ValueError(f"amplitude must be a positive number of newtons, got {amplitude!r}")
    rng = np.random.default_rng(seed)
    t = period * np.arange(int(round(duration / period)))
    phases = rng.uniform(0.0, 2 * np.pi, len(FREQUENCIES))
    u = sum(np.sin(2 * np.pi * f * t + p) for f, p in zip(FREQUENCIES, phases))
    fade = np.clip(np.minimum(t, t[-1] - t) / FADE, 0.0, 1.0)
    u = u * (0.5 - 0.5 * np.cos(np.pi * fade))
    return amplitude * u / np.max(np.abs(u))


def write_csv(path: str | Path, forces: np.ndarray, *, period: float = 0.001) -> Path:
    """``forces`` (N per tick) as a CSV of ``t`` (s) and ``force`` (N)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "force"])
        for k, u in enumerate(forces):
            w.writerow([f"{k * period:.6f}", repr(float(u))])
    return path


def simulate(forces: np.ndarray, *, params: CartPoleParams, configuration: str = "hanging", sensors=None,
             seed: int = 0):
    """``forces`` played open loop on the MuJoCo plant of ``params``; the ``Run`` (its
    ``measured_state`` what ``sensors``, an ``ipmj.plant.sensors.SensorModel``, saw)."""
    from ipmj.controllers.open_loop import ForceSequence
    from ipmj.plant.mjcf import CartPolePlant
    from ipmj.problem.tasks import Step
    from ipmj.loop.simulation import simulate as run

    plant = CartPolePlant(params, configuration=configuration)
    return run(plant, ForceSequence(forces), reference=Step(0.0), duration=len(forces) * 1e-3, sensors=sensors,
               seed=seed, engine="python", track_limit=math.inf,
               metadata={"excitation": {"ticks": len(forces), "peak_n": float(np.max(np.abs(forces)))}})

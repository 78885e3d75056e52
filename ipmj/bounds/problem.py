"""What a bound is a bound on: one task's settling time on one plant under one force limit.

The run the bound speaks of starts, as every ipmj run does, at rest at the configuration's
equilibrium, with the task's step at t = 0. The force is piecewise constant over the 1 ms
control tick and within the limit; the pendulum stays within the task's fall limit and the cart
within its track. "Settled" is ipmj's own definition (``ipmj.indices.metrics.settling_time``): the 2%
band of the step around the reference, entered at a sample and not left at any later one. A
record needs an end: the output must stay in the band for ``hold`` seconds after it settles,
and on the upright cart the record ends at rest (``ipmj.bounds.time_optimal``), so that a longer
hold cannot lower the bound.

The swing-up (``ipmj.problem.tasks.SWINGUP``) starts where its task says, hanging at rest, and is
settled by its own index (``ipmj.indices.metrics.swingup_time``): the angle in its upright band and the
cart in its band about 0, both to the end of the record. Its bands are the task's, scaled by
``band / 0.02`` (they are ipmj's 2% rule). It ends at rest upright, as the other upright tasks do.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from typing import Any

import numpy as np

from ipmj.problem.conditions import condition as get_condition
from ipmj.indices.metrics import settling_time, swingup_time
from ipmj.plant.parameters import ACTUATOR_LIMIT, TABLE_I, CartPoleParams, check_configuration
from ipmj.problem.tasks import Task, check_task_configuration, task as get_task
from ipmj.settings import SETTLING_BAND

__all__ = ["BoundSpec", "Band", "CONTROL_TICK", "DEFAULT_HOLD", "METHOD_VERSION", "model_hash", "unwrap_to_start"]

#: The control tick, s: the force is held over it.
CONTROL_TICK = 0.001
#: Seconds the output must stay in the band after it settles (the record's end).
DEFAULT_HOLD = 0.5
#: The version of the bound's method (the program, the relaxation, the replay's gates), part of
#: every bound's key: raise it when a change would give another bound for the same task and
#: plant, so that no bound of the old method is read as the new one's. 2: the replay gates
#: the result, the relaxation holds for the finite hold (issue 46).
METHOD_VERSION = 2


@functools.lru_cache(maxsize=64)
def model_hash(params: CartPoleParams, configuration: str) -> str:
    """16 hex digits over the models a bound of ``params`` in ``configuration`` is computed on:
    the MuJoCo plant's MJCF (``ipmj.plant.mjcf.build_xml``, what the replay runs) and the analytic
    model's tick (``ipmj.plant.equations.rk4_step``, which the CasADi model is tested equal to)
    sampled at fixed states and forces, to 10 significant digits (a change of the model's
    equations changes them; the last bits of a platform's libm do not)."""
    from ipmj.plant import equations as dynamics
    from ipmj.plant.mjcf import build_xml

    h = hashlib.sha256(build_xml(params, scene=False).encode())
    h.update(configuration.encode())
    probes = np.array([[0.0, 0.0, 0.0, 0.0, 20.0], [0.3, -1.0, 0.2, 0.5, -7.0], [-1.2, 2.0, -0.4, -1.5, 3.0]])
    for *state, force in probes:
        out = dynamics.rk4_step(np.array(state), float(force), CONTROL_TICK, params, configuration)
        h.update(",".join(f"{v:.10g}" for v in out).encode())
    return h.hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class BoundSpec:
    """Attributes:
        task: ``position``, ``velocity``, ``balance`` (``ipmj.problem.tasks.TASKS``) or
            ``swingup`` (``ipmj.problem.tasks.SWINGUP``, upright only).
        configuration: ``upright`` or ``hanging``.
        force_limit: largest force on the cart, N (positive, finite).
        condition: a condition of ``ipmj.problem.conditions`` whose plant the bound is on (its
            parameter variation); ``disturbance`` adds random force, which no bound of a
            deterministic plant speaks of, so it is refused.
        params: the plant's parameters (default: Table I under the condition's variation);
            dry friction (``cart_coulomb``) has no smooth model and must be 0.
        band: relative half-width of the settling band (0.02: ipmj's 2%).
        hold: s the output stays in the band after settling.
        track_limit: the cart's half-travel, m, in place of the task's (None: the task's; the
            swing-up's track is part of its task, ``ipmj.problem.tasks.TRACK_HALF_TRAVEL``).
    """

    task: str
    configuration: str
    force_limit: float = ACTUATOR_LIMIT
    condition: str = "nominal"
    params: CartPoleParams | None = None
    band: float = SETTLING_BAND
    hold: float = DEFAULT_HOLD
    track_limit: float | None = None

    def __post_init__(self) -> None:
        get_task(self.task)
        check_configuration(self.configuration)
        check_task_configuration(self.task, self.configuration)
        cond = get_condition(self.condition)
        if self.condition == "disturbance":
            raise ValueError("condition must be one without random force (nominal, mass_variation, "
                             "mass_length_variation): a bound is on a deterministic plant; got 'disturbance'")
        limit = self.force_limit
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not (0 < limit < math.inf):
            raise ValueError(f"force_limit must be a positive finite number of newtons, got {limit!r}")
        object.__setattr__(self, "force_limit", float(limit))
        params = cond.params(TABLE_I) if self.params is None else self.params
        if not isinstance(params, CartPoleParams):
            raise ValueError(f"params must be a CartPoleParams, got {type(params).__name__}")
        if params.cart_coulomb != 0.0:
            raise ValueError(f"cart_coulomb must be 0 for a bound (dry friction has no smooth model); "
                             f"got {params.cart_coulomb!r}")
        object.__setattr__(self, "params", params.replace(force_limit=float(limit)))
        if not (0 < self.band < 1):
            raise ValueError(f"band must be in (0, 1), got {self.band!r}")
        if not (isinstance(self.hold, (int, float)) and 0 < self.hold <= 10):
            raise ValueError(f"hold must be a number of seconds in (0, 10], got {self.hold!r}")
        track = self.track_limit
        if track is not None:
            if isinstance(track, bool) or not isinstance(track, (int, float)) or not 0 < track <= math.inf:
                raise ValueError(f"track_limit must be a positive number of metres (inf: no track end), got {track!r}")
            object.__setattr__(self, "track_limit", float(track))

    @property
    def task_def(self) -> Task:
        """The task, with ``track_limit`` where given."""
        t = get_task(self.task)
        return t if self.track_limit is None else dataclasses.replace(t, track_limit=self.track_limit)

    @property
    def start(self) -> np.ndarray:
        """(4,) the state the run starts from: the task's start, else at rest at 0."""
        s = self.task_def.initial_state()
        return np.zeros(4) if s is None else s

    @property
    def bands(self) -> tuple["Band", ...]:
        """The bands the record must end in: the output's 2% band about the step for the
        paper's tasks; the swing-up's cart band, then its angle band (module docstring)."""
        t = self.task_def
        if t.bands is None:
            return (Band(self.output_index, self.reference, self.band_width),)
        scale = self.band / SETTLING_BAND
        return (Band(2, self.reference, t.bands.cart * scale), Band(0, 0.0, t.bands.angle * scale))

    @property
    def output_index(self) -> int:
        """Index of the settling output in the paper-order state."""
        return self.task_def.output_index

    @property
    def reference(self) -> float:
        """The step's final value (m or m/s)."""
        return float(self.task_def.reference.amplitude)

    @property
    def band_width(self) -> float:
        """Half-width of the output's band, in its unit: ``band`` times the step (the swing-up:
        its cart band)."""
        if self.task_def.bands is not None:
            return self.task_def.bands.cart * self.band / SETTLING_BAND
        step = self.task_def.reference
        return self.band * abs(step.amplitude - step.initial)

    @property
    def hold_ticks(self) -> int:
        return int(round(self.hold / CONTROL_TICK))

    def settling_ticks(self, states: np.ndarray) -> int | None:
        """Ticks to settle of the states (K+1, 4) sampled at ticks 0, 1, ... (ipmj's definition
        against the reference, ``ipmj.indices.metrics.settling_time``; the swing-up's index,
        ``ipmj.indices.metrics.swingup_time``, on the wrapped angle), or None if the last sample is outside."""
        x = np.asarray(states, dtype=float)
        if x.ndim != 2 or x.shape[1] != 4:
            raise ValueError(f"states must be (K+1, 4) in paper order, got shape {x.shape}")
        t = CONTROL_TICK * np.arange(x.shape[0])
        step = self.task_def.reference
        if self.task_def.bands is None:
            s = settling_time(t, x[:, self.output_index], final_value=step.amplitude, initial_value=step.initial,
                              band=self.band)
        else:
            cart, angle = self.bands
            theta = np.angle(np.exp(1j * x[:, 0]))  # wrapped to (-pi, pi], as a run records it
            s = swingup_time(t, theta, x[:, 2], angle_band=angle.half_width, cart_band=cart.half_width,
                             reference=cart.reference)
        return None if math.isinf(s) else int(round(s / CONTROL_TICK))

    def key(self) -> dict[str, Any]:
        """What the bound depends on, as JSON data (the cache's key): the task's name and full
        definition (its reference, output, fall limit and track: not its description or
        default duration), the configuration, limit, plant, band, hold and tick, the models'
        hash (``model_hash``) and the method's version (``METHOD_VERSION``)."""
        definition = {k: v for k, v in self.task_def.describe().items() if k not in ("description", "duration")}
        return {"task": self.task, "task_definition": definition, "configuration": self.configuration,
                "force_limit": self.force_limit, "plant": self.params.key_values(), "band": self.band,
                "hold": self.hold, "tick": CONTROL_TICK, "model": model_hash(self.params, self.configuration),
                "version": METHOD_VERSION}


@dataclasses.dataclass(frozen=True)
class Band:
    """One band a record must end in: ``|state[index] - reference| < half_width`` (the state's
    unit: rad or m, m/s)."""

    index: int
    reference: float
    half_width: float


def unwrap_to_start(states: np.ndarray, forces: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A swing-up's trajectory (states (K+1, 4) with the angle unwrapped, forces (K,)) from
    ``start`` (at ``theta = pi``) that ends near ``2 pi k``, carried to the one that ends near 0
    from the same start: shifted by whole turns and, where that moves its start to ``-pi``,
    mirrored (``theta -> -theta``, the rates, the cart and the force negated: the upright
    cart-pole's symmetry). The program asks for the angle near 0. ``ValueError`` where the
    trajectory turns more than once."""
    x, f = np.array(states, dtype=float), np.array(forces, dtype=float)
    x[:, 0] -= 2 * math.pi * round(float(x[-1, 0]) / (2 * math.pi))
    if abs(x[0, 0] + start[0]) < 1e-9 and abs(start[0]) > 1e-9:  # the start now a turn away: mirror
        x, f = -x, -f
    if abs(x[0, 0] - start[0]) > 1e-9:
        raise ValueError(f"the trajectory from theta = {start[0]:.4g} rad ends more than a turn away "
                         f"(at {float(states[-1, 0]):.4g} rad)")
    return x, f

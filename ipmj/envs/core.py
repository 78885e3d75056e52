"""The core both learning interfaces share: one episode of the cart-pole under an agent.

An ``Episode`` is ``ipmj.loop.simulation``'s Python engine with the agent in the controller's place: the
same plant (``ipmj.plant.mjcf.CartPolePlant``, RK4 at 1 ms), the same tick (``ipmj.loop.recorder
.Recorder``: the true state checked for a fall or a non-finite value, the measured state of
``ipmj.plant.sensors``, the action as the command, the condition's disturbance added, the force
limit applied), held over ``control_period`` (the physics steps it spans; MuJoCo holds
``ctrl``). Nothing here imports gymnasium or dm_env: ``ipmj.envs.gym`` and
``ipmj.envs.dm`` wrap it.

Options (``EnvOptions``), named as ipmj names them elsewhere: ``task`` (``position``,
``velocity``, ``balance``: the paper's; ``swingup``: from hanging to upright, beyond it),
``configuration``, ``condition`` (a name of ``ipmj.problem.conditions.CONDITIONS``, or a sequence of
them: one drawn per episode, domain randomisation over the paper's conditions), the plant
options (``ipmj.plant.parameters.PLANT_OPTIONS``: ``cart_damping``, ``rod_fraction``, ...), the sensor options
(``sensor_noise``, ``quantization``, ``delay``), ``force_limit`` (N, default 20: the
reproduction's), ``control_period`` (s, default 0.01, a whole number of 1 ms physics steps) and
``horizon`` (s, default the task's), ``initial_noise`` (default 0: every episode starts at
rest at the task's start; ``s > 0``: a seeded start drawn as dm_control's cartpole draws it,
its spreads times ``s``: ``INITIAL_NOISE``) and ``evaluate_episodes`` (default False: the last
``info`` carries the task's indices only when True; ``Episode.run`` and ``ipmj.evaluate`` give
them afterwards).

Observation: ``[theta, theta_dot, x, x_dot, reference]`` (rad, rad/s, m, m/s, and the task's
reference in m or m/s), what the sensors measure, on every step, the last included; float64,
shape (5,), inside ``EnvOptions.observation_bounds`` (an episode whose measured state would
leave them is truncated there, ``info["status"]`` ``out_of_bounds``). The swing-up observes
``[cos theta, sin theta, theta_dot, x, x_dot, reference]``, shape (6,), as dm_control's cartpole
does: its start lies on the angle's wrap point (pi), where theta itself jumps by 2 pi. Action: the force on the cart,
one number (shape (1,) or (); another shape is a ``ValueError``), float32 in the spaces: by
default (``action_scale="normalized"``) as a fraction of the force limit, in [-1, 1]; with ``action_scale="newtons"`` in N. The motor clips the force to the
limit after the disturbance is added, as in every ipmj run (an action beyond the space is
clipped so). Reward per step, in [0, 1] (``reward``): the product of smooth
tolerances (``tolerance``: dm_control's ``rewards.tolerance`` with a Gaussian sigmoid, 0.1 at
the margin) of the tracking error (margin ``TRACKING_MARGIN``), of the pendulum's angle from
the configuration's equilibrium (upright: from up; margin ``ANGLE_MARGIN``) and a mild force
term ``(4 + tolerance(force, force_limit)) / 5``, as dm_control's cartpole. An episode terminates
at a fall (the task's limits), a non-finite state or a non-finite action (with the reason),
and is truncated at the horizon. The swing-up's default reward (``reward="dm_control"``;
``"tracking"`` is the one above) is dm_control's cartpole's smooth one, ``dm_control_reward``:
``(1 + cos theta) / 2`` times its centred, small-control and small-velocity terms. The swing-up
task (start hanging at rest, track, bands) is the protocol's, ``ipmj.problem.tasks.SWINGUP``; at its end ``info`` has ``status`` and ``reason``, and with
``evaluate_episodes`` the task's indices (settling time, overshoot, ``ipmj.indices.evaluation``).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from ipmj.problem.conditions import CONDITIONS, condition as get_condition
from ipmj.plant.equations import wrap_angle
from ipmj import settings as job_settings
from ipmj.plant.parameters import PLANT_OPTIONS, TABLE_I, CartPoleParams, check_configuration, plant_option_fields
from ipmj.plant.mjcf import CartPolePlant
from ipmj.loop.recorder import Recorder, assemble_run
from ipmj.loop.record import STATE_UNITS
from ipmj.problem.tasks import ALL_TASKS, SWINGUP, Task
from ipmj.plant.sensors import SensorModel, delay_ticks
from ipmj.loop.simulation import ticks_per_step

__all__ = ["ACTION_SCALES", "TASK_NAMES", "SinglePlant", "BatchCopy", "SWINGUP", "EnvOptions", "Episode", "reward", "tolerance", "TRACKING_MARGIN",
           "ANGLE_MARGIN", "VALUE_AT_MARGIN", "OBSERVATION_NAMES", "OBSERVATION_BOUNDS", "INITIAL_NOISE",
           "BatchConstants", "SWINGUP_OBSERVATION_NAMES", "REWARDS", "DM_CART_MARGIN", "DM_VELOCITY_MARGIN", "dm_control_reward"]

#: The tasks an environment runs: the protocol's (``ipmj.problem.tasks.ALL_TASKS``; the swing-up is
#: ``ipmj.problem.tasks.SWINGUP`` itself: its start, track and bands are the protocol's).
TASK_NAMES = tuple(ALL_TASKS)
#: Names of the observation's entries, in order.
OBSERVATION_NAMES = ("theta", "theta_dot", "x", "x_dot", "reference")
#: The swing-up's: the angle as its cosine and sine (dm_control's cartpole observes them), so
#: that the observation does not jump where the angle wraps (the swing-up starts there, at pi).
SWINGUP_OBSERVATION_NAMES = ("cos_theta", "sin_theta", "theta_dot", "x", "x_dot", "reference")
#: The rewards an environment gives (``reward``): ``tracking``, ipmj's product of tolerances of
#: the tracking error and the angle; ``dm_control``, dm_control's cartpole's smooth reward
#: (``dm_control.suite.cartpole.Balance._get_reward``, not sparse). The swing-up's default is
#: ``dm_control``, the paper's tasks' ``tracking``.
REWARDS = ("tracking", "dm_control")
#: dm_control's smooth reward's margins: the cart (m, its ``centered`` term) and the pendulum's
#: rate (rad/s, its ``small_velocity`` term); its ``small_control`` term's margin is the force
#: limit (dm_control's normalised control's 1).
DM_CART_MARGIN = 2.0
DM_VELOCITY_MARGIN = 5.0
#: Tracking error (m or m/s) at which its reward term is 0.1.
TRACKING_MARGIN = 0.3
#: Angle from upright (rad) at which its reward term is 0.1.
ANGLE_MARGIN = 0.5
_OPTIONS = ("task", "configuration", "condition", *(o.name for o in PLANT_OPTIONS), "sensor_noise",
            "quantization", "delay", "force_limit", "control_period", "horizon", "action_scale", "plant",
            "initial_noise", "evaluate_episodes", "reward", "reference")
#: The observation space's least bounds, ``[theta, theta_dot, x, x_dot, reference]`` (rad, rad/s,
#: m, m/s, m or m/s): twice the angle's range (a measured angle near pi, plus the sensors' noise,
#: lies beyond pi), and finite bounds far beyond what the 20 N motor reaches in the paper's
#: horizons (Gymnasium's checker asks for finite ones). ``EnvOptions.observation_bounds`` widens
#: the cart's for a long horizon.
OBSERVATION_BOUNDS = (2 * math.pi, 1e3, 1e4, 1e3, 1e3)
#: dm_control's cartpole start (``dm_control.suite.cartpole.Balance.initialize_episode``), the
#: spreads that ``initial_noise = 1`` draws: away from the swing-up, x ~ U(-0.1, 0.1) m and
#: theta ~ U(-0.034, 0.034) rad about the start; in the swing-up x ~ N(0, 0.01) m and theta ~
#: pi + N(0, 0.01) rad; both velocities ~ N(0, 0.01) (rad/s, m/s). ``initial_noise = s`` scales
#: every spread by ``s``.
INITIAL_NOISE = {"uniform_x": 0.1, "uniform_theta": 0.034, "normal_position": 0.01, "normal_velocity": 0.01}
#: How an action is read: ``normalized``, a fraction of the force limit in [-1, 1] (what
#: Gymnasium's checker and most learning libraries expect); ``newtons``, the force itself.
ACTION_SCALES = ("normalized", "newtons")


@dataclasses.dataclass(frozen=True)
@plant_option_fields(after="condition")
class EnvOptions:
    """An environment's options (module docstring), checked: ``ValueError`` naming the option,
    its value and what is allowed."""

    task: str = "balance"
    configuration: str = "upright"
    condition: str | tuple[str, ...] = "nominal"
    # Here: one float field per plant option (ipmj.plant.parameters.plant_option_fields).
    sensor_noise: Any = 0.0
    quantization: Any = 0.0
    delay: float = 0.0
    force_limit: float = 20.0
    control_period: float = 0.01
    horizon: float | None = None
    action_scale: str = "normalized"
    #: The plant in place of Table I: a plant file's path (``ipmj.plant.files``, what ``ipmj
    #: identify`` writes) or a ``CartPoleParams``; its friction where the options give none.
    plant: Any = None
    initial_noise: float = 0.0
    evaluate_episodes: bool = False
    #: ``REWARDS``; None: the task's default (the swing-up's ``dm_control``, else ``tracking``).
    reward: str | None = None
    #: The task's reference signal: ``step`` (the paper's), ``ramp`` or ``ramp:T``
    #: (``ipmj.problem.tasks.reference_signal``).
    reference: str = "step"

    def __post_init__(self) -> None:
        if self.plant is not None and not isinstance(self.plant, CartPoleParams):
            if not isinstance(self.plant, (str, os.PathLike)):
                raise ValueError(f"plant must be a plant file's path or a CartPoleParams, got {self.plant!r}")
            from ipmj.plant.files import load_plant

            object.__setattr__(self, "plant", load_plant(self.plant))
        if self.action_scale not in ACTION_SCALES:
            raise ValueError(f"action_scale must be one of {', '.join(ACTION_SCALES)}, got {self.action_scale!r}")
        if self.task not in TASK_NAMES:
            raise ValueError(f"task must be one of {', '.join(TASK_NAMES)}, got {self.task!r}")
        check_configuration(self.configuration)
        needed = ALL_TASKS[self.task].configuration
        if needed is not None and self.configuration != needed:
            raise ValueError(f"the {self.task} task ends {needed}: configuration must be {needed!r}, got "
                             f"{self.configuration!r}")
        if self.reward is None:
            object.__setattr__(self, "reward", "dm_control" if self.task == SWINGUP.name else "tracking")
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)} (or None: the task's), got {self.reward!r}")
        names = (self.condition,) if isinstance(self.condition, str) else self.condition
        if isinstance(names, (bytes, dict)) or not isinstance(names, Sequence) or not names:
            raise ValueError(f"condition must be one of {', '.join(CONDITIONS)} or a non-empty sequence of them, "
                             f"got {self.condition!r}")
        for name in names:
            if name not in CONDITIONS:
                raise ValueError(f"condition must be one of {', '.join(CONDITIONS)} (or a sequence of them), "
                                 f"got {name!r}")
        object.__setattr__(self, "condition", self.condition if isinstance(self.condition, str) else tuple(names))
        fl = self.force_limit
        if isinstance(fl, bool) or not isinstance(fl, (int, float)) or not (fl > 0 and math.isfinite(fl)):
            raise ValueError(f"force_limit must be a positive finite number of N (the action space's bound), "
                             f"got {fl!r}")
        cp = self.control_period
        if isinstance(cp, bool) or not isinstance(cp, (int, float)) or not (0 < cp <= 1.0):
            raise ValueError(f"control_period must be a number of s in (0, 1], got {cp!r}")
        ticks_per_step(float(cp), TABLE_I_TIMESTEP)  # a whole number of physics steps, or ValueError
        if self.horizon is not None:
            h = self.horizon
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not (cp <= h <= 3600):
                raise ValueError(f"horizon must be a number of s from control_period ({cp!r}) to 3600, got {h!r}")
        s = self.initial_noise
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not (0 <= s <= 10):
            raise ValueError(f"initial_noise must be a number from 0 (none) to 10 (a scale of dm_control's start "
                             f"spread), got {s!r}")
        if not isinstance(self.evaluate_episodes, (bool, np.bool_)):
            raise ValueError(f"evaluate_episodes must be True or False, got {self.evaluate_episodes!r}")
        TABLE_I.replace(**{o.name: getattr(self, o.name) for o in PLANT_OPTIONS},
                        force_limit=float(fl))  # ValueError naming a bad one
        self.sensor_model()  # ValueError naming a bad sensor option
        self.task_def  # ValueError (one line) for a reference the task cannot take

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvOptions:
        """The options from keywords; an unknown one is a ``ValueError`` listing the known."""
        unknown = sorted(set(kwargs) - set(_OPTIONS))
        if unknown:
            raise ValueError(f"unknown option {unknown[0]!r}; the options are {', '.join(_OPTIONS)}")
        return cls(**kwargs)

    @property
    def task_def(self) -> Task:
        """The protocol's task (``ipmj.problem.tasks.ALL_TASKS``) with ``reference`` and the
        job's settling band (``ipmj.settings.current``), as a value."""
        return ALL_TASKS[self.task].with_options(reference=self.reference, band=job_settings.current().band)

    @property
    def observation_names(self) -> tuple[str, ...]:
        """The observation's entries: ``SWINGUP_OBSERVATION_NAMES`` for the swing-up, else
        ``OBSERVATION_NAMES``."""
        return SWINGUP_OBSERVATION_NAMES if self.task == SWINGUP.name else OBSERVATION_NAMES

    def observation_space_bounds(self) -> np.ndarray:
        """The observation space's bounds, in ``observation_names``' order: ``observation_bounds``
        (the state's and the reference's), the swing-up's angle as 1 for its cosine and sine."""
        b = self.observation_bounds()
        if self.task != SWINGUP.name:
            return b
        return np.concatenate([[1.0, 1.0], b[1:]])

    @property
    def duration(self) -> float:
        """The episode's horizon, s."""
        return float(self.task_def.duration if self.horizon is None else self.horizon)

    @property
    def conditions(self) -> tuple[str, ...]:
        return (self.condition,) if isinstance(self.condition, str) else self.condition

    def observation_bounds(self) -> np.ndarray:
        """(5,) the observation space's bounds, symmetric: ``OBSERVATION_BOUNDS``, the cart's
        widened to twice what a cart pushed at the force limit the whole horizon reaches (the
        power of ten above (F / M) T^2 m and 2 (F / M) T m/s, M the lightest cart of the
        conditions, T the horizon), so that the velocity task's cart (no track) stays inside;
        then each state's widened by 8 standard deviations of its sensor noise and its
        quantisation step (a measurement beyond them: about one in 1e15)."""
        a = float(self.force_limit) / min(self.plant_params(c).M for c in self.conditions)
        t = self.duration
        b = list(OBSERVATION_BOUNDS)
        b[2] = max(b[2], 10.0 ** math.ceil(math.log10(a * t * t)))  # a power of ten: a readable space
        b[3] = max(b[3], 10.0 ** math.ceil(math.log10(2 * a * t)))
        sensors = self.sensor_model()
        for i in range(4):
            b[i] += 8.0 * sensors.noise_std[i] + sensors.quantization[i]
        return np.array(b, dtype=np.float64)

    def sensor_model(self) -> SensorModel:
        def four(v: Any) -> Any:
            return (v,) * 4 if isinstance(v, (int, float)) and not isinstance(v, bool) else v

        return SensorModel(four(self.sensor_noise), four(self.quantization),
                           delay_ticks(self.delay, float(self.control_period)))

    def plant_params(self, condition_name: str):
        """Table I (or ``plant``) with the plant options, then the condition's variation (as a
        scenario's)."""
        body = TABLE_I if self.plant is None else self.plant
        base = body.replace(**{o.name: getattr(self, o.name) or getattr(body, o.name) for o in PLANT_OPTIONS},
                            force_limit=float(self.force_limit))
        return base.scaled(**dict(get_condition(condition_name).variation.factors))


#: The physics step of ipmj's model, s (RK4): the control period is a whole number of them.
TABLE_I_TIMESTEP = 0.001


#: ``value_at_margin`` of every reward term, and the Gaussian's scale that gives it.
VALUE_AT_MARGIN = 0.1
_SCALE = math.sqrt(-2.0 * math.log(VALUE_AT_MARGIN))


def tolerance(x: float, margin: float) -> float:
    """1 at ``x = 0``, ``VALUE_AT_MARGIN`` at ``|x| = margin``, a Gaussian between:
    ``dm_control.utils.rewards.tolerance(x, bounds=(0, 0), margin=margin, sigmoid="gaussian",
    value_at_margin=0.1)`` in plain floats (it is the test's reference)."""
    d = x / margin * _SCALE
    return math.exp(-0.5 * d * d)


def reward(options: EnvOptions, true_state: Sequence[float], reference: float, force: float) -> float:
    """One step's reward (module docstring) from the true state after the step (the angle
    wrapped to (-pi, pi]), the reference and the force the motor applied over it."""
    theta, theta_dot, x, x_dot = true_state
    if options.reward == "dm_control":
        return dm_control_reward(theta, theta_dot, x - reference, force / float(options.force_limit))
    tracked = x_dot if options.task_def.output == "velocity" else x
    return (tolerance(tracked - reference, TRACKING_MARGIN) * tolerance(theta, ANGLE_MARGIN)
            * (4.0 + tolerance(force, float(options.force_limit))) / 5.0)


def dm_control_reward(theta: float, theta_dot: float, x: float, control: float) -> float:
    """dm_control's cartpole smooth reward (``Balance._get_reward``, not sparse), in [0, 1]:
    ``upright * small_control * small_velocity * centered`` with ``upright = (1 + cos theta) /
    2`` (theta from up, rad), ``centered = (1 + tolerance(x, DM_CART_MARGIN)) / 2`` (x, m, from
    the reference), ``small_control = (4 + q(control)) / 5`` with dm_control's quadratic
    tolerance ``q(u) = 1 - u^2`` inside |u| < 1 and 0 beyond (``control``: the force as a
    fraction of the limit), ``small_velocity = (1 + tolerance(theta_dot, DM_VELOCITY_MARGIN)) /
    2`` (rad/s). Half of it comes from hanging still at the centre: a random policy earns it."""
    upright = (math.cos(theta) + 1.0) / 2.0
    centered = (1.0 + tolerance(x, DM_CART_MARGIN)) / 2.0
    small_control = (4.0 + (1.0 - control * control if abs(control) < 1.0 else 0.0)) / 5.0
    small_velocity = (1.0 + tolerance(theta_dot, DM_VELOCITY_MARGIN)) / 2.0
    return upright * small_control * small_velocity * centered


class SinglePlant:
    """The body of one episode: its own ``CartPolePlant`` (``Episode``'s default)."""

    def __init__(self, configuration: str) -> None:
        self.plant = CartPolePlant(TABLE_I, configuration=configuration)
        self.model = self.plant.model
        self.timestep = self.plant.timestep
        self._ids = (self.plant.qpos_theta, self.plant.dof_theta, self.plant.qpos_x, self.plant.dof_x, 0)
        self._params = None

    def set_params(self, params) -> None:
        """The plant's parameters; nothing is done where they are those already set."""
        if params != self._params:
            self.plant.set_params(params)
            self._params = params

    def reset(self, state: np.ndarray | None) -> None:
        self.plant.reset(state)

    def advance(self, steps: int) -> None:
        mujoco.mj_step(self.plant.model, self.plant.data, nstep=steps)

    @property
    def data(self) -> mujoco.MjData:
        return self.plant.data

    @property
    def ids(self) -> tuple[int, int, int, int, int]:
        """qpos of theta, dof of theta, qpos of x, dof of x, the motor's index in ``ctrl``."""
        return self._ids

    @property
    def offset(self) -> float:
        return self.plant.offset


class BatchConstants:
    """The derived constants (``mj_setConst``) of a shared batch model, recomputed once for
    every copy whose parameters changed: ``BatchCopy.set_params`` marks them stale and the
    vector environment calls ``update`` after all of a step's resets, before the next physics
    step (a copy's constants depend on its own parameters alone: the copies are independent
    trees, so one call after all edits gives what a call after each gave). The call runs in a
    scratch ``MjData``, so the copies' states stay."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.scratch = mujoco.MjData(model)
        self.stale = False
        self.updates = 0  # how many mj_setConst calls so far

    def update(self) -> None:
        """``mj_setConst`` where a copy's parameters changed since the last update."""
        if self.stale:
            mujoco.mj_setConst(self.model, self.scratch)
            self.stale = False
            self.updates += 1


class BatchCopy:
    """The body of one episode of a vector environment: copy ``j`` of a shared
    ``ipmj.loop.native.batch.BatchPlant`` (stepped by the vector environment, all copies at once).
    Its parameters are written into its own elements (``ipmj.plant.mjcf.write_params``) where they
    changed, and the model's constants recomputed by ``constants`` (``BatchConstants.update``,
    once for all copies)."""

    def __init__(self, batch, j: int, constants: BatchConstants) -> None:
        self.batch, self.j, self.constants = batch, j, constants
        self.model = batch.model
        self.data = batch.data
        self.timestep = batch.timestep
        ids = batch.ids[j]
        self.ids = (ids["qpos_theta"], ids["dof_theta"], ids["qpos_x"], ids["dof_x"], ids["motor"])
        self._element_ids = ids
        self.offset = batch.offset
        self._params = None

    def set_params(self, params) -> None:
        """Copy ``j``'s parameters, written where they changed (``constants`` marked stale)."""
        from ipmj.plant.mjcf import write_params

        if params == self._params:
            return
        if params.g != self.batch.gravity:
            raise ValueError(f"the copies of a vector environment share gravity {self.batch.gravity!r}, got {params.g!r}")
        write_params(self.model, self._element_ids, params)
        self._params = params
        self.constants.stale = True

    def reset(self, state: np.ndarray | None) -> None:
        theta, theta_dot, x, x_dot = (0.0, 0.0, 0.0, 0.0) if state is None else (float(v) for v in state)
        iq, dq, ix, dx, motor = self.ids
        d = self.data
        d.qpos[iq] = theta + self.offset
        d.qvel[dq] = theta_dot
        d.qpos[ix] = x
        d.qvel[dx] = x_dot
        d.ctrl[motor] = 0.0


class Episode:
    """One body (``SinglePlant``, or a ``BatchCopy`` of a vector environment) and the episodes
    run on it (module docstring).

    ``reset(rng)`` starts an episode (every draw from ``rng``: the condition where there are
    several, then the disturbance, then the sensor noise, as ``ipmj.loop.simulation`` draws them, then the
    initial state where ``initial_noise`` is set) and
    returns the first observation and info; ``step(action)`` applies it for one control period
    and returns ``(observation, reward, terminated, truncated, info)``. A vector environment
    calls the two halves of a step, ``act`` and ``finish``, around one step of all its copies.
    """

    def __init__(self, options: EnvOptions, body: SinglePlant | BatchCopy | None = None) -> None:
        self.options = options
        self.task = options.task_def
        self.body = SinglePlant(options.configuration) if body is None else body
        self.steps = ticks_per_step(float(options.control_period), self.body.timestep)
        self.ticks = int(round(options.duration / options.control_period))
        self.times = np.arange(self.ticks + 1) * float(options.control_period)  # the last: the horizon's state
        self.sensors = options.sensor_model()
        self.recorder: Recorder | None = None
        self.condition_name = options.conditions[0]
        self.done = True
        self._pending = None
        self.last_true: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        #: (5,) the state's and reference's bounds (``EnvOptions.observation_bounds``): an
        #: episode is truncated where its measured state would leave them.
        self.bounds = options.observation_bounds()
        self._bounds = tuple(self.bounds.tolist()[:4])
        #: The observation space's bounds (``EnvOptions.observation_space_bounds``: the
        #: swing-up's cosine and sine of the angle in place of its bound).
        self.space_bounds = options.observation_space_bounds()
        self.swingup = options.task == SWINGUP.name
        self._params: dict[str, Any] = {}
        self._reference = self.task.reference.sample(self.times)

    @property
    def plant(self):
        """The single environment's ``CartPolePlant`` (what ``render`` draws)."""
        return self.body.plant

    def initial_state(self, rng: np.random.Generator | None = None) -> np.ndarray | None:
        """The episode's first state ``[theta, theta_dot, x, x_dot]``: the swing-up starts
        hanging; the others at rest at 0 (None). With ``initial_noise`` (and ``rng``) drawn
        about it as dm_control's cartpole draws its start (``INITIAL_NOISE``): x, then theta,
        then the two velocities (theta_dot, x_dot)."""
        swingup = self.task.name == SWINGUP.name
        s = float(self.options.initial_noise)
        if s == 0.0 or rng is None:
            return self.task.initial_state()
        n = INITIAL_NOISE
        if swingup:
            x = s * n["normal_position"] * rng.standard_normal()
            theta = self.task.start[0] + s * n["normal_position"] * rng.standard_normal()
        else:
            x = rng.uniform(-s * n["uniform_x"], s * n["uniform_x"])
            theta = rng.uniform(-s * n["uniform_theta"], s * n["uniform_theta"])
        theta_dot, x_dot = s * n["normal_velocity"] * rng.standard_normal(2)
        return np.array([theta, theta_dot, x, x_dot])

    def reset(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        names = self.options.conditions
        self.condition_name = names[int(rng.integers(len(names)))] if len(names) > 1 else names[0]
        cond = get_condition(self.condition_name)
        params = self._params.get(self.condition_name)
        if params is None:  # a function of the options and the condition alone: computed once
            params = self._params[self.condition_name] = self.options.plant_params(self.condition_name)
        self.body.set_params(params)
        reference = self._reference  # the task's, the same every episode (never written to)
        disturbance = np.asarray(cond.disturbance.sample(self.times, rng), dtype=float)
        sensors = self.sensors if self.sensors.active else None
        noise = sensors.sample_noise(rng, len(self.times)) if sensors is not None else None
        self.recorder = Recorder(_Agent(), self.times, reference, disturbance, angle_limit=self.task.angle_limit,
                                 track_limit=self.task.track_limit, force_limit=float(self.options.force_limit),
                                 sensors=sensors, noise=noise)
        self.body.reset(self.initial_state(rng))
        self._bounds = tuple(float(v) for v in self.bounds[:4])
        self.done = False
        true = self.last_true = self._true_state()
        seen = self.recorder.observe(*true)
        if seen is None:  # cannot happen from rest inside the limits; kept honest
            raise RuntimeError(f"the episode's first state already ends it: {self.recorder.stop}")
        return self._observation(seen, 0), {"true_state": np.array(true), "condition": self.condition_name}

    def _true_state(self) -> tuple[float, float, float, float]:
        d = self.body.data
        iq, dq, ix, dx, _ = self.body.ids  # four reads, not the whole (batch) model's state
        theta = float(d.qpos[iq]) - self.body.offset
        if theta > math.pi or theta <= -math.pi:
            theta = wrap_angle(theta)
        return theta, float(d.qvel[dq]), float(d.qpos[ix]), float(d.qvel[dx])

    def state_from(self, qpos: Sequence[float], qvel: Sequence[float]) -> tuple[float, float, float, float]:
        """The body's true ``(theta, theta_dot, x, x_dot)`` from the model's ``qpos`` and ``qvel``
        (as lists: a vector environment reads them once for all its copies), the angle wrapped
        to (-pi, pi] as ``ipmj.loop.simulation`` reads it."""
        iq, dq, ix, dx, _ = self.body.ids
        theta = qpos[iq] - self.body.offset
        if theta > math.pi or theta <= -math.pi:
            theta = wrap_angle(theta)
        return theta, qvel[dq], qpos[ix], qvel[dx]

    def _observation(self, seen: Sequence[float], k: int) -> np.ndarray:
        if self.swingup:
            return np.array([math.cos(seen[0]), math.sin(seen[0]), seen[1], seen[2], seen[3],
                             self.recorder.reference[k]], dtype=np.float64)
        return np.array([seen[0], seen[1], seen[2], seen[3], self.recorder.reference[k]], dtype=np.float64)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ended = self.act(action)
        if ended is not None:
            return ended
        self.body.advance(self.steps)
        return self.finish()

    def act(self, action: Any):
        """The first half of a step: the action becomes the tick's force, written into the
        body's ``ctrl``. Returns None, or the step's result where the action ends the episode
        (not finite: ``terminated``, the reason in ``info``, the observation the last one, as
        measured). An action that is not one real number (shape (1,) or ()) is a ``ValueError``."""
        if self.recorder is None or self.done:
            raise RuntimeError("step() after the episode ended: call reset() first")
        rec = self.recorder
        k = rec.k
        u = action if action.__class__ is float else _as_force(action)
        if self.options.action_scale == "normalized":
            u = u * float(self.options.force_limit)
        applied = rec.act(u, u)
        if applied is None:
            self.done = True
            self.body.data.ctrl[self.body.ids[4]] = 0.0
            status, reason, _ = rec.stop
            return self._observation(self._seen(k), k), 0.0, True, False, self._info(status=status, reason=reason)
        self.body.data.ctrl[self.body.ids[4]] = applied
        self._pending = applied
        return None

    def _seen(self, k: int) -> Sequence[float]:
        """What the sensors measured at tick ``k`` (the true state without a sensor model)."""
        rec = self.recorder
        return rec.rows[k] if rec.sensors is None else rec.measured[k]

    def finish(self, true: tuple[float, float, float, float] | None = None, *,
               state_info: bool = True) -> tuple[np.ndarray, float, bool, bool, dict[str, Any] | None]:
        """The second half of a step, after the body has been stepped over the control period;
        ``true``: its true state now (``state_from``; default read here). The observation is
        the measured one, the last step's too (the true state is in ``info``). The info of a
        step that does not end the episode is ``{"true_state"}``, or None without
        ``state_info`` (``last_true`` has it)."""
        rec = self.recorder
        k = rec.k - 1
        applied, self._pending = self._pending, None
        if true is None:
            true = self._true_state()
        self.last_true = true
        seen = rec.observe(*true)
        r = reward(self.options, true, float(rec.reference[k + 1]), applied)
        if seen is None:
            self.done = True
            self.body.data.ctrl[self.body.ids[4]] = 0.0
            status, reason, _ = rec.stop
            return self._observation(self._seen(k + 1), k + 1), r, True, False, self._info(status=status, reason=reason)
        b0, b1, b2, b3 = self._bounds
        if abs(seen[0]) > b0 or abs(seen[1]) > b1 or abs(seen[2]) > b2 or abs(seen[3]) > b3:
            self.done = True  # truncated: the observation space cannot hold the next one
            i = next(i for i in range(4) if abs(seen[i]) > self._bounds[i])
            reason = (f"observation {OBSERVATION_NAMES[i]} = {seen[i]:.6g} {STATE_UNITS[i]} beyond the observation "
                      f"space's bound {self._bounds[i]:g}")
            return self._observation(seen, k + 1), r, False, True, self._info(status="out_of_bounds", reason=reason)
        truncated = rec.k >= self.ticks
        self.done = truncated
        if truncated:
            info = self._info(status="completed", reason="")
        else:
            info = {"true_state": np.array(true)} if state_info else None
        return self._observation(seen, k + 1), r, False, truncated, info

    def run(self):
        """The episode so far as an ``ipmj.loop.record.Run``, the Python engine's record of the same run:
        one sample per control tick before the horizon (the state at the horizon is its
        ``final_state``), or up to the tick that ended it (no force there: NaN)."""
        rec = self.recorder
        state, commanded, applied, internals = rec.arrays()
        n = len(state)
        final = state[-1]
        if rec.stop is None and n > self.ticks:
            n = self.ticks
        end = float(self.times[n]) if rec.stop is None else rec.stop[2]
        return assemble_run(self.times, rec.reference, rec.dist, state[:n], commanded[:n], applied[:n], internals[:n],
                            (), rec.stop, end, final, {"condition": self.condition_name, "task": self.task.name},
                            None, None, None if rec.measured_state() is None else rec.measured_state()[:n])

    def _info(self, *, status: str, reason: str) -> dict[str, Any]:
        """The last step's ``info``: the true state, how the episode ended (``status``:
        ``completed`` at the horizon, ``out_of_bounds``, or the run's ``fell``, ``diverged``,
        ``error``; ``reason``), and with ``evaluate_episodes`` the task's indices (a completed
        episode of a paper's task: the evaluation costs far more than a step)."""
        info: dict[str, Any] = {"true_state": np.array(self.last_true, dtype=float), "status": status,
                                "reason": reason}
        if self.options.evaluate_episodes and status == "completed" and self.task.name in ALL_TASKS:
            from ipmj.indices.evaluation import evaluate, measures_for

            run = self.run()
            info["indices"] = {m: evaluate(run, self.task, m)["indices"] for m in measures_for(self.task.name)}
        return info


class _Agent:
    """The controller's place in the recorder: the agent's action comes through ``act``."""

    name = "agent"
    signal_names = ()

    def reset(self) -> None:
        pass

    def __call__(self, t, state, reference):  # never called: the episode observes, then acts
        raise RuntimeError("the agent acts through Episode.step")

    def signals(self) -> tuple[float, ...]:
        return ()


def _as_force(action: Any) -> float:
    """The action as a float (a real number, or an array of one: shape (1,) or ()); anything
    else is a ``ValueError`` (a mistake in the caller, not an event of the episode)."""
    a = np.asarray(action)
    if a.shape not in ((1,), ()):
        raise ValueError(f"action must be one number, shape (1,), got shape {a.shape}")
    if a.dtype.kind not in "iuf":
        raise ValueError(f"action must be a real number, got {action!r} (dtype {a.dtype})")
    return float(a.reshape(()))

"""Energy-based swing-up with a catch near the top (Åström and Furuta, Automatica 36, 2000).

A hybrid controller of the classic kind: two laws and a switch between them.

- **Pump.** The pendulum's own energy, upright angle ``theta`` (0 up), ``I = m l^2 + J``::

      E = 1/2 I theta_dot^2 + m g l cos(theta),   E_up = m g l  (upright at rest)

  changes as ``dE/dt = -m l cos(theta) theta_dot x_ddot`` under a cart acceleration
  ``x_ddot``. Åström and Furuta's law ``x_ddot = sat_a(k_E (E - E_up) sign(theta_dot cos
  theta))`` drives ``E`` to ``E_up`` (``sign(0)`` counts as +1, so a pendulum hanging at rest is
  pushed). A cart term ``- k_x (x - r) - k_v x_dot`` keeps the cart on the track, about the
  task's reference ``r``. The acceleration becomes a force through the design model's
  dynamics (``ipmj.plant.equations``'s Lagrangian: ``F = (M + m) a + m l cos(theta) theta_ddot - m l
  theta_dot^2 sin(theta)``, ``theta_ddot = (m g l sin(theta) - m l cos(theta) a) / I``),
  clipped to the force limit.
- **Catch.** Once ``|theta| < theta_catch`` (the angle wrapped to (-pi, pi], as every run
  measures it) a catching controller takes over: by default an LQR ``u = -K x + N r`` (the
  tuned upright-balance LQR, ``ipmj.swingup``), or any ``Controller`` (reset at each catch).
- **Fall back.** In the catch, ``|theta| > theta_release`` (> ``theta_catch``: hysteresis)
  means it failed: back to pumping.

The law is one plain-Python function, ``energy_step`` (the plug-in contract's step signature,
``ipmj.gains.plugins``), on flat ``parameters`` and ``memory`` arrays; ``ipmj.swingup.step`` compiles
the very same function with numba for the native engine, so the two engines run one law.
No mujoco or numba import here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ipmj.controllers.base import ControllerBase, check_finite, check_positive
from ipmj.plant.parameters import CartPoleParams

__all__ = ["EnergyController", "energy_step", "pendulum_energy", "pack", "PARAMETERS", "MEMORY", "PUMP", "CATCH",
           "SIGNAL_NAMES"]

#: The parameter layout of ``energy_step`` (indices into ``parameters``).
PARAMETERS = ("M", "m_l", "m_g_l", "inertia", "k_energy", "accel_limit", "k_x", "k_v", "theta_catch",
              "theta_release", "force_limit", "catch_inside", "K0", "K1", "K2", "K3", "N")
(_M, _ML, _MGL, _I, _KE, _AMAX, _KX, _KV, _CATCH, _RELEASE, _FLIM, _INSIDE, _K0, _K1, _K2, _K3, _N) = range(
    len(PARAMETERS))
#: The memory layout: the mode (``PUMP`` or ``CATCH``) and how many catches so far.
MEMORY = ("mode", "catches")
#: The two modes.
PUMP, CATCH = 0.0, 1.0
#: The internal signals: E - E_up (J), the mode (0 pump, 1 catch), the catches so far.
SIGNAL_NAMES = ("energy_error", "energy_mode", "energy_catches")


def pendulum_energy(theta, theta_dot, params: CartPoleParams):
    """The pendulum's own energy (J) at upright angle ``theta`` (rad) and rate ``theta_dot``
    (rad/s): ``1/2 I theta_dot^2 + m g l cos(theta)``; ``E_up = m g l`` upright at rest. It is
    ``ipmj.plant.equations.energy`` of the upright configuration without the cart's terms (equal to
    it where the cart is at rest). Arrays broadcast."""
    return 0.5 * params.pendulum_inertia * np.square(theta_dot) + params.gravity_moment * np.cos(theta)


def energy_step(parameters, memory, state, t, reference, signals):
    """One tick: the force (N). ``parameters`` (``PARAMETERS``), ``memory`` (``MEMORY``, advanced),
    ``state`` the measured ``[theta, theta_dot, x, x_dot]`` (upright angle wrapped to (-pi,
    pi]), ``signals`` (``SIGNAL_NAMES``, written). In the catch with ``catch_inside`` = 0 the
    catch is another object's (``EnergyController``): the force returned there is 0.

    Plain Python on float64 arrays and ``math``: ``ipmj.swingup.step`` compiles this function
    itself with numba, operation for operation."""
    p = parameters
    theta = state[0]
    theta_dot = state[1]
    x = state[2]
    x_dot = state[3]
    angle = abs(theta)
    mode = memory[0]
    if mode == 0.0:
        if angle < p[_CATCH]:
            mode = 1.0
            memory[1] = memory[1] + 1.0
    elif angle > p[_RELEASE]:
        mode = 0.0
    memory[0] = mode
    c = math.cos(theta)
    error = 0.5 * p[_I] * theta_dot * theta_dot + p[_MGL] * c - p[_MGL]
    signals[0] = error
    signals[1] = mode
    signals[2] = memory[1]
    if mode == 1.0:
        if p[_INSIDE] == 0.0:
            return 0.0
        return -(p[_K0] * theta + p[_K1] * theta_dot + p[_K2] * x + p[_K3] * x_dot) + p[_N] * reference
    push = 1.0 if theta_dot * c >= 0.0 else -1.0
    a = p[_KE] * error * push
    limit = p[_AMAX]
    if a > limit:
        a = limit
    elif a < -limit:
        a = -limit
    a = a - p[_KX] * (x - reference) - p[_KV] * x_dot
    s = math.sin(theta)
    theta_ddot = (p[_MGL] * s - p[_ML] * c * a) / p[_I]
    force = p[_M] * a + p[_ML] * c * theta_ddot - p[_ML] * theta_dot * theta_dot * s
    flim = p[_FLIM]
    if force > flim:
        force = flim
    elif force < -flim:
        force = -flim
    return force


def pack(params: CartPoleParams, *, k_energy: float, accel_limit: float, k_x: float, k_v: float,
         theta_catch: float, theta_release: float, force_limit: float = math.inf,
         K: Any = None, N: float = 0.0) -> np.ndarray:
    """``energy_step``'s parameters (``PARAMETERS``, float64) from the design model ``params``
    and the gains; ``K`` (4,) and ``N``: the LQR catch inside the step (None: another object's)."""
    inside = K is not None
    k = np.zeros(4) if K is None else np.asarray(K, dtype=float).ravel()
    if k.shape != (4,) or not np.all(np.isfinite(k)):
        raise ValueError(f"K must be 4 finite numbers, got {K!r}")
    values = [params.total_mass, params.first_moment, params.gravity_moment, params.pendulum_inertia,
              k_energy, accel_limit, k_x, k_v, theta_catch, theta_release, force_limit, 1.0 if inside else 0.0,
              *k.tolist(), float(N)]
    return np.array(values, dtype=np.float64)


class EnergyController(ControllerBase):
    """Energy pumping, a catch near the top and the fall back (module docstring).

    Args:
        params: the design model (nominal Table I: masses kg, length m, g m/s^2).
        k_energy: energy gain, m/s^2 per J (``x_ddot = k_E (E - E_up) ...``), > 0.
        accel_limit: saturation of the pumping acceleration, m/s^2, > 0.
        k_x: cart position gain of the track term, 1/s^2, >= 0.
        k_v: cart velocity gain of the track term, 1/s, >= 0.
        theta_catch: |theta| (rad) below which the catch takes over, in (0, pi).
        theta_release: |theta| (rad) above which a catch has failed, in (theta_catch, pi].
        catch: the catching controller: an ``ipmj.controllers.lqr.LQRController`` of the
            position law (its K and N run inside ``energy_step``) or any ``Controller``.
        force_limit: the pump's force saturation, N (inf: none; the plant clips anyway).
        control_period: s, the run's tick (the laws do not depend on it; declared).
    """

    name = "energy"
    signal_names = SIGNAL_NAMES

    def __init__(self, params: CartPoleParams, *, k_energy: float, accel_limit: float, k_x: float, k_v: float,
                 theta_catch: float, theta_release: float, catch: Any, force_limit: float = math.inf,
                 control_period: float = 0.001) -> None:
        from ipmj.controllers.lqr import LQRController

        k_energy = check_positive("k_energy", k_energy)
        accel_limit = check_positive("accel_limit", accel_limit)
        k_x, k_v = (_nonnegative(n, v) for n, v in (("k_x", k_x), ("k_v", k_v)))
        theta_catch = check_positive("theta_catch", theta_catch)
        theta_release = check_finite("theta_release", theta_release)
        if not theta_catch < math.pi:
            raise ValueError(f"theta_catch must be in (0, pi) rad, got {theta_catch!r}")
        if not theta_catch < theta_release <= math.pi:
            raise ValueError(f"theta_release must be in (theta_catch = {theta_catch!r}, pi] rad (hysteresis), "
                             f"got {theta_release!r}")
        if not (isinstance(force_limit, (int, float)) and force_limit > 0):
            raise ValueError(f"force_limit must be a positive number of N (inf: none), got {force_limit!r}")
        self.params = params
        self.gains = {"k_energy": k_energy, "accel_limit": accel_limit, "k_x": k_x, "k_v": k_v,
                      "theta_catch": theta_catch, "theta_release": theta_release}
        self.catch = catch
        self.force_limit = float(force_limit)
        self.control_period = float(check_positive("control_period", control_period))
        #: Whether the catch is an LQR that runs inside ``energy_step`` (and so natively).
        self.catch_inside = type(catch) is LQRController and catch.task_output == "position"
        lqr = {"K": catch.K, "N": catch.N} if self.catch_inside else {}
        self.parameters = pack(params, force_limit=self.force_limit, **self.gains, **lqr)
        self.memory = np.zeros(len(MEMORY))
        self._memory0 = self.memory.copy()
        self._signals = np.zeros(len(SIGNAL_NAMES))
        #: The native engine's step (``ipmj.gains.plugins``): set by ``ipmj.swingup`` where the catch
        #: runs inside it; None: the Python engine runs this object.
        self.compiled_step = None
        self.reset()

    def reset(self) -> None:
        self.memory[:] = self._memory0
        self._signals[:] = 0.0
        if not self.catch_inside:
            self.catch.reset()

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        before = self.memory[0]
        force = energy_step(self.parameters, self.memory, state, float(t), float(reference), self._signals)
        if self.catch_inside or self.memory[0] != CATCH:
            return float(force)
        if before != CATCH:
            self.catch.reset()  # a fresh catch: no integrator carried over from the last one
        return float(self.catch(t, state, reference))

    @property
    def mode(self) -> str:
        """``pump`` or ``catch``, after the last tick."""
        return "catch" if self.memory[0] == CATCH else "pump"

    def signals(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self._signals)

    def sample_times(self) -> tuple[float, ...]:
        own = (self.control_period,)
        declared = getattr(self.catch, "sample_times", None)
        return own + (tuple(declared()) if callable(declared) else ())

    def describe(self) -> dict:
        describe = getattr(self.catch, "describe", None)
        return {"name": self.name, **self.gains, "force_limit": self.force_limit,
                "catch": describe() if callable(describe) else {"name": getattr(self.catch, "name", "?")},
                "catch_inside": self.catch_inside}


def _nonnegative(name: str, value: float) -> float:
    value = check_finite(name, value)
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value

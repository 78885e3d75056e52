"""Sliding-mode control of the cart-pole with a boundary layer, and its step as a plain function.

The sliding variable is ``s = w . e`` with ``e`` the state's error from the reference state
(``[0, 0, r, 0]`` for a position, ``[0, 0, integral of r, r]`` for a velocity) and ``w`` the
left eigenvector of ``A - B K`` for its fastest pole, where ``K`` places the poles
``-bandwidth * POLE_PATTERN`` on the linearised plant (``ipmj.plant.equations.linearise``,
python-control's ``place``). Under ``u = -K e`` the sliding variable obeys ``s_dot = p s``
(``p`` that pole) and on ``s = 0`` the other three poles govern. The law adds the switching
term that drives ``s`` to zero against what the linear model leaves out::

    u = -K e - (eta / (w . B)) sat(s / phi)

with ``w`` scaled so that ``s`` is in rad/s (its pendulum-rate weight is 1): ``eta`` (rad/s^2)
is the reaching gain, the rate at which ``s`` is driven to zero outside the layer, and ``phi``
(rad/s) the boundary layer's half-width, inside which ``sat`` is linear: no chattering.

``sliding_mode_step`` is the law as a function of float64 arrays only (``parameters``,
``memory``, the measured state, the time, the reference, the signals it writes): the Python
object calls it, and its ``numba.njit`` twin is the object's ``compiled_step``, which the
native engine calls from MuJoCo's control callback (``ipmj.gains.plugins``: a compiled step).

    ipmj run --controller examples.sliding_mode:SlidingMode
"""

from __future__ import annotations

import control
import numba
import numpy as np

from ipmj.plant.equations import linearise
from ipmj.gains.plugins import Tunable

#: The poles' pattern, times ``-bandwidth`` (the last, fastest, is the sliding variable's).
POLE_PATTERN = np.array([1.0, 1.25, 1.5, 3.0])
#: Layout of ``parameters``: K (4), w (4), eta / (w . B), phi, velocity task (1.0) or not, dt.
K_, W_, GAIN, PHI, VELOCITY, DT = slice(0, 4), slice(4, 8), 8, 9, 10, 11


def sliding_mode_step(parameters: np.ndarray, memory: np.ndarray, state: np.ndarray, t: float,
                      reference: float, signals: np.ndarray) -> float:
    """One tick of the law: the force (N). ``memory[0]`` is the integral of a velocity
    reference (m); writes ``signals[0]`` = s and ``signals[1]`` = the reference position (m)."""
    if parameters[VELOCITY] > 0.5:
        x_ref, v_ref = memory[0], reference
        memory[0] += reference * parameters[DT]
    else:
        x_ref, v_ref = reference, 0.0
    e0, e1, e2, e3 = state[0], state[1], state[2] - x_ref, state[3] - v_ref
    s = parameters[4] * e0 + parameters[5] * e1 + parameters[6] * e2 + parameters[7] * e3
    ratio = s / parameters[PHI]
    sat = 1.0 if ratio > 1.0 else (-1.0 if ratio < -1.0 else ratio)
    signals[0] = s
    signals[1] = x_ref
    return -(parameters[0] * e0 + parameters[1] * e1 + parameters[2] * e2 + parameters[3] * e3) \
        - parameters[GAIN] * sat


#: The same law compiled: the native engine calls it from MuJoCo's control callback.
compiled_sliding_mode_step = numba.njit(sliding_mode_step)


class SlidingMode:
    """Sliding-mode control with a boundary layer (module docstring).

    Gains: ``bandwidth`` (rad/s), ``eta`` (rad/s^2, the reaching gain), ``phi`` (rad/s, the
    boundary layer's half-width); any left out take ``DEFAULTS``.
    """

    name = "sliding_mode"
    signal_names = ("sliding_variable", "reference_position")
    DEFAULTS = {"bandwidth": 4.0, "eta": 2.0, "phi": 0.05}
    tunable_parameters = (
        Tunable("bandwidth", 1.0, 30.0, default=DEFAULTS["bandwidth"]),
        Tunable("eta", 0.01, 100.0, default=DEFAULTS["eta"]),
        Tunable("phi", 0.001, 1.0, default=DEFAULTS["phi"]),
    )

    def __init__(self, *, task: str, configuration: str, params, control_period: float, gains) -> None:
        g = {**self.DEFAULTS, **gains}
        lin = linearise(params, configuration)
        poles = -g["bandwidth"] * POLE_PATTERN
        k = np.asarray(control.place(lin.A, lin.B, poles)).ravel()
        values, vectors = np.linalg.eig((lin.A - lin.B @ k.reshape(1, 4)).T)
        w = np.real(vectors[:, int(np.argmin(np.real(values)))])
        w = w / w[1]  # s in rad/s
        wb = float(w @ lin.B.ravel())
        self.parameters = np.array([*k, *w, g["eta"] / wb, g["phi"], float(task == "velocity"), control_period])
        self.memory = np.zeros(1)
        self._signals = np.zeros(2)
        self.compiled_step = compiled_sliding_mode_step  # ipmj.gains.plugins: the native engine runs it

    def reset(self) -> None:
        self.memory[:] = 0.0
        self._signals[:] = 0.0

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        return float(sliding_mode_step(self.parameters, self.memory, state, t, reference, self._signals))

    def signals(self) -> tuple[float, ...]:
        return (float(self._signals[0]), float(self._signals[1]))

"""The flat layout that the compiled callback reads: one place for every offset.

A controller becomes three arrays (``ipmj.loop.native.lower``):

- ``program`` (int64): ``[top kind, loop count, then LOOP_FIELDS entries per loop]``;
- ``parameters`` (float64): gains and settings, read only;
- ``memory`` (float64): the controller's internal state (integrators, adaptive parameters,
  filters), initialised to what ``reset()`` sets, advanced once per tick;

plus ``fuzzy`` (float64): the rule bases of the fuzzy loops (``FuzzyBlock``).

The run's context (``ipmj.loop.native.engine``) is one int64 array ``CTX_*`` (addresses, counters,
indices) and one float64 array ``CTXF_*`` (limits, the force that stopped a run). Nothing here
imports numba: the lowering and the tests use these numbers from plain Python.
"""

from __future__ import annotations

# --- the controller program -------------------------------------------------------------

#: Top-level kinds: ``u = -K x + N r``; ``u = -K (x - [0, 0, x_ref, r])``; a sum of loops.
TOP_LQR_POSITION = 0
TOP_LQR_VELOCITY = 1
TOP_LOOPS = 2
#: A plug-in's compiled step (``ipmj.gains.plugins``): ``program`` is ``[TOP_PLUGIN, 0, the address of
#: its C adapter (``ipmj.loop.native.steps``), its parameters' count, its memory's count, its
#: signals' count]``; ``parameters`` is ``[control period, its parameters...]`` and ``memory``
#: ``[the tick's index, its memory...]``: the kernel gives it ``t = index * period`` (the
#: Python engine's ``np.arange(n) * period``, bit for bit) and the blocks after the first entry.
TOP_PLUGIN = 3
PLUGIN_ADDRESS, PLUGIN_PARAMETERS, PLUGIN_MEMORY, PLUGIN_SIGNALS = 2, 3, 4, 5

#: Loop kinds.
LOOP_PID = 0
LOOP_ADAPTIVE = 1
LOOP_FUZZY = 2
LOOP_HYBRID = 3

#: Fields of one loop in ``program``, after the two header entries.
LOOP_FIELDS = 7
F_KIND = 0        # LOOP_*
F_OUTPUT = 1      # index into [theta, theta_dot, x, x_dot]
F_TRACKS = 2      # 1: gets the task's reference, 0: gets 0 (the angle loop)
F_DIRECT = 3      # 1: the loop is the whole controller (its own __call__, no sum)
F_PARAMETERS = 4  # offset of its block in ``parameters`` (the sign first, then the law's)
F_MEMORY = 5      # offset of its block in ``memory``
F_SIGNALS = 6     # first column of its signals in the internals row
HEADER = 2

# Parameter blocks (offsets inside a law's block) and their sizes.
LQR_K = 0          # 4 gains
LQR_N = 4
LQR_DT = 5
LQR_PARAMETERS = 6
LQR_MEMORY = 1     # x_ref

PID_KP, PID_KI, PID_KD, PID_DT, PID_ALPHA, PID_LIMIT = range(6)
PID_PARAMETERS = 6
PID_E, PID_INTEGRAL, PID_DERIVATIVE, PID_FIRST = range(4)
PID_MEMORY = 4
PID_SIGNALS = 3

(AD_KP, AD_KI, AD_KD, AD_DT, AD_ALPHA, AD_GAMMA_P, AD_GAMMA_I, AD_GAMMA_D, AD_GAMMA_FB, AD_LIMIT,
 AD_NORMALISED, AD_NORM_CONSTANT, AD_FILTERED) = range(13)
AD_MODEL = 13      # the reference model: a11 a12 a21 a22 b1 b2
AD_FILTER = 19     # the output filter: the same six
AD_PARAMETERS = 25
(AD_THETA1, AD_THETA2, AD_THETA3, AD_THETA_FB, AD_INTEGRAL, AD_DERIVATIVE, AD_LAMBDA3, AD_FIRST,
 AD_MODEL_X1, AD_MODEL_X2, AD_FILTER_X1, AD_FILTER_X2, AD_MODEL_OUTPUT, AD_MODEL_ERROR,
 AD_FEEDBACK) = range(15)
AD_MEMORY = 15
AD_SIGNALS = 7

FZ_KP, FZ_KI, FZ_KD, FZ_T, FZ_PI_SCALE, FZ_DE_SCALE, FZ_OUTPUT_SCALE, FZ_SIGN, FZ_BLOCK = range(9)
FZ_PARAMETERS = 9
FZ_INTEGRAL, FZ_PREVIOUS, FZ_HAS_PREVIOUS = range(3)
FZ_SCRATCH = 3     # the cuts of the output terms follow (one per output term)
FZ_MEMORY_BASE = 3
FZ_SIGNALS = 3

# --- a fuzzy rule base in ``fuzzy`` (all numbers as float64, counts and indices exact) ----
# [n_pi, n_de, n_out, n_cores, n_grid, grid scale ((n_grid - 1) / span: a first guess of a
#  node's index, the search itself is exact), then: pi partition, de partition, out partition,
#  cores (term, low, high) x n_cores, table n_pi x n_de, grid n_grid]; a partition of n
#  terms is [low, high, overlap low (n-1), overlap high (n-1), overlap width (n-1)].
FB_N_PI, FB_N_DE, FB_N_OUT, FB_N_CORES, FB_N_GRID, FB_GRID_SCALE = range(6)
FB_HEADER = 6

# --- the run's context --------------------------------------------------------------------
(CTX_DATA, CTX_QPOS, CTX_QVEL, CTX_CTRL, CTX_STEP_COUNTER, CTX_START, CTX_STEPS, CTX_TICKS,
 CTX_NEXT, CTX_STOP, CTX_IQ, CTX_IX, CTX_DQ, CTX_DX, CTX_REFERENCE, CTX_DISTURBANCE, CTX_STATE,
 CTX_COMMANDED, CTX_APPLIED, CTX_INTERNALS, CTX_WIDTH, CTX_PROGRAM, CTX_PROGRAM_SIZE,
 CTX_PARAMETERS, CTX_PARAMETERS_SIZE, CTX_MEMORY, CTX_MEMORY_SIZE, CTX_FUZZY, CTX_FUZZY_SIZE,
 CTX_FLOATS, CTX_SATURATES, CTX_EVALUATIONS, CTX_SENSING, CTX_MEASURED, CTX_NOISE, CTX_DELAY) = range(36)
CTX_SIZE = 36
# CTX_SENSING: 1 where a sensor model is active (``ipmj.plant.sensors``); CTX_MEASURED: the (ticks, 4)
# measured records; CTX_NOISE: the (ticks, 4) pre-sampled noise, 0 for none; CTX_DELAY: ticks.
CTXF_OFFSET, CTXF_ANGLE_LIMIT, CTXF_TRACK_LIMIT, CTXF_FORCE_LIMIT, CTXF_STOP_FORCE = range(5)
CTXF_QUANTIZATION = 5  # 4 resolutions, one per state channel (0: none)
CTXF_SIZE = 9

#: Why a run stopped (``CTX_STOP``); 0 while it runs.
STOP_NONE = 0
STOP_NONFINITE_STATE = 1
STOP_ANGLE = 2
STOP_TRACK = 3
STOP_NONFINITE_FORCE = 4

"""ipmj: a MuJoCo cart-pole testbed.

Reproduces, on MuJoCo physics, "Hybrid Fuzzy Control of Nonlinear Inverted Pendulum System"
(Isa, Hamza, Muhammad) and reports where its claims hold.
"""

import os as _os

# Offscreen rendering goes through EGL (Mesa's software EGL where there is no GPU). It must
# be chosen before mujoco or dm_control is first imported, or dm_control probes GLFW/X11.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

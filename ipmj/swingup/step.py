"""The native engine's step of the energy controller: ``ipmj.controllers.energy.energy_step``
itself, compiled by numba with the native engine's options (``ipmj.loop.native.compiling``: no
fastmath, so every operation rounds as CPython's does, cached on disk)."""

from __future__ import annotations

from ipmj.controllers.energy import energy_step as _law
from ipmj.loop.native.compiling import njit

__all__ = ["energy_step"]

#: ``energy_step`` compiled (the plug-in contract's ``compiled_step``).
energy_step = njit(_law)

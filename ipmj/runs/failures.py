"""Which failures of a run are the environment's, not the run's.

A run that fails on its own (a law's ``ValueError``, a plug-in refusing its gains) is a
result: an error row, an infeasible tuning cost. A failure of the environment (a missing file,
a full disk, no memory, a plug-in that cannot be loaded here) is raised instead, so that a
resumed job never counts it as done. Used by the reproduction, the sweeps and the tuning cost.
"""

from __future__ import annotations

from ipmj.gains.plugins import PluginError, load as load_plugin

__all__ = ["environment_failure"]


def environment_failure(exc: BaseException, controller: str) -> bool:
    """Whether ``exc``, raised building or running a run of ``controller``, is a failure of the
    environment rather than of the run: an ``OSError`` (a missing file, a full disk), a
    ``MemoryError``, or a ``PluginError`` of a plug-in that cannot be loaded here at all (its
    ``load`` fails again). Such a failure is raised, never made a result (a reproduction's, a
    sweep's row, a tuning cost): a resume must not count it as done. A plug-in that loads but
    refuses its gains or the run's options fails the run alone, as a law's ``ValueError`` does."""
    if isinstance(exc, (OSError, MemoryError)):
        return True
    if isinstance(exc, PluginError):
        try:
            load_plugin(controller)
        except PluginError:
            return True
    return False

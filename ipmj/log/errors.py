"""Why a run log cannot be read: the errors of ``ipmj.log``."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # only for the annotation: ipmj.loop.simulation is imported by every reader anyway
    from ipmj.loop.simulation import Run

__all__ = ["LogError", "LogFormatError", "LogCorruptError", "IncompleteLogError", "UnsafeModelError"]


class LogError(ValueError):
    """A log that cannot be read as a complete ipmj run log."""


class LogFormatError(LogError):
    """Not an MCAP file, or not an ipmj run log."""


class UnsafeModelError(LogFormatError):
    """The log's ``model.xml`` reaches outside itself (an include, a file, a plugin, a path,
    a DOCTYPE) or is not well-formed XML: it is never compiled."""


class LogCorruptError(LogError):
    """A complete record whose content is wrong: CRC mismatch, undecodable chunk, bad layout."""


class IncompleteLogError(LogError):
    """The log ends early (its writer was killed, or closed before the run ended).

    Attributes:
        partial_run: the complete ticks read from it (status ``"incomplete"``), or None if it
            holds no complete tick.
        detail: where and why it ends.
    """

    def __init__(self, message: str, *, partial_run: Run | None, detail: str) -> None:
        super().__init__(message)
        self.partial_run = partial_run
        self.detail = detail

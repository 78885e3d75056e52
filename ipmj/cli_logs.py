"""Sub-commands for run logs and videos: ``ipmj log``, ``ipmj replay``, ``ipmj video``."""


def register(sub) -> None:
    """Add this module's sub-commands to the ``ipmj`` parser."""

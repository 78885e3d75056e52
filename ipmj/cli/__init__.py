"""The ``ipmj`` command line (console script ``ipmj = "ipmj.cli:main"``).

``options``: option types (with their bounds) and shared checks; ``assess``, ``runs`` (run,
tune), ``logs`` (log, video, replay), ``reproduce`` (reproduce and the table scripts'
``table_main``): the sub-commands; ``command``: the parser and ``main``; ``faults``: how a
command ends on signals, system errors and closed pipes; ``gl``: OpenGL only for rendering.

The top floor: it may import every package; nothing imports it.
"""

from ipmj.cli.command import build_parser, main

__all__ = ["main", "build_parser"]

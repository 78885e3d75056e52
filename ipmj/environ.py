"""One environment variable set within a block and restored after it.

How ipmj hands a setting to the worker processes started in a block (they inherit the
environment): the tuned-gains file (``ipmj.gains.sets.gains_file``), a plant file
(``ipmj.plant.files.plant_file``), no OpenGL (``ipmj.cli.gl.gl_off``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

__all__ = ["environment_variable"]


@contextlib.contextmanager
def environment_variable(name: str, value: str) -> Iterator[None]:
    """``os.environ[name] = value`` within the block; afterwards its earlier value, or unset."""
    saved = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = saved

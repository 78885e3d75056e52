"""Plant files: a plant's parameters as JSON, for ``--plant FILE``.

A plant file is a JSON object whose ``params`` object (or, without one, the object itself)
holds fields of ``ipmj.plant.parameters.CartPoleParams`` by name (``M``, ``m``, ``l`` ...; missing ones
take Table I's values); the other top-level entries (a name, how it was identified, the data's
hash, the command) are kept as they are and not read. ``load_plant`` refuses, in one line,
anything else: a file that cannot be read, text that is not JSON, a field that is unknown or
out of range.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ipmj import settings as job_settings
from ipmj.plant.parameters import CartPoleParams

__all__ = ["load_plant", "plant_name", "PLANT_ENV", "plant_file", "active_plant", "BODY"]

#: The environment variable through which a run (and the workers of a reproduction) meets a
#: plant file's plant in place of Table I (``plant_file``).
PLANT_ENV = job_settings.ENVIRONMENT["plant_file"]
#: The fields of a plant file that make its body (the scenario's plant options are the rest).
BODY = ("M", "m", "l", "g", "bob_inertia")


def _data(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"cannot read plant file {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ValueError(f"plant file {path} is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"plant file {path} must hold a JSON object, got {type(data).__name__}")
    return data


def load_plant(path: str | Path) -> CartPoleParams:
    """The parameters of the plant file at ``path``; ``ValueError`` in one line otherwise."""
    data = _data(Path(path))
    params = data.get("params", data if "params" not in data else None)
    if not isinstance(params, dict):
        raise ValueError(f"plant file {path}: params must be an object of CartPoleParams fields")
    if params is data:
        params = {k: v for k, v in data.items() if k not in ("name", "command", "description")}
    try:
        return CartPoleParams.from_mapping(params)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"plant file {path}: {exc}") from None


def plant_name(path: str | Path) -> str:
    """The plant's name: its file's ``name`` entry, else the file's stem."""
    data = _data(Path(path))
    name = data.get("name")
    return str(name) if isinstance(name, str) and name else Path(path).stem


@contextlib.contextmanager
def plant_file(path: str | os.PathLike | None) -> Iterator[None]:
    """Within the block (and in its workers: the job's settings travel to them,
    ``ipmj.settings.JobSettings.plant_file``) every scenario's run meets the plant of ``path``
    (``ipmj.runs.scenario``); None: no change. ``ValueError`` at once if the file fails validation."""
    if path is None:
        yield
        return
    load_plant(path)
    with job_settings.using(plant_file=str(Path(path).resolve())):
        yield


def active_plant() -> tuple[CartPoleParams, str, str] | None:
    """The plant of ``plant_file``'s block: (parameters, name, path), or None outside one."""
    path = job_settings.current().plant_file
    if not path:
        return None
    stat = os.stat(path)
    return _cached(path, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=8)
def _cached(path: str, mtime: int, size: int) -> tuple[CartPoleParams, str, str]:
    return load_plant(path), plant_name(path), path

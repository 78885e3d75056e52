"""Files written whole (ipmj.files): a failed or interrupted writer leaves the old file or
none, never a part; concurrent writers never share a temporary file."""

from __future__ import annotations

import json
import multiprocessing
import os
from pathlib import Path

import pytest

from ipmj import files


def test_complete_write_replaces_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    files.write_json(target, {"a": 1})
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_failed_write_keeps_the_old_file_and_cleans_up(tmp_path, exc):
    target = tmp_path / "report.md"
    target.write_text("old report")
    with pytest.raises(type(exc)):
        with files.atomic_open(target) as f:
            f.write("half a new rep")
            raise exc
    assert target.read_text() == "old report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def test_failed_first_write_leaves_nothing(tmp_path):
    with pytest.raises(ValueError):  # NaN is not JSON: refused before anything is renamed
        files.write_json(tmp_path / "x.json", {"v": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_for_libraries_that_take_a_name(tmp_path):
    target = tmp_path / "fig.bin"
    with files.atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".") and tmp.name.endswith(files.PARTIAL_SUFFIX)
        tmp.write_bytes(b"\x00" * 10)
        assert not target.exists()  # nothing visible under the real name until the end
    assert target.read_bytes() == b"\x00" * 10


def test_unwritable_folder_is_an_oserror(tmp_path):
    with pytest.raises(OSError):
        files.write_text(tmp_path / "missing" / "x.txt", "x")


def _writer(args):
    path, k = args
    text = f"{k}\n" * 20000  # large enough that interleaved writes would show
    for _ in range(5):
        files.write_text(path, text)
    return k


def test_concurrent_writers_each_leave_a_whole_file(tmp_path):
    target = tmp_path / "shared.txt"
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_writer, [(str(target), k) for k in range(4)])
    lines = target.read_text().splitlines()
    assert len(lines) == 20000 and len(set(lines)) == 1  # one writer's whole file
    assert [p.name for p in tmp_path.iterdir()] == ["shared.txt"]


def test_remove_partials_spares_live_writers(tmp_path):
    dead = tmp_path / f".a.mcap.{2**22 + 12345}-abcd{files.PARTIAL_SUFFIX}"  # no such pid
    alive = tmp_path / f".b.mcap.{os.getpid()}-abcd{files.PARTIAL_SUFFIX}"
    other = tmp_path / "c.partial"  # not ipmj's pattern
    for p in (dead, alive, other):
        p.write_text("x")
    assert files.remove_partials(tmp_path) == [dead]
    assert alive.exists() and other.exists() and not dead.exists()

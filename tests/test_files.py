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


#: A process id no process has (above Linux's largest).
DEAD_PID = 2**22 + 12345


def test_a_temporary_names_its_machine_and_process(tmp_path):
    with files.atomic_path(tmp_path / "results.csv") as tmp:
        m = files.PARTIAL_NAME.match(tmp.name)
        assert m is not None and (m["name"], m["host"], int(m["pid"])) == ("results.csv", files.host_tag(), os.getpid())
        tmp.write_text("rows")
    with files.staged_folder(tmp_path / "out", ["a"]) as stage:
        m = files.PARTIAL_NAME.match(stage.name)
        assert m is not None and (m["name"], m["host"], int(m["pid"])) == ("staging", files.host_tag(), os.getpid())


@pytest.mark.parametrize("hostname,tag", [("node-1", "node-1"), ("node_1.cluster.example", "node-1-cluster-example"),
                                          ("", "host"), ("..", "host"), ("ü" * 3 + "x", "x"), ("a" * 300, "a" * 63)])
def test_the_machine_in_a_temporary_s_name_is_the_host_name_in_safe_characters(monkeypatch, hostname, tag):
    monkeypatch.setattr("socket.gethostname", lambda: hostname)
    assert files.host_tag() == tag
    assert files.PARTIAL_NAME.match(f".a.csv.{tag}-12-0badcafe.partial")["host"] == tag


def test_remove_partials_leaves_another_machine_s_temporaries_alone(tmp_path):
    # A folder shared by the nodes of a cluster: a process id says nothing of another node's
    # writer, so its temporary is never removed here; this machine's are, once their process
    # is gone. An older ipmj's names (no machine) count as this machine's.
    here = files.host_tag()
    names = {"theirs": f".a.csv.not-{here}-{DEAD_PID}-0badcafe.partial",
             "mine, gone": f".b.csv.{here}-{DEAD_PID}-0badcafe.partial",
             "mine, at work": f".c.csv.{here}-{os.getpid()}-0badcafe.partial",
             "old, gone": f".d.csv.{DEAD_PID}-0badcafe.partial",
             "old, at work": f".e.csv.{os.getpid()}-0badcafe.partial"}
    for name in names.values():
        (tmp_path / name).write_text("x")
    assert sorted(p.name for p in files.remove_partials(tmp_path)) == sorted([names["mine, gone"], names["old, gone"]])
    assert sorted(p.name for p in tmp_path.iterdir()) == \
        sorted([names["theirs"], names["mine, at work"], names["old, at work"]])


def test_a_staging_folder_of_another_machine_is_left_alone(tmp_path):
    out = tmp_path / "out"
    theirs = out / f".staging.not-{files.host_tag()}-{DEAD_PID}-0badcafe.partial"
    mine = out / f".staging.{files.host_tag()}-{DEAD_PID}-0badcafe.partial"
    for d in (theirs, mine):
        (d / "logs").mkdir(parents=True)
    with files.staged_folder(out, ["REPORT.md"]) as stage:
        (stage / "REPORT.md").write_text("new")
    assert theirs.is_dir() and not mine.exists() and (out / "REPORT.md").read_text() == "new"


@pytest.mark.parametrize("temporary", [".run.mcap.node-7-1234-0badcafe.partial", ".run.mcap.1234-0badcafe.partial"])
def test_an_error_on_a_temporary_names_the_file_it_becomes(temporary):
    from ipmj.cli.faults import describe_os_error

    exc = PermissionError(13, "Permission denied", f"/data/out/{temporary}")
    assert describe_os_error(exc) == "Permission denied: /data/out/run.mcap"


# --- staged_folder: a set of files replaced whole -------------------------------------------

ENTRIES = ("REPORT.md", "results.json", "figures", "logs")


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path below ``folder``: file -> its bytes, folder -> None."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


@pytest.fixture
def old_folder(tmp_path) -> Path:
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "logs").mkdir()
    (out / "REPORT.md").write_text("old report: a.png b.png run.mcap")
    (out / "results.json").write_text('{"old": true}')
    (out / "figures" / "a.png").write_text("old a")
    (out / "figures" / "b.png").write_text("old b")
    (out / "logs" / "run.mcap").write_text("old log")
    (out / "notes.txt").write_text("the user's own file")
    return out


def test_staged_folder_replaces_the_entries_whole_and_keeps_the_rest(old_folder):
    with files.staged_folder(old_folder, ENTRIES, last="REPORT.md") as stage:
        assert stage.parent == old_folder and stage.name.startswith(".staging.") and list(stage.iterdir()) == []
        (stage / "figures").mkdir()
        (stage / "figures" / "a.png").write_text("new a")
        (stage / "results.json").write_text('{"new": true}')
        (stage / "REPORT.md").write_text("new report: a.png")
        assert (old_folder / "REPORT.md").read_text().startswith("old")  # nothing visible before the end
    # b.png and logs/ belong to the old set only: gone; notes.txt is not an entry: kept.
    assert _tree(old_folder) == {"REPORT.md": b"new report: a.png", "figures": None, "figures/a.png": b"new a",
                                 "notes.txt": b"the user's own file", "results.json": b'{"new": true}'}


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_staged_folder_interrupted_leaves_the_folder_as_it_was(old_folder, exc):
    before = _tree(old_folder)
    with pytest.raises(type(exc)):
        with files.staged_folder(old_folder, ENTRIES, last="REPORT.md") as stage:
            (stage / "REPORT.md").write_text("new report")
            (stage / "logs").mkdir()
            raise exc
    assert _tree(old_folder) == before


def test_staged_folder_refuses_an_entry_it_was_not_told_of(old_folder):
    before = _tree(old_folder)
    with pytest.raises(ValueError, match=r"staged entries \['notes.txt'\] are not among"):
        with files.staged_folder(old_folder, ENTRIES) as stage:
            (stage / "notes.txt").write_text("would replace the user's file")
    assert _tree(old_folder) == before


def test_staged_folder_puts_the_last_entry_away_first_and_back_last(old_folder, monkeypatch):
    moves: list[tuple[str, str]] = []
    real = os.replace

    def recording(src, dst):
        moves.append((Path(src).relative_to(old_folder).parts[-1], Path(dst).relative_to(old_folder).parts[0]))
        real(src, dst)

    monkeypatch.setattr(os, "replace", recording)
    with files.staged_folder(old_folder, ENTRIES, last="REPORT.md") as stage:
        (stage / "REPORT.md").write_text("new")
        (stage / "results.json").write_text("{}")
    assert moves[0][0] == "REPORT.md" and moves[0][1].startswith(".replaced.")  # the old report goes first
    assert moves[-1] == ("REPORT.md", "REPORT.md")  # the new one comes last
    assert len(moves) == 5  # old report aside; results.json over the old; figures/, logs/ aside; new report


def test_a_signal_during_the_swap_waits_until_it_is_done(old_folder, monkeypatch):
    import signal

    real = os.replace
    sent = []

    def interrupted_replace(src, dst):
        if not sent:
            sent.append(os.kill(os.getpid(), signal.SIGINT))  # a Ctrl-C as the swap begins
        real(src, dst)

    monkeypatch.setattr(os, "replace", interrupted_replace)
    # Python's own Ctrl-C handler, as in a terminal: a runner started in the background of a
    # non-interactive shell inherits SIGINT ignored, and Python then installs none.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _interrupted_swap(old_folder)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert sent  # the signal came mid-swap, and acted only after it:
    assert _tree(old_folder) == {"REPORT.md": b"new", "notes.txt": b"the user's own file", "results.json": b"{}"}


def _interrupted_swap(old_folder) -> None:
    with pytest.raises(KeyboardInterrupt):
        with files.staged_folder(old_folder, ENTRIES, last="REPORT.md") as stage:
            (stage / "REPORT.md").write_text("new")
            (stage / "results.json").write_text("{}")


def test_staged_folder_sweeps_what_killed_writers_left(old_folder):
    dead_pid = 2**22 + 12345  # no such pid
    dead = [old_folder / f".staging.{dead_pid}-abcd{files.PARTIAL_SUFFIX}",
            old_folder / f".replaced.{dead_pid}-abcd{files.PARTIAL_SUFFIX}"]
    alive = old_folder / f".staging.{os.getppid()}-abcd{files.PARTIAL_SUFFIX}"  # another writer at work
    for d in (*dead, alive):
        (d / "logs").mkdir(parents=True)
        (d / "logs" / "x.mcap").write_text("x")
    with files.staged_folder(old_folder, ENTRIES) as stage:
        assert not any(d.exists() for d in dead) and alive.is_dir()
        (stage / "REPORT.md").write_text("new")
    assert not stage.exists() and alive.is_dir()

"""How ``ipmj`` commands end under faults (issue 11): SIGINT and SIGTERM (one line, 130/143, no
worker left, nothing partial), a full disk and a folder made read-only mid-run (one line,
status 1, nothing partial), a closed pipe (quiet, 141), concurrent runs into one folder."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import ipmj
from ipmj import log
from ipmj.cli import main
from ipmj.cli.faults import describe_os_error
from ipmj.runs.scenario import Scenario

ROOT = Path(ipmj.__file__).resolve().parent.parent


def _env(**extra: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **extra}
    env.pop("IPMJ_TUNED_GAINS", None)
    return env


def _default_signals() -> None:
    """In the child, before ``exec``: SIGINT and SIGTERM at their defaults. A process started
    with a signal ignored keeps it ignored (Python then installs no KeyboardInterrupt handler),
    and a test runner started in the background of a non-interactive shell, as CI scripts
    start it, ignores SIGINT: the commands under test must start as a terminal starts them."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _ipmj(*args: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ipmj.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals, **popen)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _signal_mask(pid: int, field: str) -> int:
    """``SigIgn`` or ``SigCgt`` of ``/proc/PID/status``: the signals the process ignores or catches."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1], 16)
    raise AssertionError(f"no {field} in /proc/{pid}/status")


def _has(mask: int, sig: int) -> bool:
    return bool(mask >> (sig - 1) & 1)


def _cpu_seconds(pid: int) -> float:
    """User and system CPU time the process has used (progress, whatever the machine's load)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: Upper bound of every wait for an event below: it only guards against a hang (the events
#: come in seconds; on a slow, loaded machine in tens of seconds).
HANG = 300.0


def _wait_until(p: subprocess.Popen, done, what: str, timeout: float = HANG):
    """Poll ``done()`` until it gives something true (returned); the command must still run."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if p.poll() is not None:
            stdout, stderr = p.communicate()
            raise AssertionError(f"the command ended ({p.returncode}) before {what}: {stderr[-2000:]}")
        got = done()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"not {what} within {timeout:g} s")


def _wait_for_workers(p: subprocess.Popen, n: int) -> list[int]:
    """The pool's worker processes (``spawn_main``) once ``n`` of them have started up: each
    ignores SIGINT (the pool's initializer has run). A Ctrl-C sent before that meets a worker
    still importing, with Python's own SIGINT handler (a traceback): the start-up is seconds
    on a loaded machine, so the tests wait for the workers, not for a number of seconds."""

    def started() -> list[int]:
        workers = []
        for c in _children(p.pid):
            try:
                if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes() and \
                        _has(_signal_mask(c, "SigIgn"), signal.SIGINT):
                    workers.append(c)
            except OSError:  # a child that just ended
                pass
        return workers if len(workers) >= n else []

    return _wait_until(p, started, f"{n} workers ignored SIGINT")


def _wait_for_staged_log(p: subprocess.Popen, out: Path) -> None:
    """Until a run's log is in the reproduction's staging folder: the workers are at work."""
    _wait_until(p, lambda: list(out.glob(".staging.*/logs/*.mcap")), "a run's log was staged")


def _all_gone(pids: list[int], timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.1)
    return False


def _partials(folder: Path) -> list[Path]:
    return list(folder.rglob("*.partial"))


def test_sigint_on_reproduce_ends_workers_and_leaves_nothing_partial(tmp_path):
    # Under an unusable MUJOCO_GL too: neither the command nor its workers may load GL.
    out = tmp_path / "repro"
    # Every table: far more work than the test waits for, whatever the machine's speed.
    p = _ipmj("reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress", env=_env(MUJOCO_GL="bogus"))
    workers = _wait_for_workers(p, 2)
    _wait_for_staged_log(p, out)  # the workers at work on their runs
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=HANG)
    assert (p.returncode, stderr) == (130, "ipmj reproduce: interrupted\n"), stderr
    assert _all_gone(workers), "worker processes outlived the command"
    assert not _partials(out) and not (out / "results.json").exists()


def test_a_ctrl_c_while_the_workers_start_is_the_parent_s_one_line(tmp_path):
    # The Ctrl-C as soon as a worker exists: it is still importing (seconds of numpy, mujoco,
    # ipmj), before its initializer ignores SIGINT. It starts with SIGINT blocked, so the
    # signal reaches the parent alone: one line, and no worker's KeyboardInterrupt traceback.
    out = tmp_path / "repro"
    p = _ipmj("reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress", env=_env(),
              start_new_session=True)

    def a_worker() -> list[int]:
        found = []
        for c in _children(p.pid):
            try:
                if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes():
                    found.append(c)
            except OSError:
                pass
        return found

    workers = _wait_until(p, a_worker, "a worker was spawned")
    for w in workers:  # from its first moment on, SIGINT cannot act in it
        with contextlib.suppress(OSError):
            assert _has(_signal_mask(w, "SigBlk"), signal.SIGINT) or _has(_signal_mask(w, "SigIgn"), signal.SIGINT)
    os.killpg(p.pid, signal.SIGINT)
    stdout, stderr = p.communicate(timeout=HANG)
    assert (p.returncode, stderr) == (130, "ipmj reproduce: interrupted\n"), stderr
    assert _all_gone(workers)


def test_a_ctrl_c_while_the_pool_starts_acts_once_every_worker_has_started(monkeypatch):
    # The race behind the test above, made certain: the Ctrl-C comes in the middle of starting
    # the workers (as the parent writes a worker's start-up data). It must wait until the pool
    # has started (a worker cut off mid-write dies printing an EOFError traceback), then act,
    # and the pool it started is ended, not left behind.

    from ipmj.runs import backends

    events: list[str] = []

    def a_thread_takes_the_ctrl_c():
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        signal.raise_signal(signal.SIGINT)

    class Pool:
        def __init__(self, jobs, initializer=None):
            events.append("starting")
            # A Ctrl-C to the process goes to a thread that does not block it (the parent's
            # own, or a library's), and Python's handler then runs in the main thread.
            t = threading.Thread(target=a_thread_takes_the_ctrl_c)
            t.start()
            t.join()
            events.append("started")

        def terminate(self):
            events.append("terminated")

    monkeypatch.setattr(backends, "SpawnPool", Pool)
    with pytest.raises(KeyboardInterrupt):
        backends.spawn_pool(2)
    assert events == ["starting", "started", "terminated"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is back


@pytest.fixture(scope="module")
def small_reproduction(tmp_path_factory) -> Path:
    """A finished reproduction of Table IV (quick), logs of every run: what a rerun must keep."""
    out = tmp_path_factory.mktemp("small") / "repro"
    assert main(["reproduce", "--quick", "--tables", "IV", "--jobs", "1", "--logs", "all", "--no-progress",
                 "--out", str(out)]) == 0
    return out


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path below ``folder``: file -> its bytes, folder -> None."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def test_ctrl_c_on_reproduce_reaches_the_whole_group_and_leaves_the_old_report(small_reproduction, tmp_path):
    import shutil

    out = tmp_path / "repro"
    shutil.copytree(small_reproduction, out)
    before = _tree(out)
    assert {"REPORT.md", "results.json", "logs", "figures", "tables"} <= set(before)
    p = _ipmj("reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress", env=_env(),
              start_new_session=True)
    workers = _wait_for_workers(p, 2)
    _wait_for_staged_log(p, out)  # runs done, logs staged
    os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the workers get it too, and ignore it
    stdout, stderr = p.communicate(timeout=HANG)
    assert (p.returncode, stderr) == (130, "ipmj reproduce: interrupted\n"), stderr
    assert _all_gone(workers)
    assert _tree(out) == before  # the old report, its figures and logs byte for byte; nothing staged left


def test_a_killed_reproduction_leaves_its_staging_to_the_next(small_reproduction, tmp_path):
    import shutil

    out = tmp_path / "repro"
    shutil.copytree(small_reproduction, out)
    before = _tree(out)
    p = _ipmj("reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress", env=_env(),
              start_new_session=True)
    _wait_for_workers(p, 2)
    _wait_for_staged_log(p, out)
    os.killpg(p.pid, signal.SIGKILL)  # no clean-up at all
    p.communicate(timeout=HANG)
    staging = list(out.glob(".staging.*.partial"))
    assert len(staging) == 1 and {k: v for k, v in _tree(out).items() if not k.startswith(".staging.")} == before
    assert main(["reproduce", "--quick", "--tables", "IV", "--jobs", "1", "--no-progress", "--out", str(out)]) == 0
    assert not staging[0].exists() and not _partials(out)


def test_sigterm_on_run_is_143_and_writes_nothing(tmp_path):
    # --engine python: the loop returns to Python every tick, so the signal is acted on at once.
    p = _ipmj("run", "--controller", "lqr", "--gains", "paper", "--duration", "600", "--engine", "python",
              "--out", str(tmp_path), env=_env())
    # Sent once the command catches SIGTERM and has done 2 s of CPU work, not after a number
    # of seconds: under load the start-up alone can take longer, and SIGTERM before the
    # handler kills with no message (-15). 2 s is about 1 s into the loop here (the start-up
    # takes 0.9 s, the 600 s loop about 10 s): inside the run, on a faster or slower machine.
    _wait_until(p, lambda: _has(_signal_mask(p.pid, "SigCgt"), signal.SIGTERM) and _cpu_seconds(p.pid) >= 2.0,
                "the run was under way")
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=HANG)
    assert (p.returncode, stderr, stdout) == (143, "ipmj run: terminated\n", "")
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_on_tune_reaches_the_whole_group_and_only_the_parent_acts(tmp_path):
    out = tmp_path / "gains.json"
    # A budget no machine spends before the signal: a search that ended would print its line
    # to stderr (and a tune that ended would write the file).
    p = _ipmj("tune", "--controllers", "pid", "--configurations", "hanging", "upright", "--tasks", "position",
              "--budget", "20000", "--jobs", "2", "--out", str(out), env=_env(), start_new_session=True)
    workers = _wait_for_workers(p, 2)
    # Then at work: each worker has used CPU beyond its start-up.
    started = {w: _cpu_seconds(w) for w in workers}
    _wait_until(p, lambda: all(_cpu_seconds(w) >= started[w] + 0.2 for w in workers), "the workers were at work")
    os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: every process of the group
    stdout, stderr = p.communicate(timeout=HANG)
    assert (p.returncode, stderr) == (130, "ipmj tune: interrupted\n"), stderr
    assert _all_gone(workers)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [["assess"], ["assess", "--json"]])
def test_a_closed_pipe_ends_quietly_with_141(args):
    # The reader is gone before the command starts, as `ipmj assess | true`: closed here after
    # the command had started, a reader the test let go late (a loaded machine) would have
    # taken the whole output, and the command would end with 0.
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        p = subprocess.Popen([sys.executable, "-m", "ipmj.cli", *args], stdout=write_end, stderr=subprocess.PIPE,
                             text=True, env=_env())
    finally:
        os.close(write_end)
    stderr = p.stderr.read()
    assert p.wait(timeout=HANG) == 141 and stderr == ""


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs (a full disk after one short log); skipped where mounting is refused."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN): {done.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_full_disk_is_one_line_and_leaves_nothing(small_tmpfs):
    p = _ipmj("run", "--controller", "pid", "--gains", "paper", "--duration", "2", "--out", str(small_tmpfs),
              env=_env())
    stdout, stderr = p.communicate(timeout=HANG)
    assert p.returncode == 1 and stderr == f"ipmj run: error: No space left on device: {small_tmpfs}\n"
    assert list(small_tmpfs.iterdir()) == []


def test_a_folder_made_read_only_mid_run_is_one_line_and_leaves_nothing(small_tmpfs, monkeypatch, capsys):
    import ipmj.runs.scenario

    real = ipmj.runs.scenario.run_scenario

    def run_then_remount(*args, **kwargs):
        run = real(*args, **kwargs)
        subprocess.run(["mount", "-o", "remount,ro", str(small_tmpfs)], check=True)
        return run

    monkeypatch.setattr(ipmj.runs.scenario, "run_scenario", run_then_remount)
    assert main(["run", "--controller", "pid", "--gains", "paper", "--duration", "0.1", "--out", str(small_tmpfs)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("ipmj run: error: Read-only file system: ") and err.count("\n") == 1
    assert ".partial" not in err and str(small_tmpfs) in err
    assert list(small_tmpfs.iterdir()) == []


def test_a_failed_write_is_one_line_and_leaves_nothing_partial(tmp_path, monkeypatch, capsys):
    # Wherever a tmpfs cannot be mounted: the log writer fails part-way as on a full disk.
    def full_disk(run, path, **kwargs):
        Path(path).write_bytes(b"\x89MCAP0\r\n" + bytes(1000))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(log, "write", full_disk)
    assert main(["run", "--controller", "pid", "--gains", "paper", "--duration", "0.1", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().err == f"ipmj run: error: No space left on device: {tmp_path}\n"
    assert list(tmp_path.iterdir()) == []


def test_os_errors_name_the_file_not_its_temporary():
    exc = PermissionError(errno.EACCES, "Permission denied", "/data/out/.run.mcap.1234-0badcafe.partial")
    assert describe_os_error(exc) == "Permission denied: /data/out/run.mcap"
    assert describe_os_error(OSError(errno.EROFS, "Read-only file system", "a\nb")) == "Read-only file system: a\\nb"


def test_concurrent_runs_into_one_folder_keep_each_others_files_whole(tmp_path):
    cases = [("0", "0.5"), ("1", "0.25"), ("0", "0.5")]  # the last one races the first for its files
    procs = [_ipmj("run", "--controller", "pid", "--gains", "paper", "--seed", seed, "--duration", d,
                   "--condition", "disturbance", "--out", str(tmp_path), env=_env()) for seed, d in cases]
    for p in procs:
        stdout, stderr = p.communicate(timeout=HANG)
        assert p.returncode == 0, stderr
    stems = {Scenario("pid", "position", "disturbance", "hanging", "paper", int(s), duration=float(d)).stem: (s, d)
             for s, d in cases}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{s}{ext}" for s in stems for ext in (".json", ".mcap"))
    for stem, (seed, d) in stems.items():
        result = json.loads((tmp_path / f"{stem}.json").read_text())
        assert result["scenario"]["seed"] == int(seed) and result["scenario"]["duration"] == float(d)
        run = log.read(tmp_path / f"{stem}.mcap", check_crcs=True)
        assert run.status == "completed" and len(run) == round(float(d) / 0.001)
        assert run.metadata["seed"] == int(seed)

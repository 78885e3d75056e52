"""A worker process that dies (killed, out of memory, crashed) is reported, not waited for
(issue 40): the local pool fails the batch with ``WorkerLost`` and one line, and ``ipmj
sweep``, ``ipmj reproduce`` and ``ipmj tune`` end with ``ipmj CMD: error: <that line>``,
status 1; a sweep run again into its folder then finishes with one row per cell. (The Ray
backend's part: ``tests/test_sweep_ray.py``.)"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
from contextlib import redirect_stderr
from pathlib import Path

from ipmj.runs.backends import WorkerLost

#: Guards only against a hang: a dead worker ends the command in seconds.
HANG = 120.0
LOST_BY_SIGKILL = "a worker process died (signal SIGKILL); rerun to resume"


def _cli():
    """``test_cli_faults``' helpers, imported by the tests that need them: the pool test's
    spawned workers import this module, which stays light."""
    import test_cli_faults

    return test_cli_faults


def die_at(x: int) -> int:
    """A task (module level: spawned workers import it) whose worker kills itself on 3."""
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def exit_at(x: int) -> int:
    """A task whose worker exits with status 3 on 3, as a crash in native code might."""
    if x == 3:
        os._exit(3)
    return x


def refuse(x: int) -> int:
    """A task that fails on its own: its exception, not a lost worker."""
    raise ValueError(f"no {x}")


_POOL_SCRIPT = """
import json, multiprocessing
from ipmj.runs.backends import WorkerLost, map_batches, spawn_pool
from test_dead_workers import die_at, exit_at, refuse

def outcome(work):
    try:
        return ["done", sorted(work())]
    except (WorkerLost, ValueError) as exc:
        return [type(exc).__name__, str(exc)]

got = {"map_batches": outcome(lambda: map_batches(die_at, range(8), jobs=2)),
       "exit_code": outcome(lambda: map_batches(exit_at, range(8), jobs=2)),
       "own_error": outcome(lambda: map_batches(refuse, range(2), jobs=2))}
pool = spawn_pool(2)
got["map"] = outcome(lambda: pool.map(die_at, range(8), chunksize=1))
pool.terminate(); pool.join()
pool = spawn_pool(2)
got["imap_unordered"] = outcome(lambda: pool.imap_unordered(die_at, range(8)))
pool.terminate(); pool.join()
got["left"] = len(multiprocessing.active_children())
print(json.dumps(got))
"""


def test_a_worker_that_dies_fails_the_batch_with_one_line():
    # In a child process: before the fix the pool waited for ever, and the timeout fails the
    # test instead of hanging the suite. Every way the callers use the pool: map_batches
    # (sweep, reproduce), the pool's map (tune) and imap_unordered (the reproduction's figures).
    env = _cli()._env(PYTHONPATH=os.pathsep.join([str(Path(__file__).parents[1]), str(Path(__file__).parent)]))
    done = subprocess.run([sys.executable, "-c", _POOL_SCRIPT], capture_output=True, text=True, env=env,
                          timeout=HANG)
    assert done.returncode == 0 and done.stderr == "", done.stderr[-3000:]
    got = json.loads(done.stdout)
    own = got.pop("own_error")  # a task's own exception is raised as it was (either task's)
    assert own in (["ValueError", "no 0"], ["ValueError", "no 1"])
    lost = ["WorkerLost", LOST_BY_SIGKILL]
    assert got == {"map_batches": lost, "map": lost, "imap_unordered": lost,
                   "exit_code": ["WorkerLost", "a worker process died (exit code 3); rerun to resume"],
                   "left": 0}  # no worker left behind


def test_run_command_makes_a_lost_worker_one_line_and_status_1():
    from ipmj.cli.faults import run_command

    err = io.StringIO()
    with redirect_stderr(err):
        status = run_command("ipmj sweep", lambda: (_ for _ in ()).throw(WorkerLost(LOST_BY_SIGKILL)))
    assert (status, err.getvalue()) == (1, f"ipmj sweep: error: {LOST_BY_SIGKILL}\n")


def test_run_command_makes_running_out_of_memory_one_line_and_status_1():
    # reproduce and tune let a worker's MemoryError propagate (an environment failure, not a
    # result): it ends the command like an OSError, not with a traceback.
    from ipmj.cli.faults import run_command

    err = io.StringIO()
    with redirect_stderr(err):
        status = run_command("ipmj tune", lambda: (_ for _ in ()).throw(MemoryError()))
    assert status == 1
    assert err.getvalue().startswith("ipmj tune: error: out of memory") and err.getvalue().count("\n") == 1


def _at_work(p: subprocess.Popen) -> list[int]:
    """The command's two workers, once each has used CPU beyond its start-up."""
    cli = _cli()
    workers = cli._wait_for_workers(p, 2)
    started = {w: cli._cpu_seconds(w) for w in workers}
    cli._wait_until(p, lambda: all(cli._cpu_seconds(w) >= started[w] + 0.2 for w in workers),
                    "the workers were at work")
    return workers


def _ends_with_one_line(p: subprocess.Popen, command: str, workers: list[int]) -> None:
    """The command ends (before the fix it waited for ever) with the one line, status 1, and
    its other worker ended too."""
    stdout, stderr = p.communicate(timeout=HANG)
    assert (p.returncode, stderr) == (1, f"ipmj {command}: error: {LOST_BY_SIGKILL}\n"), stderr[-3000:]
    assert _cli()._all_gone(workers), "worker processes outlived the command"


#: A small sweep: 24 runs of 1 s, in batches of 3 on two workers.
SWEEP = ["sweep", "--controller", "lqr", "--task", "balance", "--configuration", "upright",
         "--axis", "M=0.6:2.4:4", "--axis", "l=0.3:0.45:3", "--seeds", "2", "--duration", "1",
         "--condition", "disturbance", "--no-progress", "--jobs", "2"]


def _rows(table: Path) -> list[tuple[str, ...]]:
    with open(table, newline="") as f:
        return [(r["M"], r["l"], r["controller"], r["seed_index"]) for r in csv.DictReader(f)]


def test_a_killed_worker_ends_a_sweep_with_one_line_and_a_rerun_finishes_it(tmp_path):
    from ipmj.cli import main

    cli = _cli()
    out = tmp_path / "sweep"
    table = out / "results.csv"
    p = cli._ipmj(*SWEEP, "--out", str(out), env=cli._env())
    workers = cli._wait_for_workers(p, 2)
    cli._wait_until(p, lambda: table.exists() and len(_rows(table)) >= 1, "a batch's rows were written")
    os.kill(workers[0], signal.SIGKILL)  # the other batches are under way
    _ends_with_one_line(p, "sweep", workers)
    before = _rows(table)
    assert 1 <= len(before) < 24 and len(set(before)) == len(before)
    assert not cli._partials(out)
    assert main([*SWEEP, "--out", str(out)]) == 0  # the same command again: resumed
    after = _rows(table)
    assert len(after) == len(set(after)) == 24 and set(before) <= set(after)


def test_a_killed_worker_ends_a_reproduction_with_one_line(tmp_path):
    cli = _cli()
    out = tmp_path / "repro"
    p = cli._ipmj("reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress", env=cli._env())
    workers = _at_work(p)
    os.kill(workers[0], signal.SIGKILL)
    _ends_with_one_line(p, "reproduce", workers)
    assert not cli._partials(out) and not (out / "results.json").exists()


def test_a_killed_worker_ends_a_tune_with_one_line(tmp_path):
    cli = _cli()
    out = tmp_path / "gains.json"
    p = cli._ipmj("tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "position",
                  "--budget", "20000", "--jobs", "2", "--out", str(out), env=cli._env())
    workers = _at_work(p)
    os.kill(workers[0], signal.SIGKILL)
    _ends_with_one_line(p, "tune", workers)
    assert list(tmp_path.iterdir()) == []

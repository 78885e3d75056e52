"""The Ray backend (issue 13) on a local Ray instance: the same rows as the local pool, the same
results through ``map_batches`` and the reproduction's ``Executor``."""

from __future__ import annotations

import operator

import pytest
import ray  # the test extra installs it: CI runs these on a local instance

from ipmj.runs.backends import map_batches, open_pool
from ipmj.experiments.runner import Executor
from ipmj.sweep import sweep

from test_sweep import grid_of, reference, rows_of  # noqa: F401  (the local table, computed once per module)


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_gives_the_rows_of_the_local_pool(reference, tmp_path):  # noqa: F811
    result = sweep(grid_of(), tmp_path, jobs=2, backend="ray", progress=False)
    assert result["ran"] == 48 and rows_of(tmp_path / "results.csv") == rows_of(reference / "results.csv")
    assert (tmp_path / "SUMMARY.md").read_text().split("\nTask ")[1] == \
        (reference / "SUMMARY.md").read_text().split("\nTask ")[1]
    assert ray.is_initialized()  # a session the caller opened is left open


def test_map_batches_on_ray_hands_back_every_result_once():
    batches = [list(range(i, i + 3)) for i in range(0, 30, 3)]
    got = sorted(map_batches(sum, batches, backend="ray", jobs=2))
    assert got == sorted(sum(b) for b in batches) == sorted(map_batches(sum, batches, backend="local", jobs=1))
    with open_pool("ray", jobs=2) as pool:
        assert pool.workers == 2 and pool.capacity == 3


def test_the_reproduction_executor_runs_follow_ups_on_ray():
    seen = []

    def then(fn, r):
        seen.append(r)
        return [(abs, -r)] if r < 0 else []

    with Executor(2, backend="ray") as ex:
        ex.run_dynamic([(operator.neg, i) for i in range(1, 6)], then)
        assert sorted(ex.imap(abs, [-1, -2, 3])) == [1, 2, 3]
    assert sorted(seen) == [-5, -4, -3, -2, -1, 1, 2, 3, 4, 5]


def test_a_tune_on_ray_is_the_tune_on_the_local_pool():
    # The tuner's batches come back from Ray in completion order; the search must see them in
    # its own order (a mix-up would pair one candidate with another's cost).
    from ipmj.tuning import tune_one

    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_s", "workers", "backend")}  # noqa: E731
    local = tune_one("pid", "hanging", "position", evaluations=30, horizon=0.25, seed=3, jobs=2)
    on_ray = tune_one("pid", "hanging", "position", evaluations=30, horizon=0.25, seed=3, jobs=2, backend="ray")
    assert on_ray["backend"] == "ray" and strip(on_ray) == strip(local)


# --- a Ray worker that dies (issue 40) ------------------------------------------------------

def test_a_task_whose_worker_dies_is_retried_on_ray(tmp_path):
    # The task (pickled by value: a closure) kills its worker on its first try only: Ray runs
    # it again on a new worker, and the batch goes on. With no retry this was a traceback.
    def dies_once(marker):
        import os
        import signal
        from pathlib import Path

        if not Path(marker).exists():
            Path(marker).write_text("")
            os.kill(os.getpid(), signal.SIGKILL)
        return "again"

    assert list(map_batches(dies_once, [str(tmp_path / "tried")], backend="ray", jobs=2)) == ["again"]


def test_a_task_whose_worker_always_dies_is_one_line_on_ray(tmp_path):
    from ipmj.runs.backends import RAY_RETRIES, WorkerLost

    def always_dies(log):
        import os
        import signal

        with open(log, "a") as f:
            f.write("tried\n")
        os.kill(os.getpid(), signal.SIGKILL)

    log = tmp_path / "tries"
    with pytest.raises(WorkerLost) as e:
        list(map_batches(always_dies, [str(log)], backend="ray", jobs=2))
    assert str(e.value) == "a worker process died (Ray: WorkerCrashedError); rerun to resume"
    assert log.read_text().count("tried") == 1 + RAY_RETRIES >= 2  # retried, then given up
    assert ray.is_initialized()


def test_a_task_s_own_exception_on_ray_is_the_exception_itself():
    # As on the local pool: a ValueError is a ValueError (not Ray's wrapper), an OSError keeps
    # its errno and file (the CLI's one line names them); neither is retried.
    import errno

    def fails(kind):
        if kind == "value":
            raise ValueError("no such cell")
        raise OSError(errno.ENOSPC, "No space left on device", "/data/out/results.csv")

    with pytest.raises(ValueError) as e:
        list(map_batches(fails, ["value"], backend="ray", jobs=2))
    assert type(e.value) is ValueError and str(e.value) == "no such cell"
    with pytest.raises(OSError) as e:
        list(map_batches(fails, ["os"], backend="ray", jobs=2))
    assert type(e.value) is OSError and (e.value.errno, e.value.strerror, e.value.filename) == \
        (errno.ENOSPC, "No space left on device", "/data/out/results.csv")


def test_a_sweep_on_ray_whose_worker_is_killed_still_gives_every_row_once(reference, tmp_path):  # noqa: F811
    # A worker killed mid-batch (as the OOM killer or a lost node would): Ray runs the batch
    # again, and the table is the local pool's, one row per cell.
    import os
    import signal
    import threading
    import time
    from pathlib import Path

    killed: list[int] = []

    def ours(pid: int) -> bool:  # started by this process's Ray instance, not another's here
        while pid > 1:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
            if pid == os.getpid():
                return True
        return False

    def kill_a_busy_worker():
        end = time.monotonic() + 120  # guards only against a sweep that never starts a task
        while not killed and time.monotonic() < end:
            for proc in Path("/proc").iterdir():
                try:
                    busy = proc.name.isdigit() and (proc / "cmdline").read_bytes().startswith(b"ray::_call") \
                        and ours(int(proc.name))
                except (OSError, ValueError, IndexError):
                    continue
                if busy:
                    os.kill(int(proc.name), signal.SIGKILL)
                    killed.append(int(proc.name))
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    try:
        result = sweep(grid_of(), tmp_path, jobs=2, backend="ray", progress=False, maps=False)
    finally:
        killer.join()
    assert killed and result["ran"] == 48
    assert rows_of(tmp_path / "results.csv") == rows_of(reference / "results.csv")

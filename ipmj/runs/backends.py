"""Where the work of many runs goes: a process pool on this machine, or a Ray cluster.

One small interface serves ``ipmj sweep``, ``ipmj reproduce`` (``ipmj.experiments.runner``)
and ``ipmj tune``: a pool takes ``(fn, arg)`` tasks, ``fn`` a picklable module-level
function, and hands back results in completion order.

- ``local`` (the default): ``jobs`` spawned processes on this machine (``spawn``, not
  ``fork``: MuJoCo's control callback is process-wide state); with ``jobs`` 1, the calling
  process itself. The workers ignore SIGINT: a Ctrl-C reaches the terminal's whole process
  group and only the parent acts on it (it terminates the pool on the way out). A worker that
  dies (killed, out of memory, crashed) fails the batch with ``WorkerLost``, not a hang.
- ``ray`` (the extra ``ipmj[ray]``): each task is a Ray task. With no ``address`` a local Ray
  instance of ``jobs`` CPUs is started for the pool and shut down after it; with an address
  (``auto``: the cluster ``ray start`` made on this machine, or ``HOST:PORT``) the pool joins
  that cluster and uses ``jobs`` of its CPUs (default: all). A Ray session already open in
  this process (``ray.init`` by the caller) is used as it is and left open. Ray reuses its
  worker processes, so the per-process caches (the compiled plant, the built controllers)
  serve every later task, as in the local pool. A task whose worker dies is retried
  (``RAY_RETRIES`` times: the tasks are pure); past that, or when a node is lost, the batch
  fails with ``WorkerLost``. A task's own exception is raised as it was (a ``ValueError``
  stays one), as on the local pool.

Work should go in batches of runs (a task per batch): a task costs more than a short run.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import logging
import multiprocessing
import multiprocessing.resource_tracker
import os
import signal
import warnings
import socket
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ipmj import settings as job_settings
from ipmj.files import signals_held

__all__ = ["BACKENDS", "RAY_MISSING", "RAY_RETRIES", "BackendUnavailable", "WorkerLost", "worker_environment",
           "spawn_pool", "SpawnPool", "Pool", "LocalPool", "RayPool", "open_pool", "map_batches", "WORKER_ENV"]

#: The backends by name.
BACKENDS = ("local", "ray")
#: What a ``--backend ray`` without Ray installed says.
RAY_MISSING = "--backend ray needs the ray extra: pip install 'ipmj[ray]'"
#: Set in the workers' environment (they read it at start-up): headless figures, and one BLAS
#: thread each, since N workers already use the N cores.
WORKER_ENV = {"MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: How many times Ray reruns a task whose worker died (the tasks are pure: a rerun is safe).
RAY_RETRIES = 3


class WorkerLost(RuntimeError):
    """A worker process died (killed, out of memory, crashed) or a Ray node was lost: the batch
    fails with one line that says so, instead of waiting for a result that never comes. What
    was finished before is kept (a sweep's rows): a rerun resumes."""


@contextlib.contextmanager
def worker_environment() -> Iterator[None]:
    """``WORKER_ENV`` (where not set already) in ``os.environ`` while worker processes are
    started inside the block; the parent's own environment is restored afterwards. Without
    it, every worker's OpenBLAS starts threads on cores the other workers already use, which
    made SciPy's small 3 x 3 ``expm`` of the reference model's discretisation many times slower."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update({k: v for k, v in WORKER_ENV.items() if saved[k] is None})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def ignore_sigint() -> None:
    """A pool worker's initializer: SIGINT ignored (the parent alone acts on a Ctrl-C to the
    process group, and ends its workers), and no note of a controller's Python engine (the
    parent gives it once: ``ipmj.runs.scenario.check_plugins``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since its start
    warnings.filterwarnings("ignore", message=".* has no compiled twin in ipmj.loop.native")


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread alone while it starts processes, which inherit the mask:
    a worker cannot be interrupted during its (long) imports, and unblocks SIGINT once it
    ignores it (``ignore_sigint``). A Ctrl-C meanwhile is delivered to the parent's other
    threads, or to this one, pending, when the mask is restored: the parent's Ctrl-C is kept.
    multiprocessing's resource tracker is started first: starting it unblocks SIGINT."""
    multiprocessing.resource_tracker.ensure_running()
    saved = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, saved)


def _death(exitcode: int | None) -> str:
    """How a process ended, for ``WorkerLost``'s line: ``" (signal SIGKILL)"``, ``" (exit code 3)"``,
    or nothing if unknown."""
    if exitcode is None:
        return ""
    if exitcode < 0:
        try:
            return f" (signal {signal.Signals(-exitcode).name})"
        except ValueError:
            return f" (signal {-exitcode})"
    return f" (exit code {exitcode})"


class SpawnPool(concurrent.futures.ProcessPoolExecutor):
    """``jobs`` spawned worker processes, every one started here, at once (not on demand, as
    ``ProcessPoolExecutor`` would, outside ``spawn_pool``'s guards). A worker that dies breaks
    the pool (the executor notices at once and ends the others): what waits on it raises
    ``WorkerLost`` with the worker's exit code, instead of hanging as ``multiprocessing.Pool``
    does. Also ``map`` (a list, in order), ``imap_unordered``, ``close``, ``terminate`` and
    ``join``, as ``multiprocessing.Pool`` has them."""

    def __init__(self, jobs: int) -> None:
        super().__init__(jobs, mp_context=multiprocessing.get_context("spawn"), initializer=ignore_sigint)
        if hasattr(self, "_launch_processes"):  # Python 3.11 and later
            self._launch_processes()
        else:
            while len(self._processes) < jobs:
                self._adjust_process_count()
        self._start_executor_manager_thread()  # in this thread: it inherits the SIGINT mask
        self._workers = list(self._processes.values())

    def lost(self) -> WorkerLost:
        """The pool is broken: its workers ended, ``WorkerLost`` naming how the dead one ended."""
        self.terminate()
        codes = [p.exitcode for p in self._workers if p.exitcode is not None]
        # The others were ended by the pool (SIGTERM) once it saw the death.
        code = next((c for c in codes if c not in (0, -signal.SIGTERM)), next((c for c in codes if c), None))
        return WorkerLost(f"a worker process died{_death(code)}; rerun to resume")

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> concurrent.futures.Future:
        """``fn(*args, **kwargs)`` in a worker, under this process's job settings
        (``ipmj.settings.current``: the worker judges as its parent does)."""
        try:
            return super().submit(job_settings.run_with, job_settings.current(), fn, *args, **kwargs)
        except BrokenProcessPool:
            raise self.lost() from None

    def result(self, future: concurrent.futures.Future) -> Any:
        """``future.result()``; ``WorkerLost`` if its worker (or another) died."""
        try:
            return future.result()
        except BrokenProcessPool:
            raise self.lost() from None

    def map(self, fn: Callable[..., Any], *iterables: Iterable[Any], timeout: float | None = None,
            chunksize: int = 1) -> list[Any]:
        """The results of ``fn`` over ``iterables``, in order, as a list (``multiprocessing.Pool.map``)."""
        try:
            return list(super().map(fn, *iterables, timeout=timeout, chunksize=chunksize))
        except BrokenProcessPool:
            raise self.lost() from None

    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any], chunksize: int = 1) -> Iterator[Any]:
        """``fn`` over ``items`` (all submitted now), in completion order."""
        futures = [self.submit(fn, x) for x in items]
        return self._as_completed(futures)

    def _as_completed(self, futures: list[concurrent.futures.Future]) -> Iterator[Any]:
        try:
            for f in concurrent.futures.as_completed(futures):
                yield self.result(f)
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        """Wait for the tasks submitted, then end the workers."""
        self.shutdown(wait=True)

    def terminate(self) -> None:
        """End the workers now (SIGTERM, as ``multiprocessing.Pool.terminate``), dropping the
        tasks not done."""
        manager = self._executor_manager_thread
        # First the tasks not started are dropped (cancelled ones included: Python 3.11's
        # executor would fail on those as it sees its workers end), then the workers end.
        self.shutdown(wait=False, cancel_futures=True)
        for p in self._workers:
            if p.exitcode is None:
                p.terminate()
        for p in self._workers:
            p.join(10)
            if p.exitcode is None:  # SIGTERM blocked, or stuck: no waiting on it
                p.kill()
                p.join()
        if manager is not None:
            manager.join()

    def join(self) -> None:
        """Wait until the workers have ended (after ``close`` or ``terminate``)."""
        self.shutdown(wait=True)


def spawn_pool(jobs: int) -> SpawnPool:
    """A ``SpawnPool`` of ``jobs`` spawned workers, each with one BLAS thread
    (``worker_environment``), started with SIGINT blocked and ignoring it once started
    (``ignore_sigint``): a Ctrl-C to the whole process group reaches the parent alone, which
    ends its workers, however early it comes (a Ctrl-C while the pool starts acts once it has
    started, and ends it). A worker that dies fails what waits on it with ``WorkerLost``."""
    pool = None
    try:
        # A Ctrl-C waits until every worker has its start-up data: cut off mid-write, a worker
        # would print multiprocessing's EOFError traceback as it dies.
        with signals_held(), worker_environment(), _sigint_blocked():
            pool = SpawnPool(jobs)
    except BaseException:
        if pool is not None:
            pool.terminate()
        raise
    return pool


class BackendUnavailable(RuntimeError):
    """The backend cannot be used here (Ray missing, no cluster at the address): one line."""


def _call(fn: Callable[[Any], Any], arg: Any, settings: job_settings.JobSettings | None = None) -> Any:
    """A task, as the workers run it: under the parent's job settings where given (Ray's)."""
    if settings is None:
        return fn(arg)
    return job_settings.run_with(settings, fn, arg)


class Pool:
    """Tasks in, results out in completion order.

    ``workers``: how many tasks run at once; ``capacity``: how many to keep submitted so that
    no worker idles (one queued beyond the workers; 1 when the work runs in this process).
    """

    workers: int = 1
    capacity: int = 1

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> int:
        """Queue ``fn(arg)``; returns its ticket."""
        raise NotImplementedError

    def next_done(self) -> tuple[int, Any]:
        """Wait for a submitted task to finish: ``(ticket, result)``; its exception if it raised."""
        raise NotImplementedError

    @property
    def pending(self) -> int:
        """Tasks submitted and not yet handed back."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers once every task is handed back."""

    def terminate(self) -> None:
        """Stop now, dropping the tasks in flight."""

    def __enter__(self) -> "Pool":
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is not None:
            self.terminate()
        else:
            self.close()


class LocalPool(Pool):
    """``jobs`` spawned processes on this machine (``spawn_pool``); ``jobs`` 1: this process.
    A worker that dies fails ``next_done`` (and ``imap_unordered``) with ``WorkerLost``."""

    def __init__(self, jobs: int) -> None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"jobs must be an integer of at least 1, got {jobs!r}")
        self.workers = jobs
        self.capacity = jobs + 1 if jobs > 1 else 1
        self._tickets = 0
        self._queued: collections.deque = collections.deque()  # in-process: run when asked for
        self._futures: dict[concurrent.futures.Future, int] = {}
        self._pool: SpawnPool | None = None
        if jobs > 1:
            self._pool = spawn_pool(jobs)

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> int:
        self._tickets += 1
        ticket = self._tickets
        if self._pool is None:
            self._queued.append((ticket, fn, arg))
        else:
            self._futures[self._pool.submit(_call, fn, arg)] = ticket
        return ticket

    def next_done(self) -> tuple[int, Any]:
        if self._pool is None:
            if not self._queued:
                raise RuntimeError("no task is in flight")
            ticket, fn, arg = self._queued.popleft()
            return ticket, fn(arg)
        if not self._futures:
            raise RuntimeError("no task is in flight")
        done = next((f for f in self._futures if f.done()), None)
        if done is None:
            done = next(iter(concurrent.futures.wait(self._futures, return_when=concurrent.futures.FIRST_COMPLETED)[0]))
        ticket = self._futures.pop(done)
        return ticket, self._pool.result(done)

    @property
    def pending(self) -> int:
        return len(self._queued) + len(self._futures)

    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """``fn`` over ``items`` (fed all at once), in completion order."""
        if self._pool is None:
            return map(fn, items)
        return self._pool.imap_unordered(fn, items)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def terminate(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool = None
        self._futures.clear()


def _ray():
    try:
        import ray
    except ImportError:
        raise BackendUnavailable(RAY_MISSING) from None
    return ray


def _probe(address: str, timeout: float = 5.0) -> None:
    """For a ``HOST:PORT`` address, check that something listens there (``ray.init`` would
    retry for minutes); ``BackendUnavailable`` if not. Other forms (``auto``, ``ray://``) pass."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in address:
        return
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as exc:
        raise BackendUnavailable(f"--backend ray could not reach a Ray cluster at {address}: "
                                 f"{exc.strerror or exc}") from None


class RayPool(Pool):
    """Ray tasks on a local instance (no ``address``) or on the cluster at ``address``."""

    def __init__(self, jobs: int | None = None, address: str | None = None) -> None:
        if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
            raise ValueError(f"jobs must be an integer of at least 1 or None, got {jobs!r}")
        ray = self._ray = _ray()
        self._owns = False
        if not ray.is_initialized():
            env = dict(WORKER_ENV)  # the job's settings go with each task (``_call``)
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                       "logging_level": logging.WARNING, "runtime_env": {"env_vars": env}}
            if address is None:  # "local": a new instance even where a cluster runs here
                options.update(address="local", num_cpus=jobs or os.cpu_count() or 1)
            else:
                options["address"] = address
                _probe(address)
            try:
                ray.init(**options)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise BackendUnavailable(f"--backend ray could not reach a Ray cluster at "
                                         f"{address or 'local'}: {first}") from None
            self._owns = True
        self.workers = jobs or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.capacity = self.workers + 1
        self._remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_call)
        self._refs: dict[Any, int] = {}
        self._tickets = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> int:
        self._tickets += 1
        self._refs[self._remote.remote(fn, arg, job_settings.current())] = self._tickets
        return self._tickets

    def next_done(self) -> tuple[int, Any]:
        if not self._refs:
            raise RuntimeError("no task is in flight")
        ready, _ = self._ray.wait(list(self._refs), num_returns=1)
        ticket = self._refs.pop(ready[0])
        errors = self._ray.exceptions
        try:
            return ticket, self._ray.get(ready[0])
        except errors.RayTaskError as exc:  # the task's own exception: raised as on the local pool
            cause = getattr(exc, "cause", None)
            if isinstance(cause, BaseException) and not isinstance(cause, errors.RayError):
                raise cause from exc
            raise
        except errors.RayError as exc:  # its worker died past the retries, its node was lost...
            raise WorkerLost(f"a worker process died (Ray: {type(exc).__name__}); rerun to resume") from None

    @property
    def pending(self) -> int:
        return len(self._refs)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False

    def terminate(self) -> None:
        for ref in list(self._refs):
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # already finished or gone with the cluster: nothing to stop
                pass
        self._refs.clear()
        self.close()


def open_pool(backend: str = "local", *, jobs: int | None = 1, address: str | None = None) -> Pool:
    """A pool of ``backend`` (``local`` or ``ray``) with ``jobs`` workers (``ray`` with an
    ``address``: None takes every CPU of the cluster). ``BackendUnavailable`` with one line
    if Ray is missing or unreachable; ``ValueError`` for a bad argument."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
    if backend == "local":
        if address is not None:
            raise ValueError(f"an address ({address!r}) is only for the ray backend")
        return LocalPool(jobs or os.cpu_count() or 1)
    return RayPool(jobs, address)


def map_batches(
    fn: Callable[[Any], Any],
    batches: Iterable[Any],
    *,
    backend: str = "local",
    jobs: int | None = 1,
    address: str | None = None,
    pool: Pool | None = None,
) -> Iterator[Any]:
    """``fn(batch)`` for every batch, in completion order (unordered).

    ``batches`` is read lazily, a few beyond the workers at a time, so that a large grid never
    sits in memory whole and an interruption loses only the batches in flight. ``pool``: an
    open pool to use (left open); otherwise one of ``backend`` is opened and closed here.
    """
    own = pool is None
    p = open_pool(backend, jobs=jobs, address=address) if own else pool
    try:
        items = iter(batches)
        exhausted = False
        while True:
            while not exhausted and p.pending < p.capacity:
                try:
                    batch = next(items)
                except StopIteration:
                    exhausted = True
                    break
                p.submit(fn, batch)
            if not p.pending:
                break
            yield p.next_done()[1]
    except BaseException:
        if own:
            p.terminate()
        raise
    if own:
        p.close()

"""Where the work of many runs goes: a process pool on this machine, or a Ray cluster.

One small interface serves ``ipmj sweep``, ``ipmj reproduce`` (``ipmj.experiments.runner``)
and ``ipmj tune``: a pool takes ``(fn, arg)`` tasks, ``fn`` a picklable module-level
function, and hands back results in completion order.

- ``local`` (the default): ``jobs`` spawned processes on this machine (``spawn``, not
  ``fork``: MuJoCo's control callback is process-wide state); with ``jobs`` 1, the calling
  process itself. The workers ignore SIGINT: a Ctrl-C reaches the terminal's whole process
  group and only the parent acts on it (it terminates the pool on the way out).
- ``ray`` (the extra ``ipmj[ray]``): each task is a Ray task. With no ``address`` a local Ray
  instance of ``jobs`` CPUs is started for the pool and shut down after it; with an address
  (``auto``: the cluster ``ray start`` made on this machine, or ``HOST:PORT``) the pool joins
  that cluster and uses ``jobs`` of its CPUs (default: all). A Ray session already open in
  this process (``ray.init`` by the caller) is used as it is and left open. Ray reuses its
  worker processes, so the per-process caches (the compiled plant, the built controllers)
  serve every later task, as in the local pool.

Work should go in batches of runs (a task per batch): a task costs more than a short run.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import multiprocessing
import multiprocessing.resource_tracker
import os
import queue
import signal
import warnings
import socket
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ipmj.files import signals_held

__all__ = ["BACKENDS", "RAY_MISSING", "BackendUnavailable", "worker_environment", "spawn_pool", "Pool", "LocalPool", "RayPool",
           "open_pool", "map_batches", "WORKER_ENV"]

#: The backends by name.
BACKENDS = ("local", "ray")
#: What a ``--backend ray`` without Ray installed says.
RAY_MISSING = "--backend ray needs the ray extra: pip install 'ipmj[ray]'"
#: Set in the workers' environment (they read it at start-up): headless figures, and one BLAS
#: thread each, since N workers already use the N cores.
WORKER_ENV = {"MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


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
    parent gives it once: ``ipmj.scenario.check_plugins``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since its start
    warnings.filterwarnings("ignore", message=".* has no compiled twin in ipmj.native")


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


def spawn_pool(jobs: int):
    """A ``multiprocessing`` pool of ``jobs`` spawned workers, each with one BLAS thread
    (``worker_environment``), started with SIGINT blocked and ignoring it once started
    (``ignore_sigint``): a Ctrl-C to the whole process group reaches the parent alone, which
    ends its workers, however early it comes (a Ctrl-C while the pool starts acts once it has
    started, and ends it)."""
    pool = None
    try:
        # A Ctrl-C waits until every worker has its start-up data: cut off mid-write, a worker
        # would print multiprocessing's EOFError traceback as it dies.
        with signals_held(), worker_environment(), _sigint_blocked():
            pool = multiprocessing.get_context("spawn").Pool(jobs, initializer=ignore_sigint)
    except BaseException:
        if pool is not None:
            pool.terminate()
        raise
    return pool


class BackendUnavailable(RuntimeError):
    """The backend cannot be used here (Ray missing, no cluster at the address): one line."""


def _call(fn: Callable[[Any], Any], arg: Any) -> Any:
    """A task, as the workers run it."""
    return fn(arg)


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
    """``jobs`` spawned processes on this machine; ``jobs`` 1: this process."""

    def __init__(self, jobs: int) -> None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"jobs must be an integer of at least 1, got {jobs!r}")
        self.workers = jobs
        self.capacity = jobs + 1 if jobs > 1 else 1
        self._tickets = 0
        self._queued: collections.deque = collections.deque()  # in-process: run when asked for
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._inflight = 0
        self._pool = None
        if jobs > 1:
            self._pool = spawn_pool(jobs)

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> int:
        self._tickets += 1
        ticket = self._tickets
        self._inflight += 1
        if self._pool is None:
            self._queued.append((ticket, fn, arg))
        else:
            self._pool.apply_async(_call, (fn, arg), callback=lambda r: self._done.put((ticket, r, None)),
                                   error_callback=lambda e: self._done.put((ticket, None, e)))
        return ticket

    def next_done(self) -> tuple[int, Any]:
        if not self._inflight:
            raise RuntimeError("no task is in flight")
        if self._pool is None:
            ticket, fn, arg = self._queued.popleft()
            self._inflight -= 1
            return ticket, fn(arg)
        ticket, result, err = self._done.get()
        self._inflight -= 1
        if err is not None:
            raise err
        return ticket, result

    @property
    def pending(self) -> int:
        return self._inflight

    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """``fn`` over ``items`` (fed all at once), in completion order."""
        if self._pool is None:
            return map(fn, items)
        return self._pool.imap_unordered(fn, items, chunksize=1)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool.join()
            self._pool = None

    def terminate(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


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
            env = dict(WORKER_ENV)
            from ipmj.gainsets import PLUGIN_GAINS_ENV, TUNED_GAINS_ENV  # the workers read the same gains

            for name in (TUNED_GAINS_ENV, PLUGIN_GAINS_ENV):
                if os.environ.get(name):
                    env[name] = os.environ[name]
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
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        self._refs: dict[Any, int] = {}
        self._tickets = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> int:
        self._tickets += 1
        self._refs[self._remote.remote(fn, arg)] = self._tickets
        return self._tickets

    def next_done(self) -> tuple[int, Any]:
        if not self._refs:
            raise RuntimeError("no task is in flight")
        ready, _ = self._ray.wait(list(self._refs), num_returns=1)
        ticket = self._refs.pop(ready[0])
        return ticket, self._ray.get(ready[0])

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

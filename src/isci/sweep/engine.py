"""Execution engines: where the runs of a sweep are computed.

An :class:`Engine` only knows how to *submit* a call and *wait* for the first of a set of
futures; the run loop (:meth:`Engine.imap_unordered`, bounded number of runs in flight,
results yielded as they complete) is written once in the base class and shared by

- :class:`LocalProcessEngine` -- :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (default; lowest overhead on one machine);
- :class:`DaskEngine` -- a ``distributed.Client`` connected to ``--scheduler tcp://...``, or
  to a :class:`distributed.LocalCluster` of ``--workers`` single-threaded worker processes.

Workers run single-threaded BLAS: ``OMP_NUM_THREADS`` etc. are set to 1 in the environment
the worker processes are started with (before they import NumPy), so W processes do not
oversubscribe W cores. The parent's own environment is restored when the engine closes.
For a remote scheduler, start the workers with those variables set (Dask's nanny sets them
by default, ``distributed.nanny.pre-spawn-environ``).

Rows do not depend on the engine or the number of workers: every run is a pure function of
``(spec, run_id)`` (see :mod:`isci.sweep.seeds`).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import re
import signal
import sys
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as _cf_wait
from typing import Any

from ..errors import InputError, IsciIOError, raise_terminated, termination_deferred

__all__ = [
    "Engine",
    "LocalProcessEngine",
    "DaskEngine",
    "make_engine",
    "SINGLE_THREAD_ENV",
    "worker_environment",
    "check_scheduler_address",
    "CONNECT_TIMEOUT_S",
]

#: Environment of every worker process: one BLAS / OpenMP thread each, and the fingerprint
#: table built in the worker's own thread (``ISCI_TABLE_THREADS=0``; a sweep is parallel over
#: its runs: with a second table thread a single worker took 1.28 cores and two workers on two
#: cores reached a parallel efficiency of only 0.73).
SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "ISCI_TABLE_THREADS": "0",
}


def worker_environment() -> dict[str, str | None]:
    """The thread-count variables as a worker sees them (used by tests and benchmarks)."""
    return {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux ``prctl``).

    A sweep killed with SIGKILL cannot stop its workers itself; without this they would
    wait for work forever, holding the caller's output pipe. If the parent died before the
    request took effect (the worker was reparented already), exit at once.
    """
    if not sys.platform.startswith("linux"):
        return  # pragma: no cover - elsewhere only the SIGTERM handler of the parent applies
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
        return
    if os.getppid() != parent_pid:
        os._exit(1)


def _worker_init(parent_pid: int | None = None) -> None:
    """Pool initializer: keep the single-thread settings for anything the worker starts and,
    given the parent's pid, die with the parent (:func:`_die_with_parent`)."""
    os.environ.update(SINGLE_THREAD_ENV)
    if parent_pid is not None:
        _die_with_parent(parent_pid)


_raise_terminated = raise_terminated


class _TermHandler:
    """While installed, SIGTERM raises :class:`~isci.errors.Terminated` in the main thread, so
    the sweep's ``finally`` blocks run: finished rows are written and the workers are stopped.
    Installed only in the main thread and only when SIGTERM has its default action (the CLI
    installs its own handler for every command, which has the same effect)."""

    def __init__(self) -> None:
        self._old = None

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            self._old = signal.signal(signal.SIGTERM, _raise_terminated)

    def restore(self) -> None:
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)
            self._old = None


class Engine(ABC):
    """A back-end that runs ``fn(item)`` for many items, in parallel.

    Use as a context manager (``with engine: ...``); subclasses implement :meth:`start`,
    :meth:`close`, :meth:`submit` and :meth:`wait_first`.
    """

    name = "engine"

    def __init__(self, workers: int | None = None):
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise InputError("--workers", workers, "must be an integer >= 1")
        self.workers = workers if workers is not None else (os.cpu_count() or 1)

    # ------------------------------------------------------------------ back-end API
    @abstractmethod
    def start(self) -> None:
        """Start the workers (or connect to them)."""

    @abstractmethod
    def close(self) -> None:
        """Stop the workers started by :meth:`start`; idempotent."""

    @abstractmethod
    def submit(self, fn: Callable[[Any], Any], item: Any) -> Any:
        """Schedule ``fn(item)``; return a future with ``.result()`` and ``.cancel()``."""

    @abstractmethod
    def wait_first(self, futures: set) -> tuple[set, set]:
        """Block until at least one future is done; return ``(done, not_done)``."""

    def capacity(self) -> int:
        """Number of calls that can run at the same time."""
        return self.workers

    # ------------------------------------------------------------------ shared run loop
    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any], window: int | None = None) -> Iterator[Any]:
        """Yield ``fn(item)`` for every item, in completion order.

        At most ``window`` calls (default ``4 * capacity()``) are in flight, so a sweep of a
        million runs does not create a million futures. When a call fails (e.g. its worker
        died), no further item is submitted, every call already finished is still yielded, and
        the first failure is raised at the end. When the consumer stops early (exception,
        interrupt), the calls not yet started are cancelled.
        """
        it = iter(items)
        window = window or 4 * max(1, self.capacity())
        pending: set = set()
        failed: BaseException | None = None

        def fill() -> None:
            nonlocal failed
            while failed is None and len(pending) < window:
                try:
                    item = next(it)
                except StopIteration:
                    return
                try:
                    pending.add(self.submit(fn, item))
                except Exception as err:  # e.g. a broken pool: stop submitting, drain the rest
                    failed = err
                    return

        aborting = False
        try:
            fill()
            while pending:
                done, rest = self.wait_first(pending)
                pending.clear()
                pending.update(rest)
                for fut in done:  # deliver every finished result before reporting a failure
                    try:
                        res = fut.result()
                    except Exception as err:
                        failed = failed or err
                        continue
                    yield res
                fill()
            if failed is not None:
                raise failed
        except BaseException:
            aborting = True
            raise
        finally:
            self.release(pending, aborting)

    def release(self, futures: set, aborting: bool) -> None:
        """Give up ``futures`` when the consumer stops early (default: cancel them);
        ``aborting`` when an exception (an interrupt, a failure) stops the loop."""
        for fut in futures:
            fut.cancel()

    def describe(self) -> dict:
        return {"engine": self.name, "workers": self.capacity()}

    def abort(self) -> None:
        """Stop at once: kill running calls (used when the sweep is interrupted or fails)."""
        self.close()

    def __enter__(self) -> "Engine":
        self.start()
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is not None:
            self.abort()
        else:
            self.close()


class _ThreadEnv:
    """Set :data:`SINGLE_THREAD_ENV` in ``os.environ`` and restore the previous values."""

    def __init__(self) -> None:
        self._saved: dict[str, str | None] | None = None

    def set(self) -> None:
        if self._saved is None:
            self._saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
            os.environ.update(SINGLE_THREAD_ENV)

    def restore(self) -> None:
        if self._saved is not None:
            for k, v in self._saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            self._saved = None


class LocalProcessEngine(Engine):
    """Process pool on this machine (``spawn`` start method, single-threaded BLAS workers).

    ``spawn`` is used rather than ``fork`` so every worker imports NumPy after the
    thread-count variables are set, and does not inherit the parent's BLAS thread pool.
    Worker processes are started on demand while the engine is open; the parent's
    environment carries the single-thread settings only during that time.
    """

    name = "process"

    def __init__(self, workers: int | None = None):
        super().__init__(workers)
        self._pool: ProcessPoolExecutor | None = None
        self._env = _ThreadEnv()
        self._term = _TermHandler()

    def start(self) -> None:
        if self._pool is None:
            self._env.set()
            self._term.install()
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
                initargs=(os.getpid(),),  # workers die with this process (SIGKILL included)
            )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._term.restore()
        self._env.restore()

    def release(self, futures: set, aborting: bool) -> None:
        # On an abort the engine kills its workers next (``abort``), which fails every pending
        # future with BrokenProcessPool; cancelling them first races with the pool's manager
        # thread (CPython 3.11 then reports InvalidStateError from that thread).
        if not aborting:
            super().release(futures, aborting)

    def worker_pids(self) -> list[int]:
        """Process ids of the pool's live worker processes."""
        procs = getattr(self._pool, "_processes", None) or {}
        return [p.pid for p in list(procs.values()) if p.is_alive()]

    def abort(self) -> None:
        """Kill the worker processes (their runs are lost; finished rows are already written)
        and shut the pool down without waiting for running calls."""
        if self._pool is not None:
            procs = getattr(self._pool, "_processes", None) or {}  # CPython's pid -> Process map
            for proc in list(procs.values()):
                with contextlib.suppress(Exception):
                    proc.kill()
            for proc in list(procs.values()):
                with contextlib.suppress(Exception):
                    proc.join(timeout=5)
        self.close()

    def submit(self, fn: Callable[[Any], Any], item: Any) -> Any:
        assert self._pool is not None, "engine not started"
        return self._pool.submit(fn, item)

    def wait_first(self, futures: set) -> tuple[set, set]:
        done, not_done = _cf_wait(futures, return_when=FIRST_COMPLETED)
        return set(done), set(not_done)


class DaskEngine(Engine):
    """Dask distributed: an existing scheduler, or a local cluster of ``workers`` processes.

    Parameters
    ----------
    scheduler : str or None
        Address of a running scheduler (``tcp://host:8786``). ``None`` starts a
        :class:`distributed.LocalCluster` with ``workers`` processes of one thread each.
    workers : int or None
        Local cluster size (ignored with ``scheduler``); default: the number of CPUs.
    connect_timeout_s : float
        How long to wait for the scheduler before giving up with :class:`~isci.errors.IsciIOError`
        (exit status 5); default :data:`CONNECT_TIMEOUT_S`.

    An address that is not of the form ``[protocol://]host:port`` is refused at once
    (``InputError``, exit status 2).
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None,
                 connect_timeout_s: float | None = None):
        super().__init__(workers)
        if scheduler is not None:
            check_scheduler_address(scheduler)
        connect_timeout_s = CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s
        if isinstance(connect_timeout_s, bool) or not (isinstance(connect_timeout_s, (int, float))
                                                      and 0 < connect_timeout_s <= 3600):
            raise InputError("--connect-timeout", connect_timeout_s, "must be a number of seconds in (0, 3600]")
        self.scheduler = scheduler
        self.connect_timeout_s = connect_timeout_s
        self._client = None
        self._cluster = None
        self._env = _ThreadEnv()

    def start(self) -> None:
        if self._client is not None:
            return
        from distributed import Client, LocalCluster

        # the nanny writes its pre-spawn environment into os.environ; restored on close
        self._env.set()
        try:
            # a SIGTERM while Dask starts its cluster would leave it half-built (and Dask's exit hook
            # then prints a traceback): take it once the cluster is up, and close it cleanly
            with termination_deferred():
                self._start_dask(Client, LocalCluster)
        except BaseException:
            self.close()
            raise

    def _start_dask(self, Client, LocalCluster) -> None:
        if self.scheduler is not None:
            try:
                self._client = Client(self.scheduler, timeout=f"{self.connect_timeout_s}s")
            except (OSError, TimeoutError) as err:
                why = " ".join(str(err).split())[:200] or type(err).__name__
                raise IsciIOError(self.scheduler, "cannot connect to scheduler",
                                  f"no answer within {self.connect_timeout_s:g} s ({why}); "
                                  "check the address or raise --connect-timeout") from None
            self._client.run(_worker_init)
        else:
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
                env=dict(SINGLE_THREAD_ENV),
            )
            self._client = Client(self._cluster)

    def capacity(self) -> int:
        if self._client is None:
            return self.workers
        info = self._client.scheduler_info()
        n = sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values())
        return max(1, n)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
        self._env.restore()

    def submit(self, fn: Callable[[Any], Any], item: Any) -> Any:
        assert self._client is not None, "engine not started"
        return self._client.submit(fn, item, pure=False)

    def wait_first(self, futures: set) -> tuple[set, set]:
        from distributed import wait

        res = wait(list(futures), return_when="FIRST_COMPLETED")
        return set(res.done), set(res.not_done)

    def describe(self) -> dict:
        d = super().describe()
        d["scheduler"] = self.scheduler or "local-cluster"
        return d


#: Default bound on the wait for a Dask scheduler, s (``--connect-timeout``).
CONNECT_TIMEOUT_S = 5.0

_ADDRESS = re.compile(r"^(?:(tcp|tls|ucx|inproc|ws|wss)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?/?$")


def check_scheduler_address(address: str) -> str:
    """``address`` if it looks like a scheduler address (``[protocol://]host[:port]``), else a
    one-line ``InputError`` naming ``--scheduler`` (no connection is attempted)."""
    m = _ADDRESS.match(address.strip()) if isinstance(address, str) else None
    if m is None or (m.group(1) != "inproc" and m.group(3) is not None and not 0 < int(m.group(3)) < 65536):
        raise InputError("--scheduler", address, "must be an address such as tcp://host:8786")
    return address


def make_engine(engine: str | None = None, workers: int | None = None, scheduler: str | None = None,
                connect_timeout_s: float | None = None) -> Engine:
    """Engine from CLI choices: ``--scheduler`` implies Dask; default is the process pool."""
    if engine not in (None, "process", "dask"):
        raise InputError("--engine", engine, "must be 'process' or 'dask'")
    if scheduler is not None:
        if engine == "process":
            raise InputError("--scheduler", scheduler, "needs --engine dask (or no --engine)")
        if workers is not None:
            raise InputError("--workers", workers, "give --workers or --scheduler, not both")
        return DaskEngine(scheduler=scheduler, connect_timeout_s=connect_timeout_s)
    if engine == "dask":
        return DaskEngine(workers=workers)
    return LocalProcessEngine(workers=workers)

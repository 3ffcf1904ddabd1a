"""Where a study's tasks run: in this process, on a local Dask cluster, or on an existing one.

``workers=0`` runs every task here, one after another (no Dask: what the reproduction and the
tests of determinism use as the reference). Otherwise a :class:`distributed.LocalCluster` of
``workers`` single-threaded processes bound to 127.0.0.1 (dashboard off unless asked), or, with
``scheduler``, a running ``dask scheduler`` and its workers (docs/studies.md). The driver alone
writes results: workers need swarmfield installed, not the study's folder.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import warnings
from collections.abc import Callable, Iterator

from swarmfield.errors import Interrupted, ScenarioError, SwarmfieldWarning
from swarmfield.extras import install_hint
from swarmfield.runtime import stop_requested
from swarmfield.version import __version__

__all__ = [
    "Executor",
    "open_executor",
    "default_workers",
    "max_workers",
    "local_workers",
    "stop_poll",
    "one_thread_in_a_worker",
]

#: How long the driver waits for an existing scheduler to answer, s.
CONNECT_TIMEOUT_S = 10


def default_workers() -> int:
    """One worker process per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """The most processes a local cluster starts: one per core (each runs one single-threaded task;
    more would only share the cores, each process costing its own memory)."""
    return default_workers()


def local_workers(workers: int | None) -> int:
    """The processes of a local cluster for ``--workers`` (None: one per core), capped at
    :func:`max_workers` with a :class:`~swarmfield.errors.SwarmfieldWarning` that says so."""
    n = workers or default_workers()
    bound = max_workers()
    if n > bound:
        warnings.warn(
            SwarmfieldWarning(f"--workers {n} is more than the {bound} cores this process may use: starting {bound}"),
            stacklevel=2,
        )
        n = bound
    return n


def stop_poll() -> None:
    """What the executors poll while they wait: a stop the CLI requested (SIGINT, SIGTERM) raises
    :class:`~swarmfield.errors.Interrupted`, and whatever is still running is cancelled."""
    if (signum := stop_requested()) is not None:
        raise Interrupted(signum)


def one_thread_in_a_worker() -> None:
    """In a Dask worker, the compiled kernels use one thread: the cluster runs one task per core, and
    the kernels' own threads would only contend for it. In this process they keep their threads."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):  # no dask, or not inside a worker
        return
    import numba

    numba.set_num_threads(1)


class Executor:
    """Runs ``fn(item)`` for items and yields ``(item, result or exception)`` as they finish.

    ``poll`` is called about every 0.2 s while waiting: it raises to stop (the driver's stop
    request), and whatever is still running is cancelled.
    """

    def __init__(self, client=None, cluster=None, description: str = "this process"):
        self.client, self.cluster, self.description = client, cluster, description

    @property
    def workers(self) -> int:
        if self.client is None:
            return 1
        return max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))

    def submit(self, fn: Callable, item):
        """Start ``fn(item)``; a handle for :meth:`wait_any` (here, the call is made when waited for)."""
        if self.client is None:
            return _Deferred(fn, item)
        return self.client.submit(fn, item, pure=False)

    def wait_any(self, handles: set, poll: Callable[[], None]) -> list[tuple[object, object]]:
        """Wait until at least one of ``handles`` is done: ``[(handle, result or exception)]``."""
        if self.client is None:
            poll()
            handle = min(handles, key=lambda h: h.order)  # in the order submitted
            return [(handle, handle.call())]
        from distributed import wait

        while True:
            poll()
            try:
                done, _ = wait(list(handles), timeout=0.2, return_when="FIRST_COMPLETED")
            except TimeoutError:  # none finished in 0.2 s: poll again
                continue
            out = []
            for fut in done:
                try:
                    out.append((fut, fut.result()))
                except Exception as exc:  # noqa: BLE001 - handed to the caller, which reports it
                    out.append((fut, exc))
            return out

    def cancel(self, handles) -> None:
        if self.client is not None and handles:
            self.client.cancel(list(handles), force=True)

    def run(self, fn: Callable, items: list, poll: Callable[[], None]) -> Iterator[tuple[object, object]]:
        """``(item, result or exception)`` for every item, as they finish; the rest cancelled on a stop."""
        handles = {self.submit(fn, item): item for item in items}
        pending = set(handles)
        try:
            while pending:
                for handle, result in self.wait_any(pending, poll):
                    pending.discard(handle)
                    yield handles[handle], result
        finally:
            self.cancel(pending)

    def close(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close(timeout=10)
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close(timeout=10)


class _Deferred:
    """A call made when it is waited for (the executor of this process)."""

    _count = 0

    def __init__(self, fn: Callable, item):
        self.fn, self.item = fn, item
        _Deferred._count += 1
        self.order = _Deferred._count

    def call(self):
        try:
            return self.fn(self.item)
        except Exception as exc:  # noqa: BLE001
            return exc


@contextlib.contextmanager
def _children_ignore_sigint():
    """Worker processes started here ignore SIGINT: Ctrl-C reaches the whole terminal's process
    group, and the driver (not every worker at once) must decide what stops and what is kept."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: no signals to manage
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def open_executor(workers: int | None = None, scheduler: str | None = None, dashboard: bool = False) -> Executor:
    """The executor of a study (see the module doc); :class:`ScenarioError` for an unreachable scheduler.

    Checks before returning that the workers run the same swarmfield as this process.
    """
    if scheduler is not None and workers is not None:
        raise ScenarioError("--workers", "give --workers or --scheduler, not both")
    if scheduler is None and workers == 0:
        return Executor()
    if workers is not None and workers < 0:
        raise ScenarioError("--workers", f"must be 0 (this process) or more, got {workers}")
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - the studies extra is not installed
        raise ScenarioError(
            "--workers" if scheduler is None else "--scheduler",
            f"a Dask cluster needs the studies extra: {install_hint('studies')} (or --workers 0 to run here)",
        ) from None
    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler is not None:
        if "://" not in scheduler and ":" not in scheduler:
            raise ScenarioError("--scheduler", f"expected an address like tcp://HOST:8786, got {scheduler!r}")
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ScenarioError("--scheduler", f"cannot reach {scheduler}: {exc}") from None
        executor = Executor(client, None, f"the Dask cluster at {scheduler}")
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            executor.close()
            raise ScenarioError("--scheduler", f"{scheduler} has no workers ({exc})") from None
    else:
        n = local_workers(workers)  # never more processes than cores (--workers 1000 is not a fork bomb)
        with _children_ignore_sigint():
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=":8787" if dashboard else None,
                silence_logs=logging.ERROR,
            )
        client = Client(cluster)
        executor = Executor(client, cluster, f"a local Dask cluster of {n} processes")
    _check_versions(executor)
    return executor


def _version() -> str:
    return __version__


def _check_versions(executor: Executor) -> None:
    """Refuse a cluster whose workers run another swarmfield (their rows would not be this version's)."""
    ours = _version()
    try:
        theirs = executor.client.run(_version)
    except Exception as exc:  # noqa: BLE001 - a worker without swarmfield fails to unpickle the call
        executor.close()
        raise ScenarioError("--scheduler", f"the workers cannot run swarmfield ({type(exc).__name__}: {exc})") from None
    other = {addr: v for addr, v in theirs.items() if v != ours}
    if other:
        executor.close()
        addr, v = next(iter(other.items()))
        raise ScenarioError("--scheduler", f"worker {addr} runs swarmfield {v}, this is {ours}")

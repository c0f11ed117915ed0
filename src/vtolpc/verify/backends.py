"""Where the chunks of ``vtolpc verify`` run: threads of this process, or a Dask cluster.

:func:`run_tasks` takes a list of independent tasks ``(tag, function, args)`` and yields
``(tag, result)`` as each finishes. The caller (:func:`vtolpc.verify.run.run_verify`) writes every
result to disk as it arrives, so an interrupted run keeps what was finished, whichever backend ran
it; the workers never touch the output directory (they need not share a file system with it).

Backends
--------
``ThreadBackend(threads)``
    A thread pool in this process. JAX releases the GIL while a compiled call runs, so ``k``
    threads keep ``k`` cores busy (XLA runs one vmapped call on one core).
``DaskBackend(scheduler=None, workers=None)``
    ``dask.distributed``: with ``scheduler`` an address (``tcp://host:8786``) the tasks go to that
    cluster; otherwise a :class:`distributed.LocalCluster` of ``workers`` worker *processes* (one
    thread each) is started for the run and closed after it. Shared arguments (the controllers
    and the plant) are scattered to the workers once. Every worker must be able to import the
    same ``vtolpc`` (same version and dependencies): results are then the same bits as a local
    run on the same kind of CPU, because every chunk is one call of the same compiled program.
    Needs the ``dask`` extra: ``pip install 'vtolpc[dask]'``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import Any

import jax
import numpy as np

__all__ = ["ThreadBackend", "DaskBackend", "Task", "run_tasks", "dask_available"]


@dataclasses.dataclass(frozen=True)
class Task:
    """One unit of work: ``function(*shared[key] for key in shared_keys, *args)`` tagged ``tag``."""

    tag: Any
    function: Callable
    shared_keys: tuple
    args: tuple


@dataclasses.dataclass(frozen=True)
class ThreadBackend:
    """Run tasks in ``threads`` threads of this process (1: one after another)."""

    threads: int = 1

    def __post_init__(self):
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {self.threads!r}.")

    def describe(self) -> str:
        return f"{self.threads} thread{'s' if self.threads != 1 else ''}"


@dataclasses.dataclass(frozen=True)
class DaskBackend:
    """Run tasks on a Dask cluster: ``scheduler`` address, or a local cluster of ``workers`` processes."""

    scheduler: str | None = None
    workers: int | None = None

    def __post_init__(self):
        if self.scheduler is not None and self.workers is not None:
            raise ValueError("give either a scheduler address or a number of local workers, not both.")
        if self.scheduler is not None and (not isinstance(self.scheduler, str) or not self.scheduler.strip()):
            raise ValueError(f"scheduler must be an address such as 'tcp://host:8786', got {self.scheduler!r}.")
        if self.workers is not None and (
            isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1
        ):
            raise ValueError(f"workers must be an integer >= 1, got {self.workers!r}.")

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"Dask cluster at {self.scheduler}"
        return f"local Dask cluster of {self.workers or 1} worker processes"


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def _require_dask():
    try:
        import distributed
    except ImportError:
        raise ValueError(
            "running on a Dask cluster needs dask.distributed, which is not installed: "
            "pip install 'vtolpc[dask]' (or run without --workers/--scheduler)."
        ) from None
    return distributed


def run_tasks(tasks: Sequence[Task], shared: dict, backend) -> Iterator[tuple]:
    """Yield ``(tag, result)`` for every task as it finishes (in completion order).

    ``shared`` maps keys to objects used by many tasks (sent once to a cluster). If the consumer
    stops early or an exception occurs, tasks not yet started are cancelled; running ones are
    finished (threads) or cancelled (Dask).
    """
    if not tasks:
        return
    if isinstance(backend, ThreadBackend):
        yield from _run_threads(tasks, shared, backend.threads)
    elif isinstance(backend, DaskBackend):
        yield from _run_dask(tasks, shared, backend)
    else:
        raise TypeError(f"backend must be a ThreadBackend or DaskBackend, got {type(backend).__name__}.")


def _call(task: Task, shared: dict):
    return task.function(*(shared[k] for k in task.shared_keys), *task.args)


def _run_threads(tasks, shared, threads):
    if threads == 1 or len(tasks) == 1:
        for t in tasks:
            yield t.tag, _call(t, shared)
        return
    # The first task alone: it compiles the program (once, not once per thread).
    first, rest = tasks[0], tasks[1:]
    yield first.tag, _call(first, shared)
    pool = ThreadPoolExecutor(threads)
    try:
        futures = {pool.submit(_call, t, shared): t.tag for t in rest}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:  # on Ctrl-C or an error: finish the running tasks (their results are lost), drop the rest
        pool.shutdown(wait=True, cancel_futures=True)


def _as_numpy(tree):
    """``tree`` with its JAX arrays as NumPy arrays, which unpickle on a worker with their dtype
    whatever the worker's JAX settings (a JAX array unpickled there would follow its x64 mode)."""
    return jax.tree_util.tree_map(lambda a: np.asarray(a) if isinstance(a, jax.Array) else a, tree)


def _in_x64_mode(x64: bool, function, *args):
    """``function(*args)`` on a worker under this process's float64 mode, scoped to the task
    (``jax.enable_x64``): the worker's process-wide JAX settings are left alone."""
    with jax.enable_x64(x64):
        return function(*args)


def _run_dask(tasks, shared, backend: DaskBackend):
    distributed = _require_dask()
    cluster = None
    if backend.scheduler is None:
        cluster = distributed.LocalCluster(
            n_workers=backend.workers or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(backend.scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"cannot connect to the Dask scheduler at {backend.scheduler}: {exc}.") from None
    futures = {}
    x64 = bool(jax.config.jax_enable_x64)
    try:
        scattered = {k: client.scatter(_as_numpy(v), broadcast=True) for k, v in shared.items()}
        for t in tasks:
            fut = client.submit(
                _in_x64_mode, x64, t.function, *(scattered[k] for k in t.shared_keys), *_as_numpy(t.args), pure=False
            )
            futures[fut] = t.tag
        for fut in distributed.as_completed(list(futures)):
            yield futures[fut], fut.result()
    finally:
        for fut in futures:
            fut.cancel()
        client.close()
        if cluster is not None:
            cluster.close()

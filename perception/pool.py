"""The process's thread pool for compiled kernels: calls on a few threads, results in the callers' order.

Two stages share their work out here: the classification's blocks of rows (perception.classify)
and the objects of a frame (perception.fit_frame). Each object's fit (:func:`perception.fit.fit_object`) is independent of the others (its own
arrays; the virtual points' draws are seeded per call, no global random state) and spends most of
its time in compiled kernels that release the GIL (perception.fit_kernels, perception.cut_tree,
perception.cloud's visibility test), so two objects fitted on two threads overlap. The results are
put back in the order of the calls, so the output is the same, bit for bit, whatever the number of
workers or the order they finish in.

One pool per process, created on first use and kept (starting threads per frame would cost more
than a small object's fit); it is rebuilt larger if a caller asks for more workers. The calling
thread takes items too (a pool of ``workers - 1``), after its own Python upkeep (``side``), so the
boxes of the small clusters are built while the pool fits. A frame with few points is fitted on
the calling thread alone (:data:`PARALLEL_POINTS`): on a busy machine a second thread only adds
hand-overs of the GIL. ``workers = 1`` (``PerceptionConfig.workers`` or ``$PPC_PERCEPTION_WORKERS``)
keeps perception on one core.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from perception.errors import ConfigError

__all__ = ["PARALLEL_POINTS", "WORKERS_ENV", "default_workers", "run_ordered"]

T = TypeVar("T")
R = TypeVar("R")

# env var: perception's worker count when the config leaves it at 0 (auto)
WORKERS_ENV = "PPC_PERCEPTION_WORKERS"
PARALLEL_POINTS = 20_000  # observed points over all objects below which a frame is fitted serially

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_pid = 0  # the process that made the pool (a forked child has its object but not its threads)


def default_workers(configured: int = 0) -> int:
    """Perception's worker count: ``configured`` when > 0, else ``$PPC_PERCEPTION_WORKERS`` when set, else
    one per CPU this process may run on (``os.sched_getaffinity``)."""
    if configured > 0:
        return configured
    env = os.environ.get(WORKERS_ENV, "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise ConfigError(f"{WORKERS_ENV}: expected an integer >= 1, got {env!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _executor(helpers: int) -> ThreadPoolExecutor:
    global _pool, _pool_size, _pool_pid
    with _lock:
        if _pool is None or _pool_size < helpers or _pool_pid != os.getpid():
            old, _pool = _pool, ThreadPoolExecutor(helpers, thread_name_prefix="ppc-fit")
            if old is not None and _pool_pid == os.getpid():
                old.shutdown(wait=False)
            _pool_size, _pool_pid = helpers, os.getpid()
        return _pool


def run_ordered(
    fn: Callable[[T], R], items: Sequence[T], weights: Sequence[int], workers: int, side: Callable[[], None]
) -> list[R]:
    """``[fn(x) for x in items]``, on up to ``workers`` threads (this one and ``workers - 1`` of the
    pool) when the total ``weight`` (points) is at least :data:`PARALLEL_POINTS`. Each thread takes
    the heaviest item left (the last to finish is then a small one); this thread first runs
    ``side`` (Python upkeep, overlapping the pool's compiled fits). The results are in the order of
    ``items``; an item's exception is raised here."""
    if workers <= 1 or len(items) < 2 or sum(weights) < PARALLEL_POINTS:
        side()
        return [fn(x) for x in items]
    order = sorted(range(len(items)), key=lambda i: -weights[i])
    take = iter(order).__next__  # atomic under the GIL: each item is taken by one thread
    out: list[R] = [None] * len(items)  # type: ignore[list-item]  # every slot is filled below

    def drain() -> None:
        for i in iter(take, None):
            out[i] = fn(items[i])

    helpers = [_executor(workers - 1).submit(drain) for _ in range(min(workers, len(items)) - 1)]
    try:
        side()
        drain()
    finally:
        for h in helpers:  # one not started yet (the pool busy elsewhere) has nothing left to take
            if not h.cancel():
                h.result()  # waits for the items it took; re-raises theirs
    return out

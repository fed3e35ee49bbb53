"""Work spread over local processes, for the problems that split into independent pieces
(a batch's files, a recording's segments). The processes are spawned, not forked: each
starts clean of this process's GTSAM, pybullet and BLAS threads, at a start-up cost of
about a second. Only inputs and results cross between processes, never a graph (a graph
holding a CustomFactor cannot be pickled)."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Sequence

from fgphys.errors import EstimationError, InputError


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        return os.cpu_count() or 1


def checked_jobs(jobs: int | None, default: int | None = None) -> int | None:
    """`jobs` as given on a command line (`--jobs`), else `default`."""
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs: {jobs} is not a number of processes (at least 1)")
    return default if jobs is None else jobs


@contextlib.contextmanager
def process_pool(jobs: int):
    """A pool of `jobs` spawned processes, shut down on leaving. Left by an exception (an
    interrupt, or a piece's error that ends the whole call), its workers are stopped
    first: the pieces they still run are wanted by nobody, and waiting for them would hold
    an interrupt for as long as the largest piece takes."""
    pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
    try:
        yield pool
    except BaseException:
        _stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    # the executor keeps its processes to itself (Python 3.14 adds terminate_workers)
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


def map_in_processes(work: Callable, tasks: Sequence, jobs: int,
                     cost: Callable | None = None) -> list:
    """`[work(task) for task in tasks]`, the same results in the same order, on up to `jobs`
    processes (here, where that is one or there is one task). `cost(task)` orders the
    submissions, the dearest first, so that the longest piece does not start last. A
    process that dies (a crash in native code) is an EstimationError, not the end of this
    one."""
    if jobs <= 1 or len(tasks) <= 1:
        return [work(task) for task in tasks]
    order = range(len(tasks))
    if cost is not None:
        order = sorted(order, key=lambda i: -cost(tasks[i]))
    with process_pool(min(jobs, len(tasks))) as pool:
        futures = {i: pool.submit(work, tasks[i]) for i in order}
        try:
            return [futures[i].result() for i in range(len(tasks))]
        except BrokenProcessPool:
            raise EstimationError("a worker process died (a crash in native code); run with "
                                  "one job to see where") from None

import multiprocessing
import os
import signal
import time

import pytest

from fgphys.errors import EstimationError, InputError
from fgphys.estimate.processes import checked_jobs, map_in_processes


def _square(x: int) -> int:
    return x * x


def _die(x: int) -> int:
    if x == 2:
        os._exit(3)  # a crash in native code ends its process without a Python error
    return x


def test_the_results_come_back_in_the_tasks_order_whatever_runs_first():
    tasks = [3, 1, 4, 1, 5]
    assert map_in_processes(_square, tasks, 2, cost=lambda x: x) == [9, 1, 16, 1, 25]
    assert map_in_processes(_square, tasks, 1) == [9, 1, 16, 1, 25]


def test_a_worker_that_dies_is_an_estimation_error_here():
    with pytest.raises(EstimationError, match="worker process died"):
        map_in_processes(_die, [1, 2, 3], 2)


def test_jobs_must_be_a_number_of_processes():
    assert checked_jobs(None, 4) == 4 and checked_jobs(2, 4) == 2
    with pytest.raises(InputError, match="at least 1"):
        checked_jobs(0)


def _sleep_then_mark(folder: str) -> None:
    time.sleep(SLEEP_S)
    with open(os.path.join(folder, f"{os.getpid()}.done"), "w"):
        pass


SLEEP_S = 20.0


def test_an_interrupt_stops_the_running_pieces_instead_of_waiting_for_them(tmp_path):
    """SIGINT to this process alone (not to its group, as a terminal's Ctrl-C is): the
    pieces running on the workers are stopped, not waited for."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    signal.setitimer(signal.ITIMER_REAL, 2.0)
    try:
        with pytest.raises(KeyboardInterrupt):
            map_in_processes(_sleep_then_mark, [str(tmp_path)] * 2, 2)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    time.sleep(0.5)
    assert not list(tmp_path.glob("*.done"))  # no piece ran to its end
    assert not multiprocessing.active_children()  # and no worker is left behind

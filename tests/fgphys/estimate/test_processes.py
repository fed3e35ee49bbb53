import os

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

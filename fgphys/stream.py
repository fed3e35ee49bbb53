"""`fgphys stream`: observations fed time by time to the fixed-lag smoother, each causal
estimate written as it was when its time arrived (a row at a time, so memory stays
constant) and, if asked, logged to rerun with the step's wall time. From a file the rows of
one time are its candidates; from live input (`-`, a detector's pipe) each row is a time,
estimated and written (flushed) before the next is read."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TextIO

import numpy as np

from fgphys.errors import InputError
from fgphys.estimate.fixed_lag import FixedLagSmoother
from fgphys.io.estimate_csv import EstimateRowWriter, LiveRowWriter
from fgphys.io.live_rows import live_rows
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene


def stream_to_csv(obs: Observations, scene: Scene, model: str, lag_s: float,
                  path: str | Path | TextIO, backend: str = "isam2", log=None) -> tuple[int, int]:
    """Stream `obs` through a FixedLagSmoother into EST.csv at `path` (written whole or not
    at all; an open text stream such as standard output gets each row as it is made) and
    the rerun `log`, if one is given. Returns (times, inlier times)."""
    if obs.pixels:
        raise InputError("pixel observations u,v: the fixed-lag smoother takes world positions; "
                         "use `fgphys smooth` for pixels")
    if obs.q_world is not None:
        raise InputError("orientation columns qw,qx,qy,qz: the fixed-lag smoother estimates "
                         "positions only; use `fgphys smooth` for poses")
    smoother = FixedLagSmoother(scene, model, lag_s, backend)
    writer = LiveRowWriter if hasattr(path, "write") else EstimateRowWriter
    with writer(path, obs.dim) as out:
        return run_stream(smoother, file_steps(obs), out, log)


def stream_live(source: TextIO, scene: Scene, model: str, lag_s: float,
                target: str | Path | TextIO, backend: str = "isam2", log=None) -> tuple[int, int]:
    """Stream rows from `source` as they arrive into `target` (a path, or an open text
    stream such as standard output), each estimate flushed before the next row is read. A
    bad row raises InputError after the rows before it were written."""
    smoother = FixedLagSmoother(scene, model, lag_s, backend)  # bad settings: no file made
    with LiveRowWriter(target, scene.dim) as out:
        return run_stream(smoother, live_rows(source, scene.dim), out, log)


def file_steps(obs: Observations) -> Iterator[tuple[float, np.ndarray, np.ndarray]]:
    """(t_s, candidates, scores) per distinct time of `obs` (no candidates where a time
    was not observed)."""
    times, row_time = obs.times()
    starts = np.searchsorted(row_time, np.arange(len(times)))
    ends = np.r_[starts[1:], len(row_time)]
    for k, t in enumerate(times):
        rows = np.arange(starts[k], ends[k])
        rows = rows[obs.observed[rows]]
        yield float(t), obs.p_world[rows], obs.score[rows]


def run_stream(smoother: FixedLagSmoother, steps: Iterable, out, log=None) -> tuple[int, int]:
    """Each step's estimate into `out` (and `log`); returns (times, inlier times)."""
    count = inliers = 0
    model = smoother.model.name
    for k, (t, z, w) in enumerate(steps):
        start = time.perf_counter()
        est = smoother.add(t, z, w)
        if log is not None:
            log.log_stream_step(model, k, est, z, 1000.0 * (time.perf_counter() - start))
        out.write(t, est.p_world, est.sd_world, est.v_world, est.inlier)
        count += 1
        inliers += bool(est.inlier)
    out.commit()
    return count, inliers

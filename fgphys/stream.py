"""`fgphys stream`: observations fed time by time to the fixed-lag smoother, each causal
estimate written as it was when its time arrived (a row at a time, so memory stays
constant) and, if asked, logged to rerun with the step's wall time."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fgphys.errors import InputError
from fgphys.estimate.fixed_lag import FixedLagSmoother
from fgphys.io.estimate_csv import EstimateRowWriter
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene


def stream_to_csv(obs: Observations, scene: Scene, model: str, lag_s: float, path: str | Path,
                  backend: str = "isam2", log=None) -> tuple[int, int]:
    """Stream `obs` through a FixedLagSmoother into EST.csv at `path` (and the rerun `log`,
    if one is given). Returns (times, inlier times)."""
    if obs.pixels:
        raise InputError("pixel observations u,v: the fixed-lag smoother takes world positions; "
                         "use `fgphys smooth` for pixels")
    if obs.q_world is not None:
        raise InputError("orientation columns qw,qx,qy,qz: the fixed-lag smoother estimates "
                         "positions only; use `fgphys smooth` for poses")
    smoother = FixedLagSmoother(scene, model, lag_s, backend)
    times, row_time = obs.times()
    starts = np.searchsorted(row_time, np.arange(len(times)))
    ends = np.r_[starts[1:], len(row_time)]
    count = inliers = 0
    with EstimateRowWriter(path, obs.dim) as out:
        for k, t in enumerate(times):
            rows = np.arange(starts[k], ends[k])
            rows = rows[obs.observed[rows]]
            start = time.perf_counter()
            est = smoother.add(t, obs.p_world[rows], obs.score[rows])
            if log is not None:
                log.log_stream_step(model, k, est, obs.p_world[rows],
                                    1000.0 * (time.perf_counter() - start))
            out.write(t, est.p_world, est.v_world, est.inlier)
            count += 1
            inliers += bool(est.inlier)
        out.commit()
    return count, inliers

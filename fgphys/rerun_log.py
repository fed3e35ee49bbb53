"""Rerun logging of a run: observations (inliers and outliers apart), the truth when
known, each model's estimate (a line strip, and a point per time on the `frame` and `time`
timelines) and the optimiser's cost per iteration. The log is written to a temporary file
and renamed into place when closed, so a failed run leaves no half-written `.rrd`.

Entity layout:
  world/observations/all             every observed point (static)
  world/truth                        the true trajectory, when known (static line strip)
  world/<model>/estimate             the estimated trajectory (static line strip)
  world/<model>/position             the estimate at each time (frame, time timelines)
  world/<model>/inliers, /outliers   the observations that model used and rejected (static)
  plots/<model>/cost                 graph error per LM iteration (`iteration` timeline)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from fgphys.atomic import commit, discard, temporary_beside

TRUTH_COLOR = (40, 200, 80)
OBS_COLOR = (160, 160, 160)
INLIER_COLOR = (230, 60, 60)
OUTLIER_COLOR = (90, 90, 90)
MODEL_COLORS = {
    "none": (200, 200, 200), "cd": (255, 170, 0), "cv": (180, 80, 255),
    "ballistic": (0, 200, 255), "bounce-local": (60, 120, 255), "bounce-global": (20, 40, 200),
}


class RunLog:
    def __init__(self, path: str | Path, application_id: str = "fgphys"):
        self.path = Path(path)
        self._tmp = temporary_beside(self.path)
        self.rec = rr.RecordingStream(application_id, recording_id="fgphys-run")
        self.rec.save(self._tmp)

    def _points(self, p_world, **kwargs):
        p_world = np.asarray(p_world, dtype=float)
        return (rr.Points2D if p_world.shape[1] == 2 else rr.Points3D)(p_world, **kwargs)

    def _strip(self, p_world, **kwargs):
        p_world = np.asarray(p_world, dtype=float)
        return (rr.LineStrips2D if p_world.shape[1] == 2 else rr.LineStrips3D)([p_world], **kwargs)

    def log_observations(self, obs) -> None:
        self.rec.log("world/observations/all",
                     self._points(obs.p_world[obs.observed], colors=OBS_COLOR), static=True)

    def log_truth(self, p_world) -> None:
        self.rec.log("world/truth", self._strip(p_world, colors=TRUTH_COLOR), static=True)

    def log_estimate(self, obs, result) -> None:
        name = result.model
        color = MODEL_COLORS.get(name, (255, 255, 255))
        self.rec.log(f"world/{name}/estimate", self._strip(result.p_world, colors=color),
                     static=True)
        used = np.zeros(len(obs.t_s), dtype=bool)
        used[result.chosen_row[result.inlier == 1.0]] = True
        rejected = obs.observed & ~used
        self.rec.log(f"world/{name}/inliers",
                     self._points(obs.p_world[used], colors=INLIER_COLOR), static=True)
        self.rec.log(f"world/{name}/outliers",
                     self._points(obs.p_world[rejected], colors=OUTLIER_COLOR), static=True)
        for k, t in enumerate(result.t_s):
            self.rec.set_time("frame", sequence=k)
            self.rec.set_time("time", duration=float(t))
            self.rec.log(f"world/{name}/position",
                         self._points(result.p_world[k:k + 1], colors=color, radii=0.05))
        self.rec.reset_time()
        for i, cost in enumerate(result.costs):
            self.rec.set_time("iteration", sequence=i)
            self.rec.log(f"plots/{name}/cost", rr.Scalars(float(cost)))
        self.rec.reset_time()

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
        commit(self._tmp, self.path)

    def abandon(self) -> None:
        self.rec.disconnect()
        discard(self._tmp)

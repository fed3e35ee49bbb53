"""The batch smoother's front: `smooth()` estimates the whole trajectory behind a set of
observations with a named model of a scene. Positions go to the translational smoother
(fgphys.estimate.positions); poses (observations with orientations) to the pose smoother
(fgphys.estimate.pose), which fits the positions the same way and the spin on their
inliers."""

from __future__ import annotations

from fgphys.errors import InputError
from fgphys.estimate.pose import smooth_pose
from fgphys.estimate.positions import smooth_positions
from fgphys.estimate.recording import smooth_recording
from fgphys.estimate.result import SmootherResult
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene


def smooth(obs: Observations, scene: Scene, model_name: str, covariances: bool = False,
           seed_model: str | None = None, jobs: int = 1) -> SmootherResult:
    """Estimate the trajectory behind `obs` with the named model of `scene`.

    `covariances` asks for each state's marginal covariance (`result.covariance`).
    `seed_model` names another model to initialise with: its RANSAC picks the inliers and
    its trajectory (refitted to them) is the start that `model_name` refines (the paper's
    Fig. 5: every model seeded by the collision model). `none` ignores it: it takes the
    best-scored observation at each time as it is. `jobs`: the processes a recording's
    segments are solved on (`[estimator] held_model`; fgphys.estimate.recording)."""
    cameras = ((scene.camera,) if scene.camera is not None else ()) + scene.cameras
    if any(c.rolling_shutter for c in cameras):
        # a video's rows are moved to their frame's time by `track`; a file of
        # observations can say each one's own time
        raise InputError("camera.readout_s: a rolling shutter is undone by fgphys track; "
                         "for observations, give each row the time its row was read")
    if scene.estimator.held_model is not None:
        if obs.q_world is not None:
            raise InputError("estimator.held_model: cutting a recording into segments takes "
                             "positions; these observations have orientations")
        return smooth_recording(obs, scene, model_name, covariances, jobs)
    if obs.q_world is not None:
        return smooth_pose(obs, scene, model_name, covariances, seed_model)
    return smooth_positions(obs, scene, model_name, covariances, seed_model)

"""Observations that the scene makes impossible are bad input, not data to fit: a ball seen
mostly below the floor's contact plane (a floor height, a radius or gravity's sign that is
wrong) or mostly inside an obstacle. Left to the solve, such a scene runs to a silent
nonsense estimate; here it is one line naming the key to check. A margin of RANSAC's
inlier threshold keeps noise and outliers from tripping it: a ball rolling on the floor has
half its noisy observations below the contact plane, by about the noise."""

from __future__ import annotations

import numpy as np

from fgphys.errors import EstimationError, InputError
from fgphys.estimate.ransac import default_threshold
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene, floor_normal

IMPOSSIBLE_SHARE = 0.5  # more than this share of the observations: the scene is wrong
# An estimate from pixels deeper than this under the floor's contact plane at an inlier
# time, or behind its camera, is not the ball: a model the pixels do not fit, whose depth
# ran off along the rays
UNDER_FLOOR_M = 0.05


def check_against_scene(obs: Observations, scene: Scene, model) -> None:
    """InputError where most observations lie below the floor or inside a box that the
    model (a fgphys.estimate.models.ModelChoice) would bounce them off."""
    if not model.spec.floor or obs.pixels:  # a pixel is a ray, anywhere along it
        return
    p = obs.p_world[obs.observed]
    margin = scene.estimator.ransac_threshold or default_threshold(obs)
    up = floor_normal(scene)
    if scene.floor_height is not None and scene.radius is not None and up is not None:
        contact = scene.floor_height + scene.radius
        below = int(np.sum(p @ up < contact - margin))
        if below > IMPOSSIBLE_SHARE * len(p):
            raise InputError(f"world.floor_height: {below} of {len(p)} observations lie more "
                             f"than {margin:.3g} m below the floor's contact plane "
                             f"(floor_height + ball.radius = {contact:g} m along -gravity): "
                             "is the floor, the radius or gravity's direction wrong?")
    for i, box in enumerate(scene.boxes):
        depth = np.min(np.asarray(box.half_extents) - np.abs(p - np.asarray(box.center)), axis=1)
        inside = int(np.sum(depth > margin))
        if inside > IMPOSSIBLE_SHARE * len(p):
            raise InputError(f"world.box[{i}]: {inside} of {len(p)} observations lie more than "
                             f"{margin:.3g} m inside the box: is its center or size wrong?")


class OutOfView(EstimationError):
    """An estimate from pixels with the ball behind a camera or under the floor."""


def check_in_view(problem, result) -> None:
    """OutOfView where an estimate from pixels (`problem.measure`, a
    fgphys.estimate.measurement.Pixels) has the ball behind the camera that saw it, or under
    the scene's floor, at a time it was seen: the model does not fit what the cameras saw
    (or RANSAC drew badly), and the depth is nonsense."""
    measure = problem.measure
    rows = np.flatnonzero(result.inlier[problem.row_time] == 1.0)
    rows = rows[problem.obs.observed[rows]]
    p = result.p_world[problem.row_time[rows]]
    behind = int(np.sum(measure.depths(p, problem.which(rows)) <= 0.0))
    under = 0 if measure.floor is None else int(np.sum(p @ measure.floor[0]
                                                       < measure.floor[1] - UNDER_FLOOR_M))
    if behind or under:
        where = "behind the camera" if behind else "under the floor"
        raise OutOfView(f"model '{result.model}': the estimate has the ball {where} at "
                        f"{behind or under} of its {len(rows)} inlier times: the model "
                        "does not fit the pixels (a bounce, a hit? try a bounce model)")

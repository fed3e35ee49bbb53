"""What an observation measures of a state, and how far a state is from it: a world position
(`Points`), or a pixel in one of the scene's calibrated cameras (`Pixels`). RANSAC, the
gate, the noise estimates and the graph's observation factors all go through one of these,
so that the smoother is the same whether the ball was seen as points or as pixels. Residuals
are in the measurement's own units (metres or pixels); the observation sigma is too."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factors.observation import observation_noise, point_factor
from factors.projection import PinholeCamera, projection_factor, rollout_projection_factor
from factors.rollout import rollout_point_factor
from fgphys.errors import InputError
from fgphys.estimate.pixel_samples import PIXEL_SAMPLE
from fgphys.io.observations import Observations
from fgphys.io.scene import CameraSettings, Scene, floor_normal


@dataclass(frozen=True)
class Points:
    """Observed positions: the state's first `size` entries, to the metre."""

    size: int  # the world's dimension

    linear = True  # a Gaussian observation is a linear factor (fgphys.estimate.chain_lm)
    unit = "m"

    def min_sample(self, model) -> int:
        return model.min_sample

    def predict(self, p_world: np.ndarray, which=None) -> np.ndarray:
        return p_world

    def jacobians(self, p_world: np.ndarray, which=None) -> np.ndarray:
        """d z / d p_world per row, (n, size, dim)."""
        return np.broadcast_to(np.eye(self.size), (len(p_world), self.size, self.size))

    def noise(self, sigma, score, kernel, kernel_scale, state_dim=None):
        return observation_noise(self.size, sigma, float(score), kernel, kernel_scale, state_dim)

    def state_factor(self, key, z, which, state_dim, noise):
        return point_factor(key, z, state_dim, noise)

    def rollout_factor(self, rollout, anchor_key, k, z, which, noise, theta_key=None):
        return rollout_point_factor(rollout, anchor_key, k, z, noise, theta_key)

    def metres_per_unit(self, p_world: np.ndarray, which=None) -> float:
        return 1.0


@dataclass(frozen=True)
class Pixels:
    """Observed pixels, each row in its own camera (`which`: the camera's index)."""

    cameras: tuple[PinholeCamera, ...]
    # the scene's floor as (up, the ball centre's lowest height along it), or None: no ball
    # is seen below it, whatever its model knows of floors
    floor: tuple[np.ndarray, float] | None = None

    size = 2
    linear = False
    unit = "px"

    def min_sample(self, model) -> int:
        return PIXEL_SAMPLE

    def predict(self, p_world: np.ndarray, which) -> np.ndarray:
        out = np.empty((len(p_world), 2))
        for c, camera in enumerate(self.cameras):
            mine = np.asarray(which) == c
            if mine.any():
                out[mine] = camera.project(p_world[mine])
        return out

    def jacobians(self, p_world: np.ndarray, which) -> np.ndarray:
        """d uv / d p_world per row, (n, 2, 3), px/m."""
        return np.array([self.cameras[c].project_with_jacobian(p)[1]
                         for p, c in zip(np.asarray(p_world, dtype=float), which)]).reshape(-1, 2, 3)

    def noise(self, sigma, score, kernel, kernel_scale, state_dim=None):
        return observation_noise(2, sigma, float(score), kernel, kernel_scale)

    def state_factor(self, key, z, which, state_dim, noise):
        return projection_factor(key, z, state_dim, self.cameras[int(which)], noise)

    def rollout_factor(self, rollout, anchor_key, k, z, which, noise, theta_key=None):
        return rollout_projection_factor(rollout, anchor_key, k, z, self.cameras[int(which)],
                                         noise, theta_key)

    def metres_per_unit(self, p_world: np.ndarray, which) -> float:
        """What a pixel is in metres where the ball is: depth over focal length, the median
        over the rows (for noise levels that are metric, the dynamics')."""
        scale = [camera.depth(p) / (0.5 * (camera.fx_px + camera.fy_px))
                 for p, camera in zip(np.asarray(p_world, dtype=float),
                                      (self.cameras[c] for c in which))]
        return float(np.median(np.abs(scale))) if scale else 1.0

    def depths(self, p_world: np.ndarray, which) -> np.ndarray:
        return np.array([self.cameras[c].depth(p) for p, c in zip(p_world, which)])


def pinhole_camera(settings: CameraSettings) -> PinholeCamera:
    cx, cy = settings.principal_px
    return PinholeCamera(settings.fx_px, settings.fy_px, cx, cy, settings.rvec, settings.tvec,
                         settings.distortion, settings.image_size, settings.name)


def camera_names(scene: Scene) -> tuple:
    """The names the `camera` column may take (None for a single unnamed camera); () where
    the scene has no pinhole camera (observations are then world positions)."""
    return tuple(c.name for c in scene.pinhole_cameras)


def measurement_of(obs: Observations, scene: Scene):
    """The measurement the observations are: pixels through the scene's cameras, or points."""
    if not obs.pixels:
        return Points(obs.dim)
    cameras = scene.pinhole_cameras
    if not cameras:
        raise InputError("pixel observations need a pinhole [camera] (or [[cameras]]) in the scene")
    if scene.dim != 3:
        raise InputError("pixel observations: a pinhole camera sees a 3D world; world.gravity "
                         "needs 3 numbers")
    up = floor_normal(scene)
    floor = None
    if scene.floor_height is not None and up is not None:
        floor = (up, scene.floor_height + (scene.radius or 0.0))
    return Pixels(tuple(pinhole_camera(c) for c in cameras), floor)

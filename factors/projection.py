"""Perspective observations: a calibrated pinhole camera in OpenCV's conventions (intrinsics in
pixels, the world-to-camera rotation and translation as rvec and tvec, the k1 k2 p1 p2 [k3]
lens distortion) and the factors that compare a state's projected position with a detected
pixel, on one state or through the shared rollout. The projection and its Jacobian are
analytic and equal cv2.projectPoints wherever a point can be seen; nearer than MIN_DEPTH_M,
and behind the camera, the projection carries on finite and smooth (see `_inverse_depth`),
because LM's trial steps and a poor seed do land there."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import cv2
import gtsam
import numpy as np

from factors.jacobians import FactorError, checked
from factors.rollout import Rollout

# The nearest camera-frame depth projected exactly: a centimetre, nearer than any tracked
# ball's centre can be to the lens (its radius alone is more).
MIN_DEPTH_M = 0.01
# cv2.undistortPoints runs five fixed-point iterations unless given criteria (which OpenCV 4
# only takes under another name): Newton steps on the model's own Jacobian finish the job
# whatever the version, each squaring the error of the last.
UNDISTORT_NEWTON_STEPS = 3


def _inverse_depth(z_m):
    """1/z and its derivative, with 1/z continued along its tangent at MIN_DEPTH_M nearer in.

    At z <= 0 a pinhole cannot project: plain division gives inf at z = 0 and, behind the
    camera, the pixel of the point mirrored through the lens (a false minimum as good as the
    true one). The tangent, (2 z0 - z) / z0^2, stays positive, so the image stays finite and
    (before distortion) on the side the point is on; it and its derivative are continuous at
    z0, so LM meets no kink; and it grows the further behind the point is, so the image runs
    off the picture, the residual grows with the depth deficit and its gradient leads the
    point forward. Without distortion, the residual behind the camera vanishes only on the
    observed ray's continuation, within z0 |x'| / 2 of the optical axis (x' the pixel's
    normalised coordinates): millimetres. A clamp at z0 would be flat in z behind the camera,
    with nothing there to lead the point back.

    Distortion stays OpenCV's polynomial everywhere, so far out, as behind the camera, the
    pixels are huge (1e13 px for a point 30 cm aside at the lens, through a common
    5-coefficient lens) but finite. Residuals of millions of pixels or more are too steep
    for GTSAM's default damping (lambda I, lambda at most 1e5) to shorten LM's steps from a
    seed behind the camera; damping scaled to the Hessian (setDiagonalDamping) does."""
    z0 = MIN_DEPTH_M
    if isinstance(z_m, float):  # one point (_project_point): a branch, not two arrays
        return (1.0 / z_m, -1.0 / z_m ** 2) if z_m >= z0 else ((2.0 * z0 - z_m) / z0 ** 2,
                                                               -1.0 / z0 ** 2)
    seen = z_m >= z0
    inverse = np.where(seen, 1.0 / np.maximum(z_m, z0), (2.0 * z0 - z_m) / z0 ** 2)
    return inverse, np.where(seen, -inverse * inverse, -1.0 / z0 ** 2)


@dataclass(frozen=True)
class PinholeCamera:
    """A calibrated perspective camera: p_cam = R p_world + t with R = Rodrigues(rvec),
    then x' = X/Z, y' = Y/Z, OpenCV's radial and tangential distortion, and u = fx x'' + cx,
    v = fy y'' + cy (pixel centres at integers, v down). `distortion` is () for none, or
    OpenCV's (k1, k2, p1, p2) or (k1, k2, p1, p2, k3)."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    rvec: tuple[float, float, float]  # world-to-camera rotation, Rodrigues vector (rad)
    tvec: tuple[float, float, float]  # world-to-camera translation (m)
    distortion: tuple[float, ...]
    image_size: tuple[int, int]  # (width, height) px
    name: str | None = None

    def __post_init__(self):
        put = partial(object.__setattr__, self)
        # cv2 hands rvec and tvec back as (3, 1) arrays: stored as tuples, the camera is
        # hashable and compares by value
        for field_name in ("rvec", "tvec"):
            vector = np.asarray(getattr(self, field_name), dtype=float).reshape(-1)
            if vector.shape != (3,) or not np.isfinite(vector).all():
                raise ValueError(f"camera {field_name}: 3 finite numbers, not {vector}")
            put(field_name, tuple(vector.tolist()))
        distortion = tuple(float(c) for c in np.asarray(self.distortion, dtype=float).reshape(-1))
        if len(distortion) not in (0, 4, 5) or not np.isfinite(distortion).all():
            raise ValueError("camera distortion: (), (k1, k2, p1, p2) or (k1, k2, p1, p2, k3), "
                             f"not {distortion}")
        put("distortion", distortion)
        intrinsics = np.array([self.fx_px, self.fy_px, self.cx_px, self.cy_px], dtype=float)
        if not np.isfinite(intrinsics).all() or intrinsics[:2].min() <= 0.0:
            raise ValueError(f"camera intrinsics: positive focal lengths, not {intrinsics}")
        for field_name, value in zip(("fx_px", "fy_px", "cx_px", "cy_px"), intrinsics.tolist()):
            put(field_name, value)
        width, height = (int(n) for n in self.image_size)
        if width <= 0 or height <= 0:
            raise ValueError(f"camera image_size: (width, height) > 0, not {self.image_size}")
        put("image_size", (width, height))
        rotation = cv2.Rodrigues(np.array(self.rvec))[0]
        put("_coefficients", distortion + (0.0,) * (5 - len(distortion)))  # k3 0 if not given
        for attribute, array in (("_R_cam_world", rotation), ("_t_cam", np.array(self.tvec))):
            array.flags.writeable = False
            put(attribute, array)

    @property
    def R_cam_world(self) -> np.ndarray:
        """The world-to-camera rotation matrix (read-only)."""
        return self._R_cam_world

    @property
    def camera_matrix(self) -> np.ndarray:
        """OpenCV's K."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px],
                         [0.0, 0.0, 1.0]])

    @property
    def camera_centre_world(self) -> np.ndarray:
        """The lens centre in the world (m): -R^T t, where p_cam is zero."""
        return -self._R_cam_world.T @ self._t_cam

    def depth(self, p_world: np.ndarray) -> np.ndarray:
        """Camera-frame Z (m) of points (..., 3): negative behind the camera."""
        return np.asarray(p_world, dtype=float) @ self._R_cam_world[2] + self._t_cam[2]

    def project(self, p_world: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of world points (..., 3): OpenCV's at depths of MIN_DEPTH_M and
        more; nearer, and behind the camera, see _inverse_depth."""
        p_world = np.asarray(p_world, dtype=float)
        if p_world.shape == (3,):
            return self._project_point(p_world, False)[0]
        p_cam = p_world @ self._R_cam_world.T + self._t_cam
        inverse = _inverse_depth(p_cam[..., 2])[0]
        xd, yd, _ = self._distort(p_cam[..., 0] * inverse, p_cam[..., 1] * inverse, False)
        uv_px = np.empty(p_cam.shape[:-1] + (2,))
        uv_px[..., 0] = self.fx_px * xd + self.cx_px
        uv_px[..., 1] = self.fy_px * yd + self.cy_px
        return uv_px

    def project_with_jacobian(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """uv_px (2,) of one world point (3,) and d uv_px / d p_world (2, 3) in px/m."""
        p_world = np.asarray(p_world, dtype=float)
        if p_world.shape != (3,):
            raise ValueError(f"project_with_jacobian: one point (3,), not {p_world.shape}")
        return self._project_point(p_world, True)

    def _project_point(self, p_world, with_jacobian):
        # Python floats from here: a factor asks for one point at a time, and on one point
        # numpy's per-call cost would be most of the work (a tenfold slower factor)
        X, Y, Z = (self._R_cam_world @ p_world + self._t_cam).tolist()
        inverse, d_inverse = _inverse_depth(Z)
        xd, yd, d_distorted = self._distort(X * inverse, Y * inverse, with_jacobian)
        fx, fy = self.fx_px, self.fy_px
        uv_px = np.array([fx * xd + self.cx_px, fy * yd + self.cy_px])
        if not with_jacobian:
            return uv_px, None
        xx, xy, yy = d_distorted
        dx_dz, dy_dz = X * d_inverse, Y * d_inverse  # d (x', y') / d Z
        d_uv_d_cam = np.array([
            [fx * xx * inverse, fx * xy * inverse, fx * (xx * dx_dz + xy * dy_dz)],
            [fy * xy * inverse, fy * yy * inverse, fy * (xy * dx_dz + yy * dy_dz)]])
        return uv_px, d_uv_d_cam @ self._R_cam_world

    def _distort(self, x, y, with_jacobian):
        """OpenCV's x'', y'' of normalised x', y', and if asked d (x'', y'') / d (x', y') as its
        entries (xx, xy, yy): the two off-diagonal ones are equal."""
        if not self.distortion:
            return x, y, ((1.0, 0.0, 1.0) if with_jacobian else None)
        k1, k2, p1, p2, k3 = self._coefficients
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        if not with_jacobian:
            return xd, yd, None
        d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        return xd, yd, (radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x,
                        2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y,
                        radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x)

    def ray(self, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The viewing rays of pixels (..., 2): (origin_world (3,), the camera centre, and
        unit direction_world (..., 3)), undistorted to the model's precision."""
        uv_px = np.asarray(uv_px, dtype=float)
        flat = uv_px.reshape(-1, 2)
        if not len(flat):
            return self.camera_centre_world, np.empty(uv_px.shape[:-1] + (3,))
        normalised = cv2.undistortPoints(flat.reshape(-1, 1, 2), self.camera_matrix,
                                         np.array(self.distortion)).reshape(-1, 2)
        if self.distortion:
            target = (flat - [self.cx_px, self.cy_px]) / [self.fx_px, self.fy_px]
            for _ in range(UNDISTORT_NEWTON_STEPS):
                x, y = normalised[:, 0], normalised[:, 1]
                xd, yd, (xx, xy, yy) = self._distort(x, y, True)
                miss_x, miss_y = xd - target[:, 0], yd - target[:, 1]
                det = xx * yy - xy * xy  # the 2 x 2 solves written out, all pixels at once
                normalised = normalised - np.column_stack(
                    [yy * miss_x - xy * miss_y, xx * miss_y - xy * miss_x]) / det[:, None]
        direction_cam = np.column_stack([normalised, np.ones(len(normalised))])
        direction_world = direction_cam @ self._R_cam_world  # each row R^T d
        direction_world /= np.linalg.norm(direction_world, axis=1, keepdims=True)
        return self.camera_centre_world, direction_world.reshape(uv_px.shape[:-1] + (3,))


def _pixel(uv_px) -> np.ndarray:
    uv_px = np.asarray(uv_px, dtype=float)
    if uv_px.shape != (2,) or not np.isfinite(uv_px).all():
        raise ValueError(f"an observed pixel is 2 finite numbers, not {uv_px}")
    return uv_px


def _two_rows(noise: gtsam.noiseModel.Base, what: str) -> gtsam.noiseModel.Base:
    if noise.dim() != 2:
        raise ValueError(f"{what}: a noise model of {noise.dim()} rows for a pixel (2)")
    return noise


def projection_error(camera: PinholeCamera, uv_px: np.ndarray, state_dim: int,
                     this: gtsam.CustomFactor, values: gtsam.Values, H: list | None
                     ) -> np.ndarray:
    """Projected position (the state's first three entries) minus the observed pixel."""
    state = values.atVector(this.keys()[0])
    if state.size != state_dim:  # H[0]'s columns would not be the variable's
        raise FactorError(f"projection factor: a state of {state.size}, expected {state_dim}")
    if H is None:
        return checked(camera.project(state[:3]), 2, None, "projection") - uv_px
    uv, d_uv_d_p = camera.project_with_jacobian(state[:3])
    jac = np.zeros((2, state_dim))
    jac[:, :3] = d_uv_d_p
    H[0] = checked(jac, 2, state_dim, "projection Jacobian")
    return checked(uv, 2, None, "projection") - uv_px


def projection_factor(key: int, uv_px: np.ndarray, state_dim: int, camera: PinholeCamera,
                      noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """The state's projected position against a detected pixel; `noise` of 2 rows (px)."""
    if state_dim < 3:
        raise ValueError(f"projection factor: a state of {state_dim} has no 3D position")
    return gtsam.CustomFactor(_two_rows(noise, "projection factor"), [key],
                              partial(projection_error, camera, _pixel(uv_px), int(state_dim)))


def rollout_projection_error(rollout: Rollout, k: int, uv_px: np.ndarray, camera: PinholeCamera,
                             this: gtsam.CustomFactor, values: gtsam.Values, H: list | None
                             ) -> np.ndarray:
    """Projected rolled-out position at time k minus the observed pixel; with a second key,
    the rollout's parameters theta. d uv / d p chains onto the rollout's d p / d anchor."""
    keys = this.keys()
    anchor = values.atVector(keys[0])
    theta = values.atVector(keys[1]) if len(keys) > 1 else None
    if H is None:
        return checked(camera.project(rollout.states(anchor, theta)[k, :3]), 2, None,
                       "projection") - uv_px
    states, jacobians = rollout.at(anchor, theta)
    uv, d_uv_d_p = camera.project_with_jacobian(states[k, :3])
    H[0] = checked(d_uv_d_p @ jacobians[k, :3, :], 2, rollout.anchor_dim,
                   "rollout projection Jacobian")
    if theta is not None:
        H[1] = checked(d_uv_d_p @ rollout.theta_jacobians(anchor, theta)[k, :3, :], 2,
                       rollout.parameters.size, "rollout projection parameter Jacobian")
    return checked(uv, 2, None, "projection") - uv_px


def rollout_projection_factor(rollout: Rollout, anchor_key: int, k: int, uv_px: np.ndarray,
                              camera: PinholeCamera, noise: gtsam.noiseModel.Base,
                              theta_key: int | None = None) -> gtsam.CustomFactor:
    """The rolled-out position at time index k against a detected pixel; `noise` of 2 rows."""
    if rollout.model.dim != 3:
        raise ValueError(f"rollout projection factor: a {rollout.model.dim}D model, not 3D")
    if not 0 <= k < len(rollout.t_s):
        raise ValueError(f"rollout projection factor: time index {k} of {len(rollout.t_s)}")
    if theta_key is not None and rollout.parameters is None:
        raise ValueError("rollout projection factor: a theta key for a rollout without parameters")
    keys = [anchor_key] if theta_key is None else [anchor_key, theta_key]
    return gtsam.CustomFactor(_two_rows(noise, "rollout projection factor"), keys,
                              partial(rollout_projection_error, rollout, int(k), _pixel(uv_px),
                                      camera))

"""Accuracy measures: RMS position error against the truth, the paper's pose error (its
translational and rotational parts, in metres, for a sphere), and the Cramer-Rao bound on
the position RMS for the globally parametrised models (the trajectory a function of one
anchor state, observations with isotropic Gaussian noise on known inliers)."""

from __future__ import annotations

import numpy as np

from factors.capabilities import DynamicsModel
from factors.rollout import propagate
from factors.rotation import pose_error_sq, rotation_residuals, sphere_body


def rms(p_est: np.ndarray, p_true: np.ndarray) -> float:
    """Root mean square, over times, of the Euclidean position error."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(p_est) - np.asarray(p_true)) ** 2, axis=1))))


def rotation_angles(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Per time, the angle (rad) of the rotation between estimated and true orientation."""
    return np.linalg.norm(rotation_residuals(q_true, q_est), axis=1)


def pose_rms(p_est, q_est, p_true, q_true, radius: float) -> tuple[float, float]:
    """The paper's pose error of a sphere of `radius`, RMS over times, split into its
    translational part (the centre's error, m) and its rotational part (the rms
    displacement of the ball's points by the rotation error, sqrt(2 (1 - cos theta) 2/5) r,
    m); the whole error is the root of the sum of their squares."""
    volume, inertia = sphere_body(radius)
    rotvec = rotation_residuals(q_true, q_est)
    rotational = pose_error_sq(np.zeros_like(rotvec), rotvec, volume, inertia)
    return rms(p_est, p_true), float(np.sqrt(np.mean(rotational)))


def global_crb_mse(model: DynamicsModel, anchor_state: np.ndarray, t_s: np.ndarray,
                   observed: np.ndarray, sigma: float, weights: np.ndarray | None = None,
                   measure=None, which: np.ndarray | None = None) -> float:
    """Lower bound on the mean (over all times) squared position error of any unbiased
    estimator of the anchor state, from observations at the times flagged `observed`:
    positions, or with a `measure` of pixels (fgphys.estimate.measurement.Pixels) each time
    seen by the camera `which` names, sigma then in pixels."""
    states, jac = propagate(model, np.asarray(anchor_state, float), np.asarray(t_s, float), 0, True)
    d = model.dim
    jp = jac[:, :d, :]
    w = np.ones(len(t_s)) if weights is None else np.asarray(weights, float)
    seen = jp if measure is None else np.einsum(
        "kij,kjl->kil", measure.jacobians(states[:, :d], which), jp)
    fisher = np.einsum("k,kij,kil->jl", w * observed, seen, seen) / sigma ** 2
    cov = np.linalg.inv(fisher)
    return float(np.mean(np.einsum("kij,jl,kil->k", jp, cov, jp)))

"""Accuracy measures: RMS position error against the truth, and the Cramer-Rao bound on
that RMS for the globally parametrised models (the trajectory a function of one anchor
state, observations with isotropic Gaussian noise on known inliers)."""

from __future__ import annotations

import numpy as np

from factors.dynamics import DynamicsModel
from factors.rollout import propagate


def rms(p_est: np.ndarray, p_true: np.ndarray) -> float:
    """Root mean square, over times, of the Euclidean position error."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(p_est) - np.asarray(p_true)) ** 2, axis=1))))


def global_crb_mse(model: DynamicsModel, anchor_state: np.ndarray, t_s: np.ndarray,
                   observed: np.ndarray, sigma: float, weights: np.ndarray | None = None) -> float:
    """Lower bound on the mean (over all times) squared position error of any unbiased
    estimator of the anchor state, from observations at the times flagged `observed`."""
    _, jac = propagate(model, np.asarray(anchor_state, float), np.asarray(t_s, float), 0, True)
    d = model.dim
    jp = jac[:, :d, :]
    w = np.ones(len(t_s)) if weights is None else np.asarray(weights, float)
    fisher = np.einsum("k,kij,kil->jl", w * observed, jp, jp) / sigma ** 2
    cov = np.linalg.inv(fisher)
    return float(np.mean(np.einsum("kij,jl,kil->k", jp, cov, jp)))

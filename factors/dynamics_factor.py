"""The local dynamics factor: ties the states at two consecutive times through a dynamics
model, weighted by the paper's K1 (displacement) and K2 (velocity) or by white-noise
acceleration. Where the model's step is affine (free flight) the factor is GTSAM's own
linear factor, pre-whitened: native code, no Python call per evaluation."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from factors.dynamics import DynamicsModel
from factors.jacobians import checked


def dynamics_noise(model: DynamicsModel, k1: float, k2: float) -> gtsam.noiseModel.Base:
    """Diagonal weights: K1 on each position row, K2 on each velocity row."""
    weights = [k1] * model.dim + [k2] * (model.state_dim - model.dim)
    return gtsam.noiseModel.Diagonal.Sigmas(1.0 / np.sqrt(np.asarray(weights, dtype=float)))


def white_acceleration_covariance(model: DynamicsModel, dt: float, q: float) -> np.ndarray:
    """Covariance of the state change over dt driven by white-noise acceleration of
    intensity q (m^2 s^-3): q [[dt^3/3, dt^2/2], [dt^2/2, dt]] per axis. For a
    position-only state (constant displacement) it is white-noise velocity, q dt."""
    d = model.dim
    if model.state_dim == d:
        return q * dt * np.eye(d)
    block = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
    return np.kron(block, np.eye(d))


def white_acceleration_noise(model: DynamicsModel, dt: float, q: float) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Gaussian.Covariance(white_acceleration_covariance(model, dt, q))


def dynamics_error(model: DynamicsModel, dt: float, this: gtsam.CustomFactor,
                   values: gtsam.Values, H: list | None) -> np.ndarray:
    """dyn(x_i, dt) - x_j: the predicted state at the later time minus its variable."""
    key_i, key_j = this.keys()
    return step_residual(model, dt, values.atVector(key_i), values.atVector(key_j), H)


def step_residual(model: DynamicsModel, dt: float, x_i: np.ndarray, x_j: np.ndarray,
                  H: list | None) -> np.ndarray:
    """dyn(x_i, dt) - x_j, with H[0] and H[1] (the states' Jacobians) filled if asked."""
    n = model.state_dim
    if H is None:
        return checked(model.step(x_i, dt), n, None, f"{model.name} step") - x_j
    predicted, jac = model.step_and_jacobian(x_i, dt)
    H[0] = checked(jac, n, n, f"{model.name} Jacobian")
    H[1] = -np.eye(n)
    return checked(predicted, n, None, f"{model.name} step") - x_j


def dynamics_factor(model: DynamicsModel, key_i: int, key_j: int, dt: float,
                    noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    return gtsam.CustomFactor(noise, [key_i, key_j], partial(dynamics_error, model, float(dt)))


def whitened_affine(A: np.ndarray, b: np.ndarray, noise: gtsam.noiseModel.Base):
    """The blocks of x_j = A x_i + b whitened by the noise's square-root information R:
    (R A, -R, -R b); shared by every step of one length."""
    n = A.shape[0]
    A = checked(A, n, n, "affine dynamics")
    b = checked(b, n, None, "affine dynamics offset")
    R = noise.R()
    return R @ A, -R, -(R @ b)


def linear_dynamics_factor(key_i: int, key_j: int, blocks, origin: gtsam.Values
                           ) -> gtsam.NonlinearFactor:
    """x_j = A x_i + b with the same error as dynamics_factor for an affine model, as a
    linear factor on whitened `blocks` (whitened_affine) about `origin` (zero states): its
    error is exact at any state, and linearising it is free."""
    RA, minus_R, minus_Rb = blocks
    linear = gtsam.JacobianFactor(key_i, RA, key_j, minus_R, minus_Rb,
                                  gtsam.noiseModel.Unit.Create(RA.shape[0]))
    return gtsam.LinearContainerFactor(linear, origin)

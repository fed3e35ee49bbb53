"""The local dynamics factor: ties the states at two consecutive times through a dynamics
model, weighted by the paper's K1 (displacement) and K2 (velocity) or by white-noise
acceleration. Where the model's step is affine (free flight) the factor is GTSAM's own
linear factor, pre-whitened: native code, no Python call per evaluation."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from factors.capabilities import DynamicsModel
from factors.jacobians import checked


def dynamics_noise(model: DynamicsModel, k1: float, k2: float) -> gtsam.noiseModel.Base:
    """Diagonal weights: K1 on each position row, K2 on each velocity row (and the model's
    own, over a second, on any further state: a spin)."""
    d = model.dim
    extra = model.state_dim - 2 * d if model.state_dim > d else 0
    weights = [k1] * d + [k2] * (model.state_dim - d - extra)
    if extra:
        weights += list(1.0 / np.diag(model.extra_covariance(1.0)))
    return gtsam.noiseModel.Diagonal.Sigmas(1.0 / np.sqrt(np.asarray(weights, dtype=float)))


def white_acceleration_covariance(model: DynamicsModel, dt: float, q: float,
                                  contact: bool = False) -> np.ndarray:
    """Covariance of the state change over dt driven by white-noise acceleration of
    intensity q (m^2 s^-3): q [[dt^3/3, dt^2/2], [dt^2/2, dt]] per axis. For a
    position-only state (constant displacement) it is white-noise velocity, q dt. A
    further state's (a spin's) is the model's own; with `contact` (a step on the floor)
    the model's for that noise in contact."""
    d = model.dim
    if model.state_dim == d:
        return q * dt * np.eye(d)
    block = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
    covariance = np.kron(block, np.eye(d))
    if model.state_dim == 2 * d:
        return covariance
    # a spin: its own walk, and on a step on the floor the contact's turn too
    # (factors.capabilities.ExtraState)
    extra = model.extra_covariance(dt, q if contact else None)
    out = np.zeros((model.state_dim, model.state_dim))
    out[:2 * d, :2 * d] = covariance
    out[2 * d:, 2 * d:] = extra
    return out


def white_acceleration_noise(model: DynamicsModel, dt: float, q: float,
                             contact: bool = False) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Gaussian.Covariance(
        white_acceleration_covariance(model, dt, q, contact))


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
    H[1] = _minus_identity(n)
    return checked(predicted, n, None, f"{model.name} step") - x_j


def _minus_identity(n: int) -> np.ndarray:
    # GTSAM copies the Jacobians it is handed, so one read-only array per size serves all
    if n not in _MINUS_IDENTITY:
        minus = -np.eye(n)
        minus.flags.writeable = False
        _MINUS_IDENTITY[n] = minus
    return _MINUS_IDENTITY[n]


_MINUS_IDENTITY: dict[int, np.ndarray] = {}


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


def linear_dynamics_jacobian(key_i: int, key_j: int, blocks) -> gtsam.JacobianFactor:
    """x_j = A x_i + b on whitened `blocks` (whitened_affine) as GTSAM's linear factor: its
    error at the states themselves is dynamics_factor's for an affine model."""
    RA, minus_R, minus_Rb = blocks
    dim = RA.shape[0]
    if dim not in _UNIT:
        _UNIT[dim] = gtsam.noiseModel.Unit.Create(dim)
    return gtsam.JacobianFactor(key_i, RA, key_j, minus_R, minus_Rb, _UNIT[dim])


_UNIT: dict[int, gtsam.noiseModel.Base] = {}  # the blocks are whitened already: one per size


def linear_dynamics_factor(key_i: int, key_j: int, blocks, origin: gtsam.Values
                           ) -> gtsam.NonlinearFactor:
    """linear_dynamics_jacobian as a nonlinear factor about `origin` (zero states): its
    error is exact at any state, and linearising it is free."""
    return gtsam.LinearContainerFactor(linear_dynamics_jacobian(key_i, key_j, blocks), origin)

"""Orientation building blocks: rotations as numpy arrays (quaternions and matrices,
vectorised, for seeding many hypotheses at once), the paper's rigid-body pose error, and
the constant-spin observation factor. A frictionless sphere spins at a constant body rate
w whatever its bounces do, so its orientation at time t is R(t) = R_a Exp(w (t - t_a)):
two GTSAM variables (a Rot3 at the anchor time t_a and a Vector3 spin) carry the whole
rotational trajectory, and every observed orientation is one factor on both. A model that
couples spin and bounce (friction) would put a spin variable per flight segment and a
contact factor between them; the observation factor here stays the same.

Quaternions are (w, x, y, z), Hamilton, rotating body to world; w >= 0 is the canonical
sign (q and -q are one rotation)."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from factors.jacobians import checked

POSE_COSTS = ("geodesic", "paper")
SMALL_ANGLE = 1e-8


def sphere_body(radius: float) -> tuple[float, np.ndarray]:
    """Volume and inertia matrix at unit density of a solid sphere: V = 4/3 pi r^3 and
    I = 2/5 V r^2 (the mass is the volume)."""
    volume = 4.0 / 3.0 * np.pi * radius ** 3
    return volume, 0.4 * volume * radius ** 2 * np.eye(3)


def paper_length(radius: float) -> float:
    """sqrt(w^T I w / V) of a sphere for any unit axis w: the length that turns the paper's
    rotational error 2 (1 - cos theta) w^T I w / V into metres, sqrt(2/5) r."""
    return float(np.sqrt(0.4) * radius)


def pose_error_sq(t_err: np.ndarray, rotvec_err: np.ndarray, volume: float,
                  inertia: np.ndarray) -> np.ndarray:
    """The paper's pose error per unit volume, (|V| t_e^2 + 2 (1 - cos theta_e) w_e^T I w_e)
    / |V|: the mean squared displacement of the body's points between two poses (the
    translation error t_e of the centre of mass and the rotation error theta_e about the
    unit axis w_e). Rows of (..., 3) arrays; its square root is the paper's error in metres."""
    t_err = np.asarray(t_err, float)
    rotvec_err = np.asarray(rotvec_err, float)
    theta = np.linalg.norm(rotvec_err, axis=-1)
    axis = rotvec_err / np.maximum(theta, SMALL_ANGLE)[..., None]
    along = np.einsum("...i,ij,...j->...", axis, np.asarray(inertia, float), axis)
    return np.sum(t_err ** 2, axis=-1) + 2.0 * (1.0 - np.cos(theta)) * along / volume


# -- vectorised rotations (..., 4) quaternions and (..., 3, 3) matrices ------------------

def canonical(q: np.ndarray) -> np.ndarray:
    """Unit quaternions with w >= 0."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """The unit quaternion of rotation vector(s) theta * axis."""
    rotvec = np.asarray(rotvec, float)
    theta = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * theta
    # sin(theta/2)/theta, its series below SMALL_ANGLE (where the quotient loses digits)
    scale = np.where(theta > SMALL_ANGLE, np.sin(half) / np.maximum(theta, SMALL_ANGLE),
                     0.5 - theta ** 2 / 48.0)
    return np.concatenate([np.cos(half), scale * rotvec], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """The rotation vector of quaternion(s), angle in [0, pi] (the sign of q is free)."""
    q = canonical(q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > SMALL_ANGLE, angle / np.maximum(s, SMALL_ANGLE), 2.0)
    return scale * v


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(canonical(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def rot3(q: np.ndarray) -> gtsam.Rot3:
    w, x, y, z = canonical(q)
    return gtsam.Rot3.Quaternion(float(w), float(x), float(y), float(z))


def quaternion_of(rotation: gtsam.Rot3) -> np.ndarray:
    q = rotation.toQuaternion()
    return canonical(np.array([q.w(), q.x(), q.y(), q.z()]))


def spin_rotations(q_anchor: np.ndarray, w_body: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
    """Quaternions of R_a Exp(w tau) at each tau (seconds from the anchor)."""
    return canonical(quat_multiply(q_anchor, quat_exp(np.outer(tau_s, w_body))))


def rotation_residuals(q_obs: np.ndarray, q_model: np.ndarray) -> np.ndarray:
    """Log(R_obs^-1 R_model), row by row: the geodesic error of a model orientation."""
    return quat_log(quat_multiply(quat_conjugate(q_obs), q_model))


# -- the constant-spin observation factor ------------------------------------------------

def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def spin_residual(cost: str, length: float, observed: gtsam.Rot3, anchor: gtsam.Rot3,
                  w_body: np.ndarray, tau: float, with_jacobians: bool):
    """The residual of R_a Exp(w tau) against `observed` and, if asked, its Jacobians in
    GTSAM's right-perturbation charts of R_a and w.

    "geodesic": Log(E), E = R_obs^-1 R_a Exp(w tau), radians.
    "paper": 2 sin(theta/2) axis x `length` (= 2 q_vec(E) x length), whose square is the
    paper's rotational pose error 2 (1 - cos theta) w^T I w / V for a sphere, metres."""
    phi = np.asarray(w_body, float) * tau
    step = gtsam.Rot3.Expmap(phi)
    error = observed.between(anchor.compose(step))
    if cost == "geodesic":
        residual = gtsam.Rot3.Logmap(error)
        d_error = gtsam.Rot3.LogmapDerivative(residual) if with_jacobians else None
    else:
        q = quaternion_of(error)
        residual = 2.0 * length * q[1:]
        # q(E Exp(d)) = q(E) (1, d/2): d q_vec / d d = (q_w I + [q_vec]x) / 2
        d_error = length * (q[0] * np.eye(3) + _skew(q[1:])) if with_jacobians else None
    if not with_jacobians:
        return residual, None, None
    # R_a Exp(d) Exp(phi) = R_a Exp(phi) Exp(Exp(phi)^T d); Exp(phi + d) = Exp(phi) Exp(Jr d)
    h_anchor = d_error @ step.matrix().T
    h_spin = d_error @ gtsam.Rot3.ExpmapDerivative(phi) * tau
    return residual, h_anchor, h_spin


def _spin_error(cost, length, observed, tau, this: gtsam.CustomFactor, values: gtsam.Values,
                H: list | None) -> np.ndarray:
    key_anchor, key_spin = this.keys()
    residual, h_anchor, h_spin = spin_residual(cost, length, observed, values.atRot3(key_anchor),
                                               values.atVector(key_spin), tau, H is not None)
    if H is not None:
        H[0] = checked(h_anchor, 3, 3, "spin factor Jacobian (anchor)")
        H[1] = checked(h_spin, 3, 3, "spin factor Jacobian (spin)")
    return checked(residual, 3, None, "spin factor residual")


def spin_factor(anchor_key: int, spin_key: int, q_obs: np.ndarray, tau_s: float,
                noise: gtsam.noiseModel.Base, cost: str = "geodesic",
                length: float = 1.0) -> gtsam.CustomFactor:
    """An observed orientation `q_obs` at `tau_s` seconds from the anchor, against the
    constant-spin trajectory of (Rot3 at anchor_key, body spin Vector3 at spin_key)."""
    if cost not in POSE_COSTS:
        raise ValueError(f"pose cost '{cost}' is not one of {', '.join(POSE_COSTS)}")
    if noise.dim() != 3:
        raise ValueError(f"spin factor: a noise model of {noise.dim()} rows; it needs 3")
    return gtsam.CustomFactor(noise, [anchor_key, spin_key],
                              partial(_spin_error, cost, float(length), rot3(q_obs), float(tau_s)))

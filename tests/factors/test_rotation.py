"""The orientation building blocks: the constant-spin factor's Jacobians against numerical
derivatives on GTSAM's Rot3 chart (both pose costs, spins of several turns), its residuals
against the geodesic and the paper's error, the paper's pose error against the integral it
stands for, and the vectorised quaternions against GTSAM."""

import gtsam
import numpy as np
import pytest

from factors.rotation import (canonical, paper_length, pose_error_sq, quat_exp, quat_log,
                              quat_multiply, quat_to_matrix, quaternion_of, rot3, rotation_residuals,
                              spin_factor, spin_residual, spin_rotations, sphere_body)
from tests.jacobian_check import assert_factor_jacobians

RNG_CASES = [0, 1, 2, 3]


def _random_quaternion(rng):
    return canonical(rng.normal(size=4))


def _values(q_anchor, w_body):
    values = gtsam.Values()
    values.insert(0, rot3(q_anchor))
    values.insert(1, np.asarray(w_body, float))
    return values


@pytest.mark.parametrize("cost", ["geodesic", "paper"])
@pytest.mark.parametrize("seed", RNG_CASES)
def test_spin_factor_jacobians(cost, seed):
    rng = np.random.default_rng(seed)
    # several turns between anchor and observation: the Jacobians must hold past pi
    w_body = rng.normal(size=3) * 6.0
    tau = rng.uniform(-1.5, 1.5)
    q_anchor = _random_quaternion(rng)
    # an observation near the trajectory (where LM works) and one far off it
    near = quat_multiply(spin_rotations(q_anchor, w_body, np.array([tau]))[0],
                         quat_exp(rng.normal(size=3) * 0.3))
    for q_obs in (near, _random_quaternion(rng)):
        factor = spin_factor(0, 1, q_obs, tau, gtsam.noiseModel.Unit.Create(3), cost, 0.3)
        assert_factor_jacobians(factor, _values(q_anchor, w_body), delta=1e-6, rtol=1e-5,
                                atol=1e-6)


def test_spin_factor_at_zero_time_and_zero_spin():
    rng = np.random.default_rng(5)
    factor = spin_factor(0, 1, _random_quaternion(rng), 0.0, gtsam.noiseModel.Unit.Create(3))
    values = _values(_random_quaternion(rng), np.zeros(3))
    assert_factor_jacobians(factor, values)
    A, _ = factor.linearize(values).jacobian()
    np.testing.assert_array_equal(A[:, 3:], 0.0)  # at the anchor the spin does not show


def test_spin_factor_refuses_wrong_noise_and_cost():
    with pytest.raises(ValueError, match="3"):
        spin_factor(0, 1, np.array([1.0, 0, 0, 0]), 0.1, gtsam.noiseModel.Unit.Create(4))
    with pytest.raises(ValueError, match="pose cost"):
        spin_factor(0, 1, np.array([1.0, 0, 0, 0]), 0.1, gtsam.noiseModel.Unit.Create(3), "chordal")


@pytest.mark.parametrize("seed", RNG_CASES)
def test_residuals_are_the_geodesic_and_the_paper_error(seed):
    rng = np.random.default_rng(seed)
    q_anchor, q_obs = _random_quaternion(rng), _random_quaternion(rng)
    w_body, tau, radius = rng.normal(size=3), rng.uniform(-2, 2), 0.5
    model = spin_rotations(q_anchor, w_body, np.array([tau]))[0]
    rotvec = rotation_residuals(q_obs, model)
    geodesic, _, _ = spin_residual("geodesic", 1.0, rot3(q_obs), rot3(q_anchor), w_body, tau, False)
    np.testing.assert_allclose(geodesic, rotvec, atol=1e-9)
    paper, _, _ = spin_residual("paper", paper_length(radius), rot3(q_obs), rot3(q_anchor),
                                w_body, tau, False)
    volume, inertia = sphere_body(radius)
    np.testing.assert_allclose(paper @ paper, pose_error_sq(np.zeros(3), rotvec, volume, inertia),
                               rtol=1e-9)


def _grid_points(inside, half, n=48):
    axis = (np.arange(n) + 0.5) / n * 2.0 - 1.0  # cell centres: the midpoint rule
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3) * half
    return grid[inside(grid)]


@pytest.mark.parametrize("seed", RNG_CASES)
def test_pose_error_is_the_mean_squared_displacement_of_the_body(seed):
    """The paper's closed form against the integral it comes from: the mean over the body's
    points of |R p + t - p|^2, by the midpoint rule on a grid (a sphere, and a box for a
    general inertia matrix)."""
    rng = np.random.default_rng(seed)
    t_err = rng.normal(size=3) * 0.3
    rotvec = quat_log(_random_quaternion(rng))
    R = quat_to_matrix(quat_exp(rotvec))
    radius = 0.5
    sphere = _grid_points(lambda p: np.sum(p ** 2, 1) <= radius ** 2, radius)
    half = np.array([0.3, 0.5, 0.8])
    box = _grid_points(lambda p: np.ones(len(p), bool), half)
    box_volume = 8.0 * np.prod(half)
    box_inertia = box_volume / 3.0 * np.diag([half[1] ** 2 + half[2] ** 2,
                                              half[0] ** 2 + half[2] ** 2,
                                              half[0] ** 2 + half[1] ** 2])
    for points, (volume, inertia) in ((sphere, sphere_body(radius)), (box, (box_volume, box_inertia))):
        integral = np.mean(np.sum((points @ R.T + t_err - points) ** 2, axis=1))
        closed = pose_error_sq(t_err, rotvec, volume, inertia)
        assert closed == pytest.approx(integral, rel=2e-3)


def test_pose_error_closed_form_for_a_sphere():
    # |t|^2 + 2 (1 - cos theta) 2/5 r^2, whatever the axis
    radius = 0.5
    volume, inertia = sphere_body(radius)
    for axis in np.eye(3):
        assert pose_error_sq([0.1, 0.2, 0.0], 2.0 * axis, volume, inertia) == pytest.approx(
            0.05 + 2 * (1 - np.cos(2.0)) * 0.4 * radius ** 2)
    assert pose_error_sq(np.zeros(3), np.zeros(3), volume, inertia) == 0.0


def test_quaternion_helpers_agree_with_gtsam():
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = _random_quaternion(rng)
        np.testing.assert_allclose(quat_to_matrix(q), rot3(q).matrix(), atol=1e-12)
        np.testing.assert_allclose(quaternion_of(rot3(q)), q, atol=1e-12)
        np.testing.assert_allclose(quat_log(q), gtsam.Rot3.Logmap(rot3(q)), atol=1e-9)
        v = rng.normal(size=3)
        v *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(v)
        np.testing.assert_allclose(quat_log(quat_exp(v)), v, atol=1e-9)
    # the small-angle branches
    np.testing.assert_allclose(quat_log(quat_exp(np.array([1e-10, 0, 0]))), [1e-10, 0, 0], rtol=1e-6)
    np.testing.assert_allclose(quat_log(np.array([-1.0, 0, 0, 0])), np.zeros(3))

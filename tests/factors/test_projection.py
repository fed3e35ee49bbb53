"""The pinhole camera and the projection factors: the projection against cv2.projectPoints
(with and without distortion, near and 25 m away, on random cameras), its Jacobian against
OpenCV's own and the factors' against numerical derivatives, on one state and through the
rollout (with and without parameters), what happens at and behind the camera, and the
viewing rays back-projected from pixels."""

import cv2
import gtsam
import numpy as np
import pytest

from factors.bounce import Bounce
from factors.dynamics import LinearFlight
from factors.jacobians import FactorError
from factors.projection import (MIN_DEPTH_M, PinholeCamera, projection_factor,
                                rollout_projection_factor)
from factors.rollout import Rollout
from fgphys.estimate.models import make_model
from fgphys.io.scene import Scene
from fgphys.io.settings import EstimatorSettings
from tests.jacobian_check import assert_factor_jacobians
from tests.models_under_test import G3

X, THETA = gtsam.symbol("x", 0), gtsam.symbol("p", 0)
UNIT2 = gtsam.noiseModel.Unit.Create(2)
PX_TOLERANCE = 1e-9  # the brief's bar: float64 round-off on pixels of 1e3 is 1e-13


def _look_at(centre, target, f_px, size, distortion=(), aspect=1.0, name=None):
    """A camera at `centre` looking at `target`, image x along the world's horizontal (z up):
    OpenCV's camera frame, x right, y down, z forward."""
    centre, target = np.asarray(centre, float), np.asarray(target, float)
    forward = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.array([right, np.cross(forward, right), forward])
    return PinholeCamera(f_px, f_px * aspect, size[0] / 2 + 3.5, size[1] / 2 - 2.25,
                         cv2.Rodrigues(R)[0], -R @ centre, distortion, size, name)


BARREL4 = (-0.28, 0.09, 0.0012, -0.0008)
CAMERAS = {
    "plain": _look_at((4.0, -6.0, 2.0), (0.0, 0.0, 1.0), 800.0, (640, 480)),
    "distorted-4": _look_at((4.0, -6.0, 2.0), (0.0, 0.0, 1.0), 900.0, (1280, 720), BARREL4,
                            aspect=1.005),
    "distorted-5": _look_at((-3.0, -5.0, 3.0), (0.5, 0.5, 0.5), 900.0, (1280, 720),
                            BARREL4 + (-0.02,), aspect=0.995),
    "far-25m": _look_at((1.0, -25.0, 1.5), (1.0, 0.0, 1.0), 5610.0, (1920, 1080)),
    "far-25m-distorted": _look_at((1.0, -25.0, 1.5), (1.0, 0.0, 1.0), 5610.0, (1920, 1080),
                                  (-0.08, 0.4, 3e-4, -2e-4, -1.2)),
}


def _random_camera(rng):
    axis = rng.normal(size=3)
    rvec = axis / np.linalg.norm(axis) * rng.uniform(0.0, np.pi)
    size = (int(rng.integers(320, 4000)), int(rng.integers(240, 3000)))
    f_px = size[0] * rng.uniform(0.8, 4.0)  # fields of view from 64 to 14 degrees wide
    kind = rng.integers(3)
    # no more distortion than keeps the image one-to-one out to the corners
    distortion = () if kind == 0 else tuple(
        rng.uniform([-0.2, -0.05, -2e-3, -2e-3, -0.02], [0.2, 0.05, 2e-3, 2e-3, 0.02])[:3 + kind])
    return PinholeCamera(f_px, f_px * rng.uniform(0.98, 1.02), size[0] * rng.uniform(0.4, 0.6),
                         size[1] * rng.uniform(0.4, 0.6), rvec, rng.uniform(-10.0, 10.0, 3),
                         distortion, size)


def _points_in_view(camera, rng, count, depths_m=(0.3, 40.0)):
    """World points spread over the image (and a tenth beyond its edges), at depths spread
    log-uniformly."""
    w, h = camera.image_size
    u = rng.uniform(-0.1 * w, 1.1 * w, count)
    v = rng.uniform(-0.1 * h, 1.1 * h, count)
    depth = np.exp(rng.uniform(*np.log(depths_m), count))
    p_cam = depth[:, None] * np.column_stack([(u - camera.cx_px) / camera.fx_px,
                                              (v - camera.cy_px) / camera.fy_px, np.ones(count)])
    return _world(camera, p_cam)


def _world(camera, p_cam):
    """World points of camera-frame ones: rows R^T (p_cam - t)."""
    return (np.asarray(p_cam, float) - camera.tvec) @ camera.R_cam_world


def _opencv(camera, p_world):
    """cv2.projectPoints's pixels (N, 2) and its d uv / d tvec (N, 2, 3)."""
    K = np.array([[camera.fx_px, 0.0, camera.cx_px], [0.0, camera.fy_px, camera.cy_px],
                  [0.0, 0.0, 1.0]])
    uv, jac = cv2.projectPoints(p_world.reshape(-1, 1, 3), np.array(camera.rvec),
                                np.array(camera.tvec), K, np.array(camera.distortion))
    return uv.reshape(-1, 2), jac[:, 3:6].reshape(-1, 2, 3)


def _values(key, vector):
    values = gtsam.Values()
    values.insert(key, np.asarray(vector, float))
    return values


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_projection_is_opencvs(name):
    camera = CAMERAS[name]
    depths = (20.0, 30.0) if name.startswith("far") else (0.3, 40.0)
    p_world = _points_in_view(camera, np.random.default_rng(1), 200, depths)
    expected, d_uv_d_t = _opencv(camera, p_world)
    np.testing.assert_allclose(camera.project(p_world), expected, rtol=0, atol=PX_TOLERANCE)
    np.testing.assert_allclose(camera.project(p_world.reshape(8, 25, 3)),
                               expected.reshape(8, 25, 2), rtol=0, atol=PX_TOLERANCE)
    for p, uv, jac_t in zip(p_world, expected, d_uv_d_t):
        np.testing.assert_allclose(camera.project(p), uv, rtol=0, atol=PX_TOLERANCE)
        uv_one, jac = camera.project_with_jacobian(p)
        np.testing.assert_allclose(uv_one, uv, rtol=0, atol=PX_TOLERANCE)
        # p_cam = R p_world + t: OpenCV's d uv / d t is d uv / d p_cam
        np.testing.assert_allclose(jac, jac_t @ camera.R_cam_world, rtol=0,
                                   atol=1e-9 * np.abs(jac).max())


def test_projection_is_opencvs_on_random_cameras():
    rng = np.random.default_rng(7)
    kinds = set()
    for _ in range(30):
        camera = _random_camera(rng)
        kinds.add(len(camera.distortion))
        p_world = _points_in_view(camera, rng, 50)
        expected, d_uv_d_t = _opencv(camera, p_world)
        np.testing.assert_allclose(camera.project(p_world), expected, rtol=0, atol=PX_TOLERANCE)
        uv, jac = camera.project_with_jacobian(p_world[0])
        np.testing.assert_allclose(uv, expected[0], rtol=0, atol=PX_TOLERANCE)
        np.testing.assert_allclose(jac, d_uv_d_t[0] @ camera.R_cam_world, rtol=0,
                                   atol=1e-9 * np.abs(jac).max())
    assert kinds == {0, 4, 5}


@pytest.mark.parametrize("state_dim", [6, 9])
@pytest.mark.parametrize("name", ["plain", "distorted-4", "distorted-5", "far-25m-distorted"])
def test_projection_factor_jacobians(name, state_dim):
    camera = CAMERAS[name]
    rng = np.random.default_rng(2)
    depths = (20.0, 30.0) if name.startswith("far") else (0.5, 10.0)
    for p in _points_in_view(camera, rng, 4, depths):
        state = np.r_[p, rng.normal(size=state_dim - 3)]
        uv = camera.project(p) + [4.5, -3.0]
        factor = projection_factor(X, uv, state_dim, camera, UNIT2)
        values = _values(X, state)
        np.testing.assert_allclose(factor.unwhitenedError(values), [-4.5, 3.0], atol=1e-9)
        assert_factor_jacobians(factor, values)
        A, _ = factor.linearize(values).jacobian()
        assert A.shape == (2, state_dim)
        np.testing.assert_array_equal(A[:, 3:], 0.0)  # nothing but the position is seen


def test_projection_factor_refuses_what_it_cannot_use():
    camera = CAMERAS["plain"]
    with pytest.raises(ValueError, match="rows"):
        projection_factor(X, [1.0, 2.0], 6, camera, gtsam.noiseModel.Unit.Create(6))
    with pytest.raises(ValueError, match="3D position"):
        projection_factor(X, [1.0, 2.0], 2, camera, UNIT2)
    with pytest.raises(ValueError, match="pixel"):
        projection_factor(X, [1.0, np.nan], 6, camera, UNIT2)
    factor = projection_factor(X, [1.0, 2.0], 6, camera, UNIT2)
    with pytest.raises(FactorError, match="state of 9"):
        factor.linearize(_values(X, np.zeros(9)))


def test_camera_settings_are_checked_and_stored_by_value():
    camera = CAMERAS["distorted-5"]
    assert isinstance(camera.rvec, tuple) and isinstance(camera.tvec, tuple)
    twin = PinholeCamera(camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px,
                         np.array(camera.rvec).reshape(3, 1), list(camera.tvec),
                         np.array(camera.distortion), camera.image_size)
    assert twin == camera and hash(twin) == hash(camera)
    for distortion in [(0.1, 0.2, 0.0), (0.1,) * 8]:
        with pytest.raises(ValueError, match="distortion"):
            PinholeCamera(800.0, 800.0, 320.0, 240.0, (0, 0, 0), (0, 0, 1), distortion, (640, 480))
    with pytest.raises(ValueError, match="focal"):
        PinholeCamera(0.0, 800.0, 320.0, 240.0, (0, 0, 0), (0, 0, 1), (), (640, 480))
    with pytest.raises(ValueError, match="rvec"):
        PinholeCamera(800.0, 800.0, 320.0, 240.0, (0, 0), (0, 0, 1), (), (640, 480))
    with pytest.raises(ValueError, match="image_size"):
        PinholeCamera(800.0, 800.0, 320.0, 240.0, (0, 0, 0), (0, 0, 1), (), (640, 0))


# -- at and behind the camera -----------------------------------------------------------

BEHIND_CAM = [(0.3, -0.2, MIN_DEPTH_M / 2), (0.3, -0.2, 0.0), (-0.4, 0.1, -MIN_DEPTH_M),
              (0.05, 0.7, -1.0), (-2.0, -1.5, -30.0), (0.0, 0.0, -5.0)]


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_behind_the_camera_the_factor_is_finite(name):
    camera = CAMERAS[name]
    factor = projection_factor(X, [100.0, 400.0], 6, camera, UNIT2)
    for p_cam in BEHIND_CAM:
        p_world = _world(camera, p_cam)
        assert camera.depth(p_world) == pytest.approx(p_cam[2], abs=1e-12)
        values = _values(X, np.r_[p_world, 1.0, -2.0, 0.5])
        A, b = factor.linearize(values).jacobian()
        assert np.isfinite(factor.unwhitenedError(values)).all()
        assert np.isfinite(factor.error(values))
        assert np.isfinite(A).all() and np.isfinite(b).all()


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_nearer_than_the_minimum_depth_a_point_is_seen_at_the_tangent_depth(name):
    """1/Z continues along its tangent at z0: (X, Y, Z) is seen where OpenCV sees
    (X, Y, Zs), Zs = z0^2 / (2 z0 - Z), and its depth slope is that point's times
    dZs/dZ = Zs^2 / z0^2 (OpenCV's d uv / d tvec being d uv / d p_cam)."""
    camera = CAMERAS[name]
    for p_cam in BEHIND_CAM:
        zs = MIN_DEPTH_M ** 2 / (2.0 * MIN_DEPTH_M - p_cam[2])
        seen_as = np.array([[p_cam[0], p_cam[1], zs]])
        K = camera.camera_matrix
        uv, jac_cv = cv2.projectPoints(seen_as, np.zeros(3), np.zeros(3), K,
                                       np.array(camera.distortion))
        expected = jac_cv[:, 3:6] @ np.diag([1.0, 1.0, zs ** 2 / MIN_DEPTH_M ** 2]) \
            @ camera.R_cam_world
        uv_one, jac = camera.project_with_jacobian(_world(camera, p_cam))
        np.testing.assert_allclose(uv_one, uv.reshape(2), rtol=1e-9, atol=PX_TOLERANCE)
        np.testing.assert_allclose(camera.project(_world(camera, [p_cam]))[0], uv_one, rtol=1e-12)
        np.testing.assert_allclose(jac, expected, rtol=0, atol=1e-9 * np.abs(jac).max())


def test_behind_the_camera_the_factor_jacobian_is_right():
    """Numerically, on the undistorted camera: there the image is bilinear in the position
    and the continued inverse depth, so central differences are exact but for round-off
    (through a degree-7 distortion polynomial at 1e13 to 1e42 px they are not; the OpenCV
    comparison above covers those)."""
    camera = CAMERAS["plain"]
    factor = projection_factor(X, [100.0, 400.0], 6, camera, UNIT2)
    for p_cam in BEHIND_CAM:
        assert_factor_jacobians(factor, _values(X, np.r_[_world(camera, p_cam), 1.0, -2.0, 0.5]))


@pytest.mark.parametrize("name", ["plain", "distorted-5"])
def test_projection_and_jacobian_are_continuous_at_the_minimum_depth(name):
    camera = CAMERAS[name]
    nearer = _world(camera, (0.003, -0.002, MIN_DEPTH_M * (1 - 1e-9)))
    farther = _world(camera, (0.003, -0.002, MIN_DEPTH_M * (1 + 1e-9)))
    uv_n, jac_n = camera.project_with_jacobian(nearer)
    uv_f, jac_f = camera.project_with_jacobian(farther)
    # the step between the two points, to first order: a jump would be f x' = pixels
    assert np.abs(uv_f - uv_n).max() <= 2.0 * np.abs(jac_f @ (farther - nearer)).max()
    # one-sided slopes agree (a clamp's depth slope would drop to zero)
    np.testing.assert_allclose(jac_n, jac_f, rtol=1e-6)


@pytest.mark.parametrize("name", ["plain", "distorted-5"])
def test_behind_the_camera_the_gradient_leads_the_point_forward(name):
    camera = CAMERAS[name]
    rng = np.random.default_rng(4)
    w, h = camera.image_size
    for _ in range(200):
        # clear of the thin tube about the optical axis where the observed ray continues
        p_cam = np.r_[rng.choice([-1, 1], 2) * rng.uniform(0.05, 2.0, 2),
                      -np.exp(rng.uniform(np.log(MIN_DEPTH_M / 2), np.log(50.0)))]
        uv_observed = rng.uniform([0.0, 0.0], [w, h])
        uv, jac = camera.project_with_jacobian(_world(camera, p_cam))
        descent_cam = camera.R_cam_world @ (-jac.T @ (uv - uv_observed))
        assert descent_cam[2] > 0.0, p_cam


@pytest.mark.parametrize("name", ["plain", "distorted-5"])
def test_a_point_behind_the_camera_is_not_seen_where_its_mirror_image_is(name):
    camera = CAMERAS[name]
    w, h = camera.image_size
    for p_cam in [(0.3, -0.2, 3.0), (-0.5, 0.4, 8.0), (0.05, 0.02, 0.5)]:
        uv = camera.project(_world(camera, p_cam))
        mirrored = camera.project(_world(camera, -np.asarray(p_cam)))
        assert 0 <= uv[0] <= w and 0 <= uv[1] <= h  # the point itself is in view
        assert not (0 <= mirrored[0] <= w and 0 <= mirrored[1] <= h)


@pytest.mark.parametrize("behind_m", [0.05, 0.3, 2.0])
def test_levenberg_marquardt_brings_a_point_seeded_behind_a_camera_back(behind_m):
    """Two views of one point, LM started behind the first camera (in front of the second).
    There the residual is millions of pixels and the Hessian 1e14 (px/m)^2: GTSAM's default
    damping (lambda I, lambda at most 1e5) cannot shorten the step, and LM may stop where
    it started, finite and no worse; with damping scaled to the Hessian it comes back through
    the camera plane to the point."""
    a, b = CAMERAS["plain"], _look_at((-5.0, -4.0, 1.5), (0.0, 0.0, 1.0), 800.0, (640, 480))
    truth = np.array([0.2, 0.3, 1.1])
    seed = a.camera_centre_world - behind_m * a.R_cam_world[2] + np.array([0.3, 0.0, -0.2])
    assert a.depth(seed) < 0.0 < b.depth(seed)
    graph = gtsam.NonlinearFactorGraph()
    for camera in (a, b):
        graph.add(projection_factor(X, camera.project(truth), 3, camera, UNIT2))
    default = gtsam.LevenbergMarquardtOptimizer(graph, _values(X, seed)).optimize()
    assert np.isfinite(default.atVector(X)).all()
    assert graph.error(default) <= graph.error(_values(X, seed))
    params = gtsam.LevenbergMarquardtParams()
    params.setDiagonalDamping(True)
    params.setMaxIterations(100)
    result = gtsam.LevenbergMarquardtOptimizer(graph, _values(X, seed), params).optimize()
    np.testing.assert_allclose(result.atVector(X), truth, atol=1e-9)


# -- through the rollout ----------------------------------------------------------------

TRAJECTORY_CAMERA = _look_at((1.2, -7.0, 2.2), (1.2, 0.6, 1.2), 900.0, (1280, 720),
                             BARREL4 + (-0.02,))


@pytest.mark.parametrize("model", [LinearFlight(G3), Bounce(G3, 0.0, 0.5, 0.8, damping=0.1)],
                         ids=["ballistic", "bounce"])
def test_rollout_projection_factor_jacobians_through_bounces(model):
    rollout = Rollout(model, np.linspace(0.0, 2.5, 26))
    anchor = np.array([0.0, 0.0, 2.0, 1.0, 0.5, 1.0])
    states = rollout.states(anchor)
    for k in (0, 7, 25):
        uv = TRAJECTORY_CAMERA.project(states[k, :3]) + [2.5, -1.5]
        factor = rollout_projection_factor(rollout, X, k, uv, TRAJECTORY_CAMERA, UNIT2)
        values = _values(X, anchor)
        np.testing.assert_allclose(factor.unwhitenedError(values), [-2.5, 1.5], atol=1e-9)
        assert_factor_jacobians(factor, values, rtol=1e-4, atol=1e-5)


def _scene(estimate):
    return Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.2, restitution=0.8,
                 drag=0.05, magnus=0.01, camera={"px_per_m": 100.0},
                 estimator=EstimatorSettings(estimate=estimate))


def test_rollout_projection_factor_jacobians_with_parameters():
    space = make_model("bounce-global",
                       _scene(("restitution", "drag", "floor_height", "floor_tilt"))).parameters
    theta = space.theta0 + 0.01
    rollout = Rollout(space.model(theta), np.linspace(0.0, 1.5, 16), parameters=space)
    anchor = np.array([0.3, -0.2, 1.0, 1.5, 0.4, 1.0])
    values = _values(X, anchor)
    values.insert(THETA, theta)
    states = rollout.states(anchor, theta)
    for k in (3, 9, 15):
        uv = TRAJECTORY_CAMERA.project(states[k, :3]) + [1.0, 2.0]
        factor = rollout_projection_factor(rollout, X, k, uv, TRAJECTORY_CAMERA, UNIT2, THETA)
        assert_factor_jacobians(factor, values, delta=1e-6, rtol=1e-4, atol=1e-5)
        A, _ = factor.linearize(values).jacobian()
        assert np.abs(A[:, 6:]).max() > 1.0  # theta does move the image: a real check


def test_one_rollout_per_linearisation_shared_by_all_projection_factors():
    times = np.linspace(0.0, 3.0, 31)
    rollout = Rollout(Bounce(G3, 0.0, 0.5, 0.8), times)
    graph = gtsam.NonlinearFactorGraph()
    for k in range(len(times)):
        graph.add(rollout_projection_factor(rollout, X, k, [640.0, 360.0], TRAJECTORY_CAMERA,
                                            UNIT2))
    graph.linearize(_values(X, [0.0, 0.0, 2.0, 1.0, 0.5, 1.0]))
    assert rollout.rollouts == 1 and rollout.linearizations == 1


def test_a_rollout_through_the_camera_plane_stays_finite():
    camera = _look_at((1.0, 0.5, 2.3), (3.0, 0.5, 2.0), 900.0, (1280, 720), BARREL4 + (-0.02,))
    rollout = Rollout(Bounce(G3, 0.0, 0.5, 0.8), np.linspace(0.0, 2.5, 26))
    anchor = np.array([0.0, 0.0, 2.0, 1.0, 0.5, 1.0])
    depths = camera.depth(rollout.states(anchor)[:, :3])
    assert depths.min() < 0.0 < depths.max()  # it does start behind the camera
    for k in range(26):
        factor = rollout_projection_factor(rollout, X, k, [640.0, 360.0], camera, UNIT2)
        A, b = factor.linearize(_values(X, anchor)).jacobian()
        assert np.isfinite(A).all() and np.isfinite(b).all()


def test_rollout_projection_factor_refuses_what_it_cannot_use():
    camera = CAMERAS["plain"]
    flat = Rollout(LinearFlight((0.0, -9.81)), np.linspace(0.0, 1.0, 11))
    with pytest.raises(ValueError, match="2D"):
        rollout_projection_factor(flat, X, 0, [1.0, 2.0], camera, UNIT2)
    rollout = Rollout(LinearFlight(G3), np.linspace(0.0, 1.0, 11))
    with pytest.raises(ValueError, match="time index"):
        rollout_projection_factor(rollout, X, 11, [1.0, 2.0], camera, UNIT2)
    with pytest.raises(ValueError, match="without parameters"):
        rollout_projection_factor(rollout, X, 0, [1.0, 2.0], camera, UNIT2, THETA)


# -- viewing rays -----------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(CAMERAS) + ["random"])
def test_ray_round_trips(name):
    rng = np.random.default_rng(5)
    cameras = [CAMERAS[name]] if name != "random" else [_random_camera(rng) for _ in range(10)]
    for camera in cameras:
        w, h = camera.image_size
        grid = np.stack(np.meshgrid(np.linspace(0, w, 9), np.linspace(0, h, 7)), axis=-1)
        origin, direction = camera.ray(grid)
        assert origin.shape == (3,) and direction.shape == (7, 9, 3)
        R = cv2.Rodrigues(np.array(camera.rvec))[0]
        np.testing.assert_allclose(R @ origin + camera.tvec, 0.0, atol=1e-12)  # the centre
        np.testing.assert_array_equal(origin, camera.camera_centre_world)
        np.testing.assert_allclose(np.linalg.norm(direction, axis=-1), 1.0, rtol=1e-14)
        assert (direction @ R[2] > 0.0).all()  # forwards, into the view
        for distance_m in (0.5, 5.0, 40.0):
            np.testing.assert_allclose(camera.project(origin + distance_m * direction), grid,
                                       rtol=0, atol=PX_TOLERANCE)
        one = camera.ray(grid[3, 4])[1]
        assert one.shape == (3,)
        np.testing.assert_allclose(one, direction[3, 4], rtol=0, atol=1e-15)  # round-off

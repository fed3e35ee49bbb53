"""Pixels from calibrated cameras: the measurement, RANSAC's three-pixel sample, and whole
solves on seeded synthetic cases (one camera with and without a bounce, a far camera with a
long lens where depth is weak, two unsynchronised cameras) within 1.5x the Cramer-Rao bound
of the exact model; the pixel noise estimated like the metric one; cameras that cannot see
the ball refused."""

from dataclasses import dataclass, replace

import cv2
import numpy as np
import pytest

from factors.bounce import Bounce
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.measurement import Pixels, measurement_of
from fgphys.estimate.models import make_model
from factors.rollout import propagate
from fgphys.estimate.pixel_samples import (_shoot, free_flight_through, pixel_hypotheses,
                                           under_floor)
from fgphys.estimate.problem import Problem
from fgphys.estimate.smoother import smooth
from fgphys.study.metrics import global_crb_mse, rms
from tests.fgphys.helpers import BACK_CAMERA, OBLIQUE_CAMERA, SIDE_CAMERA, pixel_case

SEEDS = range(4000, 4004)


def test_pixels_predict_what_opencv_projects_camera_by_camera():
    _, truth, obs, _, _, cameras = pixel_case(1, (SIDE_CAMERA, OBLIQUE_CAMERA), offsets_s=(0, 0.013))
    measure = Pixels(cameras)
    predicted = measure.predict(truth.p_world, obs.camera)
    for c, camera in enumerate(cameras):
        mine = obs.camera == c
        expected, _ = cv2.projectPoints(truth.p_world[mine], np.array(camera.rvec),
                                        np.array(camera.tvec), camera.camera_matrix, None)
        np.testing.assert_allclose(predicted[mine], expected.reshape(-1, 2), atol=1e-9)


def test_three_noiseless_pixels_give_the_free_flight_state():
    scene, truth, obs, _, anchor, cameras = pixel_case(2, floor=False, sigma_px=0.0, outlier_rate=0.0)
    rows = np.array([0, 11, 23])
    rays = [cameras[0].ray(obs.uv_px[r]) for r in rows]
    state, miss = free_flight_through(rays, obs.t_s[rows] - obs.t_s[rows[0]], np.array(scene.gravity))
    np.testing.assert_allclose(state, anchor, atol=1e-9)
    assert miss < 1e-9


def test_a_sample_through_a_bounce_is_shot_with_the_model():
    """Three noiseless pixels, the bounce between the second and third: three rays fix six
    numbers, so more than one trajectory (with a bounce somewhere, or none) can pass through
    them, and RANSAC's other rows decide; the truth must be among them."""
    scene, truth, obs, _, anchor, _ = pixel_case(3, sigma_px=0.0, outlier_rate=0.0)
    bounce = int(np.argmin(truth.p_world[:, 2]))
    rows = np.array([0, bounce // 2, min(bounce + 6, len(obs.t_s) - 1)])
    problem = Problem.of(obs, make_model("bounce-global", scene), scene.estimator,
                         measurement_of(obs, scene))
    # shooting stops within 1% of the threshold: 0.01 px here, well under a millimetre
    hypotheses = pixel_hypotheses(problem, rows, threshold=1.0)
    errors = [np.abs(states[:, :3] - truth.p_world).max() for states in hypotheses]
    assert min(errors) < 1e-3, errors



def test_a_far_camera_sample_is_shot_from_a_guess_off_along_the_rays():
    """TT3D's back camera (25 m away, f = 5610 px) sees depth poorly: a guess a metre off
    along the first pixel's ray misses the sample by tens of pixels only, and an undamped
    Gauss-Newton step from such a guess can go a hundred metres along the rays (real flights
    022 and 043 failed so). The damped shoot must bring it within the threshold."""
    scene, truth, obs, _, anchor, cameras = pixel_case(1, cameras=(BACK_CAMERA,), n=10, fps=25.0,
                                                       sigma_px=0.0, outlier_rate=0.0)
    problem = Problem.of(obs, make_model("bounce-global", scene), scene.estimator,
                         measurement_of(obs, scene))
    rows = np.array([1, 8, 9])  # falling towards the table, far from the camera
    _, direction = cameras[0].ray(obs.uv_px[rows[0]])
    guess = anchor + np.r_[direction, 0.0, 0.0, 0.0]
    threshold = 20.0  # px
    dyn, span = problem.model.dynamics, problem.times[:rows[-1] + 1]

    def miss(state):
        p = propagate(dyn, state, span, 0)[0][rows, :3]
        return np.linalg.norm(problem.measure.predict(p, problem.which(rows)) - obs.uv_px[rows])

    assert threshold < miss(guess) < 5 * threshold
    state = _shoot(problem, rows, guess, span, 0, threshold, dyn)
    # within the threshold, so a hypothesis RANSAC scores (the undamped step lost it)
    assert state is not None and miss(state) <= threshold


def test_a_trajectory_rising_through_the_floor_is_under_it():
    """A forward-only model bounces a ball that reaches the floor falling, not one below it
    moving up: LO-RANSAC's refits and the hypotheses must not pass through it (flight 012
    of TT3D's back view had an estimate rising from a metre under the table)."""
    scene, truth, obs, _, _, _ = pixel_case(3, sigma_px=0.0, outlier_rate=0.0)
    problem = Problem.of(obs, make_model("bounce-global", scene), scene.estimator,
                         measurement_of(obs, scene))
    dyn, seen = problem.model.dynamics, problem.row_time
    states = np.column_stack([truth.p_world, truth.v_world])
    assert not under_floor(problem, states, dyn, seen)
    sunk = states.copy()
    sunk[:3, 2] = scene.radius - np.array([0.5, 0.3, 0.1])  # rising up through the table
    assert under_floor(problem, sunk, dyn, seen)

def _crb(scene, anchor, truth, outlier, cameras, obs, sigma_px):
    exact = make_model("bounce-global", scene).dynamics
    return np.sqrt(global_crb_mse(exact, anchor, truth.t_s, ~outlier, sigma_px,
                                  measure=Pixels(cameras), which=obs.camera))


@pytest.mark.parametrize("cameras, floor, offsets", [
    ((SIDE_CAMERA,), True, None),
    ((SIDE_CAMERA,), False, None),
    ((BACK_CAMERA,), True, None),
    ((SIDE_CAMERA, OBLIQUE_CAMERA), True, (0.0, 0.013)),
], ids=["bounce", "free-flight", "far-long-lens", "two-cameras-unsynchronised"])
def test_global_model_within_1_5x_cramer_rao(cameras, floor, offsets):
    """RMS over four seeds against the bound's RMS (the bound is on the mean square)."""
    errors, bounds = [], []
    for seed in SEEDS:
        scene, truth, obs, outlier, anchor, pinholes = pixel_case(seed, cameras, floor,
                                                                  offsets_s=offsets)
        result = smooth(obs, scene, "bounce-global")
        errors.append(rms(result.p_world, truth.p_world))
        bounds.append(_crb(scene, anchor, truth, outlier, pinholes, obs, 2.0))
    assert np.sqrt(np.mean(np.square(errors))) < 1.5 * np.sqrt(np.mean(np.square(bounds))), \
        (errors, bounds)


def test_the_pixel_noise_is_estimated():
    """Within a quarter of the noise the case drew (its sample standard deviation)."""
    for seed in SEEDS:
        scene, truth, obs, outlier, _, cameras = pixel_case(seed)
        drawn = obs.uv_px[~outlier] - cameras[0].project(truth.p_world[~outlier])
        result = smooth(obs, scene, "bounce-global")
        assert abs(result.obs_sigma / np.std(drawn) - 1.0) < 0.25, (result.obs_sigma, np.std(drawn))


def test_outliers_in_the_image_are_rejected():
    scene, truth, obs, outlier, _, _ = pixel_case(4010, outlier_rate=0.2)
    result = smooth(obs, scene, "bounce-local")
    flags = result.inlier[obs.observed]
    assert np.all(flags[outlier] == 0.0) and np.mean(flags[~outlier] == 1.0) > 0.9


def test_models_that_cannot_place_pixels_in_3d_are_refused():
    scene, _, obs, _, _, _ = pixel_case(5)
    for model, message in (("none", "a pixel is not a position"), ("cd", "cannot place pixels")):
        with pytest.raises(InputError, match=message):
            smooth(obs, scene, model)


def test_a_camera_that_cannot_see_the_ball_is_refused():
    """A camera a metre under the floor looking down (a pose given upside down): every
    pixel's ray leaves it downwards, so any point in front of it is under the floor; no
    trajectory can be, and RANSAC says what to check."""
    scene, _, obs, _, _, _ = pixel_case(6)
    down = cv2.Rodrigues(np.diag([1.0, -1.0, -1.0]))[0].ravel()  # camera z along world -z
    R = np.diag([1.0, -1.0, -1.0])
    tvec = -R @ np.array([0.0, 0.0, -1.0])  # its centre at z = -1 m
    wrong = replace(scene, camera=replace(scene.camera, rvec=tuple(down), tvec=tuple(tvec)))
    with pytest.raises(InputError, match="rvec and tvec"):
        smooth(obs, wrong, "bounce-global")


def test_each_camera_sees_the_estimate():
    scene, truth, obs, _, _, cameras = pixel_case(7, (SIDE_CAMERA, OBLIQUE_CAMERA), offsets_s=(0, 0.013))
    result = smooth(obs, scene, "bounce-local")
    assert [name for name, _ in result.uv_px] == ["cam0", "cam1"]
    for (_, uv), camera in zip(result.uv_px, cameras):
        np.testing.assert_allclose(uv, camera.project(result.p_world))


def test_constant_velocity_cannot_place_pixels_in_3d():
    scene, _, obs, _, _, _ = pixel_case(8)
    with pytest.raises(InputError, match="give a model with gravity"):
        smooth(obs, scene, "cv")


def test_a_model_that_runs_the_ball_under_the_floor_says_so():
    """Ballistic through a bounce it does not model: its depth runs off along the rays (the
    seed is refused under the scene's floor, and the estimate there would be nonsense)."""
    scene, _, obs, _, _, _ = pixel_case(41)
    with pytest.raises(EstimationError, match="under the floor.*try a bounce model"):
        smooth(obs, scene, "ballistic")


@pytest.mark.parametrize("model", ["ballistic", "bounce-local", "bullet-local", "bullet-global"])
def test_every_model_with_gravity_follows_a_free_flight_from_pixels(model):
    """No floor in the scene: every model with gravity is the same free flight, within 1.5x
    the Cramer-Rao bound (RMS over two seeds against the bound's RMS), local ones too (their
    process noise settles at its floor where the flight is exactly ballistic)."""
    errors, bounds = [], []
    for seed in (42, 43):
        scene, truth, obs, outlier, anchor, pinholes = pixel_case(seed, floor=False)
        errors.append(rms(smooth(obs, scene, model).p_world, truth.p_world))
        bounds.append(_crb(scene, anchor, truth, outlier, pinholes, obs, 2.0))
    assert np.sqrt(np.mean(np.square(errors))) < 1.5 * np.sqrt(np.mean(np.square(bounds))), \
        (errors, bounds)


def test_an_estimate_out_of_view_is_seeded_again(monkeypatch):
    """From pixels, an estimate under the floor can be RANSAC's bad draw (TT3D's back flight
    065 at seed 0, 2 cm off at seed 1): the next seeds are tried, the first in view is kept
    and says so; where every seed fails, the first error is what the user sees."""
    from fgphys.estimate import positions
    from fgphys.estimate.sanity import OutOfView

    @dataclass(frozen=True)
    class Kept:  # what a run returns, as far as reseeding reads it
        notes: tuple
        seed: int

    scene, _, obs, _, _, _ = pixel_case(3, sigma_px=0.0, outlier_rate=0.0)
    tried = []

    def fails_at(bad):
        def run(obs, scene, model_name, covariances, seed_model):
            tried.append(scene.estimator.seed)
            if scene.estimator.seed in bad:
                raise OutOfView(f"under the floor at seed {scene.estimator.seed}")
            return Kept(notes=("kept",), seed=scene.estimator.seed)
        return run

    monkeypatch.setattr(positions, "_smooth_positions", fails_at({0}))
    result = positions.smooth_positions(obs, scene, "bounce-global")
    assert tried == [0, 1] and result.seed == 1
    assert result.notes[-1] == "RANSAC seed 0: under the floor at seed 0; seed 1 used"
    tried.clear()
    monkeypatch.setattr(positions, "_smooth_positions", fails_at({0, 1, 2}))
    with pytest.raises(OutOfView, match="at seed 0"):
        positions.smooth_positions(obs, scene, "bounce-global")
    assert tried == [0, 1, 2]

import numpy as np

from fgphys.estimate.models import make_model
from fgphys.estimate.problem import Problem
from fgphys.estimate.ransac import ransac
from fgphys.io.observations import Observations
from tests.fgphys.helpers import paper_case


def test_finds_the_inliers_and_is_deterministic():
    scene, truth, obs, outlier, _ = paper_case(3, outlier_rate=0.25)
    model = make_model("bounce-global", scene)
    first = ransac(Problem.of(obs, model, scene.estimator))
    again = ransac(Problem.of(obs, model, scene.estimator))
    np.testing.assert_array_equal(first.states, again.states)
    # every true inlier lies within the threshold of a good hypothesis; outliers rarely do
    assert first.inlier_rows[~outlier].mean() > 0.9
    assert first.inlier_rows[outlier].mean() < 0.5


def test_picks_among_candidates_at_one_time():
    scene, truth, obs, _, _ = paper_case(5, outlier_rate=0.0)
    rng = np.random.default_rng(0)
    decoys = truth.p_world + rng.uniform(2.0, 4.0, truth.p_world.shape)
    both = Observations(np.repeat(obs.t_s, 2), np.stack([decoys, obs.p_world], 1).reshape(-1, 3),
                        np.ones(2 * len(obs.t_s)))
    result = ransac(Problem.of(both, make_model("bounce-local", scene), scene.estimator))
    assert result.inlier_rows[1::2].sum() >= 28 and result.inlier_rows[0::2].sum() == 0


def test_two_samples_on_a_tilted_floor_give_a_roll():
    """Where both samples lie on the floor, RANSAC tries the ball rolling between them
    beside the shot through them (a hop): a noiseless roll on a tilted floor is found
    exactly, at rest on the floor throughout."""
    from fgphys.io.scene import Scene
    from fgphys.study.synthetic import simulate

    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, floor_tilt=(0.03,), radius=0.1)
    dyn = make_model("bounce-global", scene).dynamics
    p0 = np.array([0.2, 0.0]) + (dyn.contact_height - dyn.up[1] * 0.0 - dyn.up[0] * 0.2) * dyn.up
    v0 = np.array([1.5, 0.0]) - 1.5 * dyn.up[0] * dyn.up
    truth = simulate(scene, p0, v0, np.arange(40) / 30.0)
    obs = Observations(truth.t_s, truth.p_world, np.ones(40))
    result = ransac(Problem.of(obs, make_model("bounce-global", scene), scene.estimator))
    assert result.inlier_rows.all()
    assert all(dyn.rests(state) for state in result.states)
    np.testing.assert_allclose(result.states[:, :2], truth.p_world, atol=1e-9)


def test_pixels_stop_early_only_where_the_best_explains_every_time():
    """Three pixels of a camera that sees depth poorly give hypotheses metres off along the
    rays that explain most of a flight: RANSAC stops after the minimum only where its best
    hypothesis explains every observed time, and draws the setting's count otherwise."""
    from fgphys.estimate.ransac import MIN_PIXEL_ITERATIONS, _adaptive_iterations

    chosen = np.arange(10)
    every = (0.0, None, chosen, np.full(10, 0.2), None)
    one_left = (0.0, None, chosen, np.r_[np.full(9, 0.2), 1.0], None)
    assert _adaptive_iterations(every, 10, 100) == MIN_PIXEL_ITERATIONS
    assert _adaptive_iterations(one_left, 10, 100) == 100
    assert _adaptive_iterations(every, 11, 100) == 100  # a time with no candidate chosen

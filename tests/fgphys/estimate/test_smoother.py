import dataclasses

import gtsam
import numpy as np
import pytest

from fgphys.estimate import graph as graphs
from fgphys.study.metrics import global_crb_mse, rms
from fgphys.estimate.models import make_model
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene
from fgphys.estimate.smoother import smooth
from fgphys.study.synthetic import simulate
from tests.fgphys.helpers import paper_case

EXACT = {  # model -> a scene in which its dynamics is the truth
    "cv": Scene(gravity=(0.0, 0.0, 0.0)),
    "ballistic": Scene(gravity=(0.0, 0.0, -9.81)),
    "bounce-local": Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.5, restitution=0.8),
    "bounce-global": Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.5, restitution=0.8),
}


@pytest.mark.parametrize("model", sorted(EXACT))
def test_noiseless_data_recovered_to_numerical_precision(model):
    scene = EXACT[model]
    truth = simulate(scene, [0.0, 0.0, 3.0], [1.0, 0.5, 2.0], np.arange(30) * 0.1)
    obs = Observations(truth.t_s, truth.p_world, np.ones(30))
    result = smooth(obs, scene, model)
    assert rms(result.p_world, truth.p_world) < 1e-7
    np.testing.assert_allclose(result.v_world, truth.v_world, atol=1e-6)
    assert np.all(result.inlier == 1.0)


def test_bounce_global_within_1_5x_cramer_rao():
    mse, bound = [], []
    for seed in range(20):
        scene, truth, obs, outlier, anchor = paper_case(seed)
        result = smooth(obs, scene, "bounce-global")
        mse.append(rms(result.p_world, truth.p_world) ** 2)
        model = make_model("bounce-global", scene).dynamics
        bound.append(global_crb_mse(model, anchor, truth.t_s, ~outlier, 0.1))
    ratio = np.sqrt(np.mean(mse) / np.mean(bound))
    assert ratio < 1.5, ratio


@pytest.mark.parametrize("model", ["bounce-local", "bounce-global"])
def test_outliers_rejected(model):
    scene, truth, obs, outlier, _ = paper_case(11, outlier_rate=0.25)
    result = smooth(obs, scene, model)
    flags = result.inlier  # one row per time here
    assert np.all(flags[outlier] == 0.0)
    assert np.mean(flags[~outlier] == 1.0) > 0.9
    assert rms(result.p_world, truth.p_world) < 0.1


@pytest.mark.parametrize("model", ["bounce-local", "bounce-global"])
def test_estimates_at_unobserved_times(model):
    scene, truth, obs, _, _ = paper_case(4, outlier_rate=0.0)
    low = 3 + int(np.argmin(truth.p_world[3:-3, 2]))  # a bounce, away from the ends
    assert np.any(np.diff(np.sign(truth.v_world[low - 3:low + 4, 2])) > 0)  # it bounces there
    gaps = ((truth.t_s[low - 3], truth.t_s[low + 3]),)
    scene, truth, obs, _, _ = paper_case(4, outlier_rate=0.0, gaps=gaps)
    result = smooth(obs, scene, model)
    hidden = np.isnan(obs.p_world[:, 0])
    assert hidden.sum() == 7 and np.all(np.isnan(result.inlier[hidden]))
    # the bounce behind the gap is found: error there within a few sigma of 0.1 m
    assert rms(result.p_world[hidden], truth.p_world[hidden]) < 0.2


def test_irregular_time_steps():
    rng = np.random.default_rng(2)
    scene = EXACT["bounce-local"]
    t_s = np.sort(np.arange(40) * 0.08 + rng.uniform(-0.02, 0.02, 40))
    truth = simulate(scene, [0.0, 0.0, 3.0], [1.0, 0.5, 2.0], t_s)
    obs = Observations(t_s, truth.p_world + rng.normal(0, 0.05, truth.p_world.shape), np.ones(40))
    for model in ("bounce-local", "bounce-global"):
        assert rms(smooth(obs, scene, model).p_world, truth.p_world) < 0.05


def test_same_input_same_output_bit_for_bit():
    scene, _, obs, _, _ = paper_case(8)
    a = smooth(obs, scene, "bounce-local")
    b = smooth(obs, scene, "bounce-local")
    assert a.p_world.tobytes() == b.p_world.tobytes()
    assert a.v_world.tobytes() == b.v_world.tobytes()


def test_covariance_on_request_is_consistent():
    scene, truth, obs, _, _ = paper_case(9, outlier_rate=0.0)
    for model in ("bounce-local", "bounce-global"):
        result = smooth(obs, scene, model, covariances=True)
        d = 3
        err = result.p_world - truth.p_world
        chi2 = [e @ np.linalg.solve(c[:d, :d], e) for e, c in zip(err, result.covariance)]
        assert 0.5 * d < np.mean(chi2) < 2.5 * d  # about d when the covariance is honest


def test_known_sigma_from_the_scene_is_used():
    scene, _, obs, _, _ = paper_case(1)
    scene = dataclasses.replace(scene, estimator=dataclasses.replace(scene.estimator, obs_sigma=0.1))
    assert smooth(obs, scene, "bounce-global").obs_sigma == 0.1


def test_none_takes_best_scored_candidate_and_fills_gaps():
    obs = Observations(np.array([0.0, 0.0, 1.0, 2.0]),
                       np.array([[0.0, 0.0], [5.0, 5.0], [np.nan, np.nan], [2.0, 2.0]]),
                       np.array([0.4, 0.9, 1.0, 1.0]))
    result = smooth(obs, Scene(gravity=(0.0, -9.81)), "none")
    np.testing.assert_allclose(result.p_world, [[5.0, 5.0], [3.5, 3.5], [2.0, 2.0]])
    np.testing.assert_array_equal(result.inlier[[0, 2]], [1.0, 1.0])
    assert np.isnan(result.inlier[1])


@pytest.mark.parametrize("model", ["bounce-local", "bounce-global"])
def test_two_dimensional_bounces_with_outliers(model):
    from fgphys.study.synthetic import observe

    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, radius=0.1, restitution=0.8)
    truth = simulate(scene, [0.0, 2.0], [1.5, 1.0], np.arange(40) / 20.0)
    obs, outlier = observe(truth, np.random.default_rng(3), 0.03, 0.15)
    result = smooth(obs, scene, model)
    assert rms(result.p_world, truth.p_world) < 0.03
    assert np.all(result.inlier[outlier] == 0.0)


@pytest.mark.parametrize("model", ["cd", "cv"])
def test_a_ball_at_rest_is_a_trajectory_too(model):
    obs = Observations(np.arange(20) / 10.0, np.tile([1.0, 2.0, 0.5], (20, 1)), np.ones(20))
    result = smooth(obs, Scene(gravity=(0.0, 0.0, -9.81)), model)
    np.testing.assert_allclose(result.p_world, obs.p_world, atol=1e-9)
    assert np.all(result.inlier == 1.0)


def test_an_exception_inside_the_solver_is_an_estimation_error(monkeypatch):
    import fgphys.estimate.positions as positions
    from fgphys.errors import EstimationError

    def broken(*args, **kwargs):
        raise RuntimeError("Indeterminate linear system detected near x3\nmore text")

    monkeypatch.setattr(positions, "refine", broken)
    scene, _, obs, _, _ = paper_case(2)
    with pytest.raises(EstimationError, match="solver failed: Indeterminate linear system"):
        smooth(obs, scene, "bounce-local")


@pytest.mark.parametrize("model", ["cv", "bounce-local"])
def test_native_linear_steps_give_the_same_estimate_as_custom_factors(model, monkeypatch):
    scene, truth, obs, _, _ = paper_case(41, outlier_rate=0.1)
    native = smooth(obs, scene, model)
    monkeypatch.setattr(graphs, "affine_steps", lambda _m, t_s, _s, _margin: [None] * (len(t_s) - 1))
    custom = smooth(obs, scene, model)
    np.testing.assert_array_equal(native.inlier, custom.inlier)
    np.testing.assert_allclose(native.p_world, custom.p_world, atol=1e-6)
    np.testing.assert_allclose(native.v_world, custom.v_world, atol=1e-5)


def test_every_linear_step_is_free_flight_at_the_solution():
    """Seeded 2 m above the truth, every step starts free flight, hence linear; the data
    pull the solution into the floor, where the model's factors must come back. (From such
    a seed LM need not find the bounces: the smoother's seed is RANSAC's, which has them.)"""
    from fgphys.estimate.noise import Noise
    from fgphys.estimate.problem import Problem, Start
    from fgphys.estimate.solve import solve as solve_graph

    scene, truth, obs, _, _ = paper_case(42, outlier_rate=0.0)
    model = make_model("bounce-local", scene)
    times, row_time = obs.times()
    seed = np.hstack([truth.p_world + [0.0, 0.0, 2.0], truth.v_world])
    assert all(step is not None for step in graphs.affine_steps(model.dynamics, times, seed, 0.5))
    rows = np.flatnonzero(obs.observed)
    # stiff dynamics: the linear model cannot fake a bounce with process noise
    solve = solve_graph(Problem.of(obs, model, scene.estimator),
                        Start(seed, rows, Noise(0.1, 1e-3)))
    at_solution = graphs.affine_steps(model.dynamics, times, solve.states, 0.0)
    factors = [solve.graph.at(i) for i in range(solve.graph.size())]
    steps = {f.keys()[0] - graphs.state_key(0): isinstance(f, gtsam.LinearContainerFactor)
             for f in factors if len(f.keys()) == 2}
    assert sorted(steps) == list(range(len(times) - 1))  # one dynamics factor per step
    linear = [steps[k] for k in range(len(times) - 1)]
    assert not all(linear) and any(linear)
    assert all(step is not None for step, is_linear in zip(at_solution, linear) if is_linear)


def _two_d_bounces_with_outliers(seed):
    from fgphys.study.synthetic import observe

    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, radius=0.1, restitution=0.8)
    truth = simulate(scene, [0.0, 2.0], [1.5, 1.0], np.arange(40) / 20.0)
    obs, outlier = observe(truth, np.random.default_rng(seed), 0.03, 0.25)
    return scene, truth, obs, outlier


def test_seed_model_supplies_ransac_and_start():
    scene, truth, obs, outlier = _two_d_bounces_with_outliers(6)
    own = smooth(obs, scene, "cd")
    seeded = smooth(obs, scene, "cd", seed_model="bounce-local")
    collision = smooth(obs, scene, "bounce-local")
    assert seeded.model == "cd" and seeded.ransac.sample_rows == collision.ransac.sample_rows
    np.testing.assert_array_equal(seeded.ransac.inlier_rows, collision.ransac.inlier_rows)
    # cd's own RANSAC (a point) lets outliers in; the collision RANSAC's inliers keep them out
    assert not np.all(own.inlier[outlier] == 0.0)
    assert np.all(seeded.inlier[outlier] == 0.0)
    assert rms(seeded.p_world, truth.p_world) < rms(own.p_world, truth.p_world) / 5


def test_seed_model_of_the_same_name_changes_nothing():
    scene, _, obs, _ = _two_d_bounces_with_outliers(4)
    a, b = smooth(obs, scene, "cv"), smooth(obs, scene, "cv", seed_model="cv")
    assert a.p_world.tobytes() == b.p_world.tobytes()


@pytest.mark.parametrize("seed_model, message", [("none", "no RANSAC"),
                                                 ("kalman", "unknown model")])
def test_seed_model_that_cannot_seed_is_an_input_error(seed_model, message):
    from fgphys.errors import InputError

    scene, _, obs, _ = _two_d_bounces_with_outliers(4)
    with pytest.raises(InputError, match=message):
        smooth(obs, scene, "cv", seed_model=seed_model)


# -- the tests of `[estimator] detect` in global models (fgphys.smoother._with_detected) ---
DRAG_CASE_SEEDS = range(2100, 2104)


@pytest.mark.parametrize("seed", [s if s == DRAG_CASE_SEEDS[0] else pytest.param(
    s, marks=pytest.mark.slow) for s in DRAG_CASE_SEEDS])  # one seed in make test, all in -slow
def test_global_model_finds_and_estimates_unmodelled_drag(seed):
    """The scene says nothing of drag; the data has 0.05/m (fgphys.study.cases' drag case). The
    estimate is within three of its own marginal sigmas of the truth, and the trajectory
    within 1.5x the error of the same solve told to estimate drag from the start."""
    from fgphys.study.cases import synthetic_case

    case = synthetic_case("drag", np.random.default_rng(seed))
    found = smooth(case.obs, case.scene, "bounce-global")
    (drag,) = found.parameters
    assert drag.name == "drag"
    assert abs(drag.value[0] - 0.05) < 3.0 * drag.sigma[0], drag
    asked = dataclasses.replace(case.scene, estimator=dataclasses.replace(
        case.scene.estimator, estimate=("drag",)))
    told = smooth(case.obs, asked, "bounce-global")
    assert rms(found.p_world, case.truth.p_world) < 1.5 * rms(told.p_world, case.truth.p_world)


@pytest.mark.parametrize("name", ["bounces", "inelastic", "outliers-25", "heavy-tails"])
def test_no_drag_found_where_there_is_none(name):
    from fgphys.study.cases import synthetic_case

    for seed in DRAG_CASE_SEEDS:
        case = synthetic_case(name, np.random.default_rng(seed))
        assert smooth(case.obs, case.scene, "bounce-global").parameters == ()


def test_detect_nothing_keeps_the_configured_drag():
    from fgphys.study.cases import synthetic_case

    case = synthetic_case("drag", np.random.default_rng(2100))
    off = dataclasses.replace(case.scene, estimator=dataclasses.replace(
        case.scene.estimator, detect=()))
    assert smooth(case.obs, off, "bounce-global").parameters == ()


def _tilted_roll(seed):
    """60 frames at 30 Hz of a ball rolling up a floor tilted by 0.03 rad (and back), 3 mm
    noise, 5% outliers; the scene says the floor is level."""
    from fgphys.study.synthetic import observe

    truth_scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, floor_tilt=(0.03,), radius=0.1,
                        restitution=0.5)
    dyn = make_model("bounce-global", truth_scene).dynamics
    p0 = np.array([0.2, 0.0]) + (dyn.contact_height - 0.2 * dyn.up[0]) * dyn.up
    v0 = np.array([1.5, 0.0]) - 1.5 * dyn.up[0] * dyn.up
    truth = simulate(truth_scene, p0, v0, np.arange(60) / 30.0)
    obs, _ = observe(truth, np.random.default_rng(seed), 0.003, 0.05)
    return dataclasses.replace(truth_scene, floor_tilt=()), truth, obs


@pytest.mark.parametrize("seed", [2200, *(pytest.param(s, marks=pytest.mark.slow)
                                  for s in (2201, 2202))])  # one seed in make test
def test_a_find_that_a_later_one_explains_is_dropped(seed, monkeypatch):
    """On a roll up a floor taken for level, drag (tested first) passes for the slope's
    deceleration; once the tilt is found, drag tested again with it free is not
    significant and is dropped. The tilt is the true one within 3 of its sigma, and the
    trajectory within 1.5x the error of the solve told to estimate the floor."""
    from fgphys.estimate import selection

    tests = []
    ratio = selection._likelihood_ratio

    def recorded(problem, without, extended, *rest):
        out = ratio(problem, without, extended, *rest)
        tests.append((extended.parameters.names, out is not None and out.significant))
        return out

    monkeypatch.setattr(selection, "_likelihood_ratio", recorded)
    scene, truth, obs = _tilted_roll(seed)
    found = smooth(obs, scene, "bounce-global")
    # the restitution is the scene's (tested first, not taken); the forward pass did take drag
    assert tests[:2] == [(("restitution",), False), (("drag",), True)]
    assert tests[-1] == (("floor_height", "floor_tilt", "drag"), False)
    by_name = {p.name: p for p in found.parameters}
    assert set(by_name) == {"floor_height", "floor_tilt"}
    tilt = by_name["floor_tilt"]
    assert abs(tilt.value[0] - 0.03) < 3.0 * tilt.sigma[0], tilt
    asked = dataclasses.replace(scene, estimator=dataclasses.replace(
        scene.estimator, estimate=("floor_tilt", "floor_height"), detect=()))
    told = smooth(obs, asked, "bounce-global")
    assert rms(found.p_world, truth.p_world) < 1.5 * rms(told.p_world, truth.p_world)


@pytest.mark.parametrize("breaks", [(), (3, 17)])
def test_dynamics_residuals_summed_in_groups_are_the_sum_over_steps(breaks):
    """step_squares takes free flight's steps through their shared maps at once: the same
    sum, to round-off, as every step through the model, whitened by its own noise."""
    from fgphys.estimate.contact_steps import step_squares
    from fgphys.estimate.noise import Noise

    scene, truth, obs, _, _ = paper_case(43, outlier_rate=0.0)
    model = make_model("bounce-local", scene)
    times, _ = obs.times()
    states = np.hstack([truth.p_world, truth.v_world])
    states = states + np.random.default_rng(0).normal(0.0, 0.05, states.shape)
    steps = graphs.affine_steps(model.dynamics, times, states, 0.0)
    assert any(s is None for s in steps) and any(s is not None for s in steps)
    noise = Noise(0.1, 0.5)
    dynamics = graphs.DynamicsNoise(model.dynamics, noise.sigma, noise.q)
    expected = 0.0
    for k, dt in enumerate(graphs.step_lengths(times)):
        if k not in breaks:
            r = model.dynamics.step(states[k], dt) - states[k + 1]
            expected += float(r @ np.linalg.solve(dynamics.covariance(dt), r))
    got = float(np.sum(step_squares(model.dynamics, times, states, dynamics, None, (), breaks)))
    assert got == pytest.approx(expected, rel=1e-12)

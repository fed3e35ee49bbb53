"""fgphys.estimate.chain_lm: Levenberg-Marquardt on a chain takes GTSAM's own steps (the same costs,
the same solution), with the free-flight steps handed over as linear factors or not, with a
robust kernel or not; what is not a chain is refused."""

import dataclasses

import gtsam
import numpy as np
import pytest

from factors.dynamics_factor import dynamics_factor
from fgphys.estimate import graph as graphs
from fgphys.estimate.chain_lm import optimize_chain, state_values
from fgphys.estimate.models import make_model
from fgphys.estimate.noise import initial_noise
from fgphys.estimate.problem import Problem, Start
from fgphys.estimate.ransac import ransac
from fgphys.estimate.seeding import refined_seed
from fgphys.estimate.solve import AFFINE_MARGIN_SIGMAS
from tests.fgphys.helpers import paper_case


def _problem(kernel: str, seed: int = 3):
    """The smoother's own first local solve of a bouncing case with outliers: its graph in
    parts (observations, the model's contact steps, the linear free-flight steps) and its
    start (RANSAC's seed refitted)."""
    scene, truth, obs, _, _ = paper_case(seed, outlier_rate=0.1, steps=60, dt=0.05)
    model = make_model("bounce-local", scene)
    settings = dataclasses.replace(scene.estimator, kernel=kernel)
    problem = Problem.of(obs, model, settings)
    times, row_time = problem.times, problem.row_time
    seed_result = ransac(problem)
    rows = np.flatnonzero(obs.observed)  # outliers too: the robust kernel has work to do
    noise = initial_noise(problem, rows, seed_result.threshold)
    start = refined_seed(problem, Start(seed_result.states, rows, noise))
    dyn = model.dynamics
    observations = graphs.state_observation_factors(rows, row_time, obs.p_world, obs.score,
                                                    dyn.state_dim, noise.sigma, settings.kernel,
                                                    settings.kernel_scale)
    dynamics_noise = graphs.DynamicsNoise(dyn, noise.sigma, noise.q)
    affine = graphs.affine_steps(dyn, times, start, AFFINE_MARGIN_SIGMAS * noise.sigma)
    steps = graphs.dynamics_factors(dyn, times, lambda k, dt: dynamics_noise.noise_model(dt), affine)
    assert steps.linear.size() > 0 and steps.nonlinear.size() > 0  # both kinds are exercised
    return observations, steps, start, settings


def _gtsam(graph, start, settings):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(settings.max_iterations)
    params.setRelativeErrorTol(settings.relative_tolerance)
    params.setAbsoluteErrorTol(0.0)
    costs = [graph.error(state_values(start))]
    params.iterationHook = lambda _it, _before, after: costs.append(after)
    values = gtsam.LevenbergMarquardtOptimizer(graph, state_values(start), params).optimize()
    states = np.array([values.atVector(graphs.state_key(k)) for k in range(len(start))])
    return states, costs


@pytest.mark.parametrize("kernel", ["none", "huber", "cauchy"])
@pytest.mark.parametrize("linear_apart", [True, False])
def test_the_same_steps_and_solution_as_gtsams_optimiser(kernel, linear_apart):
    observations, steps, start, settings = _problem(kernel)
    whole = gtsam.NonlinearFactorGraph(observations)
    whole.push_back(steps.graph())
    reference, reference_costs = _gtsam(whole, start, settings)
    if linear_apart:
        graph = gtsam.NonlinearFactorGraph(observations)
        graph.push_back(steps.nonlinear)
        solution = optimize_chain(graph, start, settings.max_iterations,
                                  settings.relative_tolerance, steps.linear)
    else:
        solution = optimize_chain(whole, start, settings.max_iterations,
                                  settings.relative_tolerance)
    assert len(solution.costs) == len(reference_costs) > 2  # it moved, more than once
    np.testing.assert_allclose(solution.costs, reference_costs, rtol=1e-9)
    np.testing.assert_allclose(solution.states, reference, atol=1e-8)
    again = np.array([solution.values.atVector(graphs.state_key(k)) for k in range(len(start))])
    np.testing.assert_array_equal(again, solution.states)


def test_a_start_at_the_solution_stops_after_one_iteration():
    observations, steps, start, settings = _problem("huber")
    graph = gtsam.NonlinearFactorGraph(observations)
    graph.push_back(steps.nonlinear)
    solved = optimize_chain(graph, start, settings.max_iterations, settings.relative_tolerance,
                            steps.linear)
    again = optimize_chain(graph, solved.states, settings.max_iterations,
                           settings.relative_tolerance, steps.linear)
    # the same states: the same cost, but for the order its few hundred terms are summed in
    # (the linear factors' residual after a step, against at the states themselves)
    assert again.costs[0] == pytest.approx(solved.costs[-1], rel=1e-12)
    assert len(again.costs) == 2  # one iteration, and it found nothing worth another
    assert 0.0 <= again.costs[0] - again.costs[1] <= settings.relative_tolerance * again.costs[0]


def test_a_factor_between_states_that_are_not_neighbours_is_refused():
    observations, steps, start, settings = _problem("none")
    graph = gtsam.NonlinearFactorGraph(observations)
    graph.push_back(steps.nonlinear)
    model = make_model("bounce-local", paper_case(3)[0])
    graph.add(dynamics_factor(model.dynamics, graphs.state_key(0), graphs.state_key(2), 0.1,
                              gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    with pytest.raises(ValueError, match="not neighbours"):
        optimize_chain(graph, start, 10, 1e-7, steps.linear)


def test_a_variable_other_than_the_states_is_refused():
    observations, steps, start, _ = _problem("none")
    graph = gtsam.NonlinearFactorGraph(observations)
    graph.add(gtsam.PriorFactorVector(graphs.THETA_KEY, np.zeros(1),
                                      gtsam.noiseModel.Isotropic.Sigma(1, 1.0)))
    with pytest.raises(ValueError, match="not a chain"):
        optimize_chain(graph, start, 10, 1e-7, steps.linear)
    with pytest.raises(ValueError, match="not a chain"):  # a state beyond the count
        optimize_chain(observations, start[:-1], 10, 1e-7)


def test_gaussian_observations_as_linear_factors_give_the_same_steps():
    """Without a robust kernel the observations are linear factors too (assembled once,
    kept out of GTSAM's linearisation): the same costs and solution as GTSAM's optimiser on
    the observations as priors."""
    observations, steps, start, settings = _problem("none")
    whole = gtsam.NonlinearFactorGraph(observations)
    whole.push_back(steps.graph())
    reference, reference_costs = _gtsam(whole, start, settings)
    scene, _, obs, _, _ = paper_case(3, outlier_rate=0.1, steps=60, dt=0.05)
    times, row_time = obs.times()
    rows = np.flatnonzero(obs.observed)
    sigma = observations.at(0).noiseModel().sigmas()[0]  # the priors' own noise level
    linear = gtsam.GaussianFactorGraph()
    linear.push_back(steps.linear)
    linear.push_back(graphs.linear_observation_factors(rows, row_time, obs.p_world, obs.score,
                                                       6, sigma))
    solution = optimize_chain(steps.nonlinear, start, settings.max_iterations,
                              settings.relative_tolerance, linear)
    np.testing.assert_allclose(solution.costs, reference_costs, rtol=1e-9)
    np.testing.assert_allclose(solution.states, reference, atol=1e-8)


def test_a_graph_of_linear_factors_only_is_solved_in_one_step():
    """Nothing nonlinear (constant velocity, Gaussian observations): one Levenberg-
    Marquardt step is the least-squares solution, GTSAM's own elimination's."""
    scene, truth, obs, _, _ = paper_case(5, outlier_rate=0.0)
    model = make_model("cv", scene)
    times, row_time = obs.times()
    rows = np.flatnonzero(obs.observed)
    dyn = model.dynamics
    noise = graphs.DynamicsNoise(dyn, 0.1, 0.5)
    steps = graphs.dynamics_factors(dyn, times, lambda k, dt: noise.noise_model(dt),
                                    graphs.affine_steps(dyn, times, np.zeros((len(times), 6)), 0.0))
    assert steps.nonlinear.size() == 0
    linear = gtsam.GaussianFactorGraph()
    linear.push_back(steps.linear)
    linear.push_back(graphs.linear_observation_factors(rows, row_time, obs.p_world, obs.score,
                                                       6, 0.1))
    solution = optimize_chain(gtsam.NonlinearFactorGraph(), np.zeros((len(times), 6)), 100,
                              1e-7, linear)
    exact = linear.optimize()
    expected = np.array([exact.at(graphs.state_key(k)) for k in range(len(times))])
    np.testing.assert_allclose(solution.states, expected, atol=1e-9)
    assert solution.costs[-1] == pytest.approx(linear.error(exact), rel=1e-9)

"""One solve: Levenberg-Marquardt on the factor graph of a problem from a start. A global
model's graph is one anchor per segment between unmodelled impulses, its observations read
from a shared rollout; a local model's is a state per time, chained by dynamics factors.
A local model without estimated parameters is solved on the chain (fgphys.estimate.chain_lm),
the others by GTSAM's optimiser. A local model's steps that are free flight around the
start (AFFINE_MARGIN_SIGMAS from any contact) are native linear factors, and so are the
observations without a robust kernel; a step the solution then moves into contact gets the
model's factor back, and the solve goes on from there, until every linear step is still
free flight at the solution. With theta (the estimated parameters) the parameters are a
variable too, with their prior; free flight stays linear only if no parameter acts on it."""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from factors.capabilities import FloorContact
from factors.jacobians import FactorError
from factors.parameters import finite_theta, prior_factor
from factors.rollout import Rollout
from fgphys.estimate import graph as graphs
from fgphys.estimate import physical
from fgphys.estimate.chain_lm import optimize_chain, state_values
from fgphys.estimate.contact_steps import contact_band, contact_steps
from fgphys.estimate.crossings import across_crossings
from fgphys.estimate.problem import Problem, Start

# A local step is a native linear factor if free flight holds this many observation sigmas
# around its start; LM moves a seeded state by about one sigma.
AFFINE_MARGIN_SIGMAS = 5.0
# other starting values of a global model's parameters (see multi_start): most balls'
MULTI_START = {"restitution": (0.5, 0.8), "drag": (0.2,)}


@dataclass(frozen=True)
class Solve:
    states: np.ndarray
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    costs: tuple[float, ...]
    segments: tuple[tuple[int, Rollout], ...]  # global models: (first time index, rollout)
    rollouts: int | None
    n_observation_factors: int
    theta: np.ndarray | None = None  # the estimated parameters, where there are any
    breaks: tuple[int, ...] = ()  # steps with an unmodelled impulse inside
    contact: tuple[int, ...] = ()  # steps on the floor, with the contact intensity
    # near crossings solved from their other side and not kept (fgphys.estimate.crossings)
    rejected_crossings: tuple[int, ...] = ()

    @property
    def rollout(self) -> Rollout | None:
        return self.segments[0][1] if self.segments else None


def solve(problem: Problem, start: Start, across: frozenset | None = None) -> Solve:
    """Levenberg-Marquardt from `start` (its theta: the parameters' starting values, or
    None to hold them as the model has them); see the module's note. `across`, where not
    None: a local model solves again from each near crossing's other side but at the steps
    in it (fgphys.estimate.crossings)."""
    if problem.model.parametrisation == "global":
        return _solve_global(problem, start)
    return _solve_local(problem, start, across)


def _solve_global(problem: Problem, start: Start) -> Solve:
    """An anchor per segment (`start.breaks` cut the motion), every observation's factor on
    its segment's rollout."""
    obs, model, settings, times, row_time = (problem.obs, problem.model, problem.settings,
                                             problem.times, problem.row_time)
    theta, rows, breaks, noise = start.theta, start.rows, start.breaks, start.noise
    space = model.parameters if theta is not None else None
    dyn = model.dynamics if space is None else space.model(theta)
    bounds = [0] + [b + 1 for b in breaks] + [len(times)]
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    segments = []
    for i, (a, b) in enumerate(zip(bounds, bounds[1:])):
        rolling = isinstance(dyn, FloorContact) and dyn.rests(start.states[a])
        rollout = Rollout(model.dynamics, times[a:b], anchor_index=0, parameters=space,
                          rolling=rolling)
        mine = rows[(row_time[rows] >= a) & (row_time[rows] < b)]
        graph.push_back(graphs.rollout_observation_factors(
            rollout, mine, row_time, obs.z, obs.score, noise.sigma, settings.kernel,
            settings.kernel_scale, segment=i, first=a, measure=problem.measure,
            which=obs.camera))
        initial.insert(graphs.anchor_key(i), rollout.anchor_for(start.states[a], theta))
        segments.append((a, rollout))
    with_prior(graph, initial, space, theta)
    values, costs = optimize(graph, initial, settings)
    theta = theta_of(values, space)
    states = np.concatenate([rollout.states(values.atVector(graphs.anchor_key(i)), theta)
                             for i, (_, rollout) in enumerate(segments)])
    return Solve(finite(states), graph, values, costs, tuple(segments),
                 sum(r.rollouts for _, r in segments), len(rows), theta, breaks)


def _solve_local(problem: Problem, start: Start, across: frozenset | None) -> Solve:
    obs, model, settings, times, row_time = (problem.obs, problem.model, problem.settings,
                                             problem.times, problem.row_time)
    theta, rows, breaks, noise = start.theta, start.rows, start.breaks, start.noise
    space = model.parameters if theta is not None else None
    dyn = model.dynamics if space is None else space.model(theta)
    # without a robust kernel, points (not pixels) are linear observations
    gaussian = settings.kernel == "none" and space is None and problem.measure.linear
    if gaussian:
        observations = gtsam.NonlinearFactorGraph()
        fixed_linear = graphs.linear_observation_factors(
            rows, row_time, obs.p_world, obs.score, dyn.state_dim, noise.sigma)
    else:
        observations = graphs.state_observation_factors(rows, row_time, obs.z, obs.score,
                                                        dyn.state_dim, noise.sigma,
                                                        settings.kernel, settings.kernel_scale,
                                                        problem.measure, obs.camera)
        fixed_linear = gtsam.GaussianFactorGraph()
    # with the spin's prior: linear factors about zero states, their Jacobian fixed
    fixed_linear.push_back(graphs.extra_state_prior(
        dyn.state_dim, problem.dim, physical.DEFAULT_PRIOR_SIGMA["spin"]))
    dynamics = noise.dynamics(dyn, settings)
    states = np.asarray(start.states, dtype=float)
    if space is None or set(p.split("[")[0] for p in space.names) <= physical.CONTACT_ONLY:
        affine = graphs.affine_steps(dyn, times, states, AFFINE_MARGIN_SIGMAS * noise.sigma)
    else:
        affine = [None] * (len(times) - 1)
    contact, noise_for_step = _contact_noise(dyn, times, states, noise, settings, dynamics)
    for k in contact:
        affine[k] = None
    while True:
        steps = graphs.dynamics_factors(dyn, times, noise_for_step, affine, space, breaks,
                                        dynamics.broken_noise_model)
        graph = gtsam.NonlinearFactorGraph(observations)
        if space is None:
            graph.push_back(steps.nonlinear)
            linear = gtsam.GaussianFactorGraph()
            linear.push_back(steps.linear)
            linear.push_back(fixed_linear)
            solution, rejected = _solve_chain(graph, linear, states, dyn, times, settings,
                                              across)
            values, costs, states = solution.values, solution.costs, finite(solution.states)
        else:
            graph.push_back(steps.graph())
            graph.push_back(graphs.as_nonlinear(fixed_linear, dyn.state_dim, len(times)))
            initial = state_values(states)
            with_prior(graph, initial, space, theta)
            values, costs = optimize(graph, initial, settings)
            rejected = ()
            if across is not None:
                values, costs, rejected = _across_crossings(graph, values, costs, space,
                                                            times, settings, across)
            states = finite(np.array([values.atVector(graphs.state_key(k))
                                      for k in range(len(times))]))
        solved_theta = theta_of(values, space)
        now = graphs.affine_steps(dyn if space is None else space.model(solved_theta), times,
                                  states, 0.0)
        moved = [k for k, step in enumerate(affine) if step is not None and now[k] is None]
        if not moved:
            if space is None:  # the whole graph, for the marginals
                graph = gtsam.NonlinearFactorGraph(observations)
                graph.push_back(steps.graph())
                graph.push_back(graphs.as_nonlinear(fixed_linear, dyn.state_dim,
                                                    len(times)))
            return Solve(states, graph, values, costs, (), None, len(rows), solved_theta, breaks,
                         contact, rejected)
        for k in moved:
            affine[k] = None


def _solve_chain(graph, linear, states, dyn, times, settings, across):
    """(optimize_chain from `states`, and again across a contact at a step's end but at the
    steps in `across`, if not None (fgphys.estimate.crossings); the steps not kept)."""
    def run(start_states):
        return optimize_chain(graph, start_states, settings.max_iterations,
                              settings.relative_tolerance, linear)

    def resolve(start_states):
        try:
            found = run(start_states)
        except (FactorError, RuntimeError):
            return None
        return found, found.costs[-1]

    solution = run(states)
    if across is None:
        return solution, ()
    found, _, rejected = across_crossings(dyn, times, solution.states, solution,
                                          solution.costs[-1], resolve, across)
    return found, rejected


def _across_crossings(graph, values, costs, space, times, settings, skip):
    """fgphys.estimate.crossings on a solve with parameters, but at the steps in `skip`:
    theta starts where LM left it. (values, costs, the steps not kept)."""
    theta = values.atVector(graphs.THETA_KEY)
    states = np.array([values.atVector(graphs.state_key(k)) for k in range(len(times))])

    def resolve(start_states):
        initial = state_values(start_states)
        initial.insert(graphs.THETA_KEY, np.asarray(theta, dtype=float))
        try:
            found, found_costs = optimize(graph, initial, settings)
        except (FactorError, RuntimeError):
            return None
        return (found, costs + found_costs[1:]), found_costs[-1]

    (values, costs), _, rejected = across_crossings(space.model(theta), times, states,
                                                    (values, costs), costs[-1], resolve, skip)
    return values, costs, rejected


def _contact_noise(dyn, times, states, noise, settings, dynamics):
    """The steps on the floor at `states` (fgphys.estimate.contact_steps), and each step's
    noise model from (k, dt): the contact intensity's on those, `dynamics`' elsewhere."""
    contact_dynamics = noise.contact_dynamics(dyn, settings)
    if contact_dynamics is None:
        return (), lambda k, dt: dynamics.noise_model(dt)
    mask = contact_steps(dyn, times, states, contact_band(noise.sigma))
    return (tuple(np.flatnonzero(mask).tolist()),
            lambda k, dt: (contact_dynamics if mask[k] else dynamics).noise_model(dt))


def multi_start(problem: Problem, start: Start, direct: Solve) -> Solve:
    """A global model that estimates parameters, solved again from other starts, the best
    kept: a start from the configured (wrong) parameters can sit in another basin of the
    one-anchor problem (the bounce times shift with the parameters, and the whole rollout
    with them). The other starts: each estimated parameter in turn set to the values of
    MULTI_START, the anchor refitted to the seed with the parameters held there."""
    best = direct
    theta = start.theta
    for j, name in enumerate(problem.model.parameters.names):
        for value in MULTI_START.get(name, ()):
            if value == theta[j]:
                continue
            other = theta.copy()
            other[j] = value
            try:
                candidate = solve(problem, replace(start, theta=other))
            except (FactorError, RuntimeError):
                continue
            if candidate.costs[-1] < best.costs[-1]:
                best = candidate
    return best


def with_prior(graph, initial, space, theta) -> None:
    """theta as a variable with its prior, where parameters are estimated."""
    if space is not None:
        graph.add(prior_factor(space, graphs.THETA_KEY))
        initial.insert(graphs.THETA_KEY, np.asarray(theta, dtype=float))


def theta_of(values, space):
    return None if space is None else finite_theta(values.atVector(graphs.THETA_KEY).copy())


def optimize(graph, initial, settings):
    """GTSAM's Levenberg-Marquardt: (values, the cost at the start and after each iteration)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(settings.max_iterations)
    params.setRelativeErrorTol(settings.relative_tolerance)
    params.setAbsoluteErrorTol(0.0)
    costs = [graph.error(initial)]
    params.iterationHook = lambda _it, _before, after: costs.append(after)
    values = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    return values, tuple(costs)


def finite(states):
    if not np.all(np.isfinite(states)):
        raise FactorError("the optimiser produced non-finite states")
    return states

"""The batch smoother: RANSAC seeds the trajectory and picks the observations, then
Levenberg-Marquardt refines the whole sequence on the factor graph. The noise level is
estimated from the data (unless the scene gives it), the inliers are re-gated against the
refined trajectory and the graph solved again until the inlier set settles. It returns an
estimate at every distinct input time, observed or not."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.jacobians import FactorError
from factors.rollout import Rollout
from fgphys import graph as graphs
from fgphys.errors import InputError
from fgphys.models import ModelChoice, make_model
from fgphys.noise import third_difference_sigma
from fgphys.observations import Observations
from fgphys.ransac import RansacResult, ransac
from fgphys.scene import Scene
from fgphys.settings import EstimatorSettings

# sqrt of the chi-square 0.999 quantile for 2 and 3 degrees of freedom: the final gate
CHI_GATE = {2: 3.7169, 3: 4.0331}
MAX_REGATING_PASSES = 4


class EstimationError(RuntimeError):
    """The estimator could not produce a trajectory from this input (e.g. a factor met
    non-finite numbers). Reported like bad input: one line, exit status 2."""


@dataclass(frozen=True)
class SmootherResult:
    model: str
    t_s: np.ndarray  # (T,) distinct input times
    p_world: np.ndarray  # (T, dim)
    v_world: np.ndarray  # (T, dim)
    inlier: np.ndarray  # (T,) 1.0 used, 0.0 rejected, NaN nothing observed
    chosen_row: np.ndarray  # (T,) the observation row used at each time, -1 for none
    obs_sigma: float  # the observation sigma used (m)
    costs: tuple[float, ...] = ()  # graph error per LM iteration, last pass
    passes: int = 0
    rollouts: int | None = None  # global models: rollouts over the whole solve
    ransac: RansacResult | None = None
    covariance: np.ndarray | None = None  # (T, state_dim, state_dim) when asked for


def smooth(obs: Observations, scene: Scene, model_name: str,
           covariances: bool = False) -> SmootherResult:
    """Estimate the trajectory behind `obs` with the named model of `scene`."""
    if obs.dim != scene.dim:
        raise InputError(f"observations are {obs.dim}D but the scene is {scene.dim}D")
    model = make_model(model_name, scene)
    if model.parametrisation == "none":
        return _best_observation(obs, model.name)
    try:
        return _smooth(obs, model, scene.estimator, covariances)
    except FactorError as exc:
        raise EstimationError(f"model '{model.name}': {exc}") from None


def _smooth(obs, model: ModelChoice, settings: EstimatorSettings, covariances: bool):
    times, row_time = obs.times()
    seed = ransac(obs, model, settings)
    rows = np.flatnonzero(seed.inlier_rows)
    sigma = _sigma(obs, rows, settings, seed.threshold)
    gate = settings.gate_sigmas or CHI_GATE[obs.dim]
    estimate = seed.states
    solve = None
    for passes in range(1, MAX_REGATING_PASSES + 1):
        solve = _solve(obs, model, settings, times, row_time, rows, sigma, estimate)
        estimate = solve.states
        chosen, new_rows = _gate(obs, row_time, len(times), estimate, sigma, gate)
        if len(new_rows) < model.min_sample:
            break
        sigma_new = _sigma(obs, new_rows, settings, seed.threshold)
        if np.array_equal(new_rows, rows) and sigma_new == sigma:
            break
        rows, sigma = new_rows, sigma_new
    chosen, rows = _gate(obs, row_time, len(times), estimate, sigma, gate)
    inlier = np.full(len(times), np.nan)
    observed_times = np.unique(row_time[obs.observed])
    inlier[observed_times] = 0.0
    inlier[row_time[rows]] = 1.0
    chosen_row = np.where(np.isnan(inlier), -1, chosen)
    d = obs.dim
    positions = estimate[:, :d]
    velocities = estimate[:, d:] if model.dynamics.state_dim > d else _gradient(times, positions)
    return SmootherResult(
        model=model.name, t_s=times, p_world=positions, v_world=velocities, inlier=inlier,
        chosen_row=chosen_row, obs_sigma=sigma, costs=solve.costs, passes=passes,
        rollouts=solve.rollouts, ransac=seed,
        covariance=_covariances(solve, model) if covariances else None,
    )


@dataclass(frozen=True)
class _Solve:
    states: np.ndarray
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    costs: tuple[float, ...]
    rollout: Rollout | None
    rollouts: int | None


def _solve(obs, model, settings, times, row_time, rows, sigma, initial_states) -> _Solve:
    dyn = model.dynamics
    kernel, scale = settings.kernel, settings.kernel_scale
    initial = gtsam.Values()
    rollout = None
    if model.parametrisation == "global":
        rollout = Rollout(dyn, times, anchor_index=0)
        graph = graphs.rollout_observation_factors(rollout, rows, row_time, obs.p_world,
                                                   obs.score, sigma, kernel, scale)
        initial.insert(graphs.ANCHOR_KEY, np.asarray(initial_states[0], dtype=float))
    else:
        graph = graphs.dynamics_factors(dyn, times, sigma, settings.k1, settings.k2)
        graph.push_back(graphs.state_observation_factors(rows, row_time, obs.p_world, obs.score,
                                                         dyn.state_dim, sigma, kernel, scale))
        for k, state in enumerate(initial_states):
            initial.insert(graphs.state_key(k), np.asarray(state, dtype=float))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(settings.max_iterations)
    params.setRelativeErrorTol(settings.relative_tolerance)
    params.setAbsoluteErrorTol(0.0)
    costs = [graph.error(initial)]
    params.iterationHook = lambda _it, _before, after: costs.append(after)
    values = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    if model.parametrisation == "global":
        states = rollout.at(values.atVector(graphs.ANCHOR_KEY))[0].copy()
    else:
        states = np.array([values.atVector(graphs.state_key(k)) for k in range(len(times))])
    if not np.all(np.isfinite(states)):
        raise FactorError("the optimiser produced non-finite states")
    return _Solve(states, graph, values, tuple(costs), rollout,
                  None if rollout is None else rollout.rollouts)


def _gate(obs, row_time, n_times, states, sigma, gate):
    """Per time, the candidate nearest the trajectory; an inlier if within the gate."""
    rows = np.flatnonzero(obs.observed)
    d = obs.dim
    sq = obs.score[rows] * np.sum((states[row_time[rows], :d] - obs.p_world[rows]) ** 2, axis=1)
    order = np.lexsort((sq, row_time[rows]))
    first = np.ones(len(order), dtype=bool)
    first[1:] = row_time[rows][order][1:] != row_time[rows][order][:-1]
    best = order[first]
    chosen = np.full(n_times, -1)
    chosen[row_time[rows[best]]] = rows[best]
    keep = best[sq[best] < (gate * sigma) ** 2]
    return chosen, np.sort(rows[keep])


def _sigma(obs, rows, settings, threshold) -> float:
    if settings.obs_sigma is not None:
        return settings.obs_sigma
    observed = obs.p_world[obs.observed]
    extent = float(np.max(np.ptp(observed, axis=0))) if len(observed) else 0.0
    floor = max(1e-9 * extent, 1e-12)  # noiseless data: keep the weights finite
    estimate = third_difference_sigma(obs.t_s[rows], obs.p_world[rows])
    if estimate is None:
        estimate = threshold / 3.0
    return max(estimate, floor)


def _covariances(solve: _Solve, model: ModelChoice) -> np.ndarray:
    marginals = gtsam.Marginals(solve.graph, solve.values)
    if solve.rollout is not None:
        anchor_cov = marginals.marginalCovariance(graphs.ANCHOR_KEY)
        _, jacobians = solve.rollout.at(solve.values.atVector(graphs.ANCHOR_KEY))
        return np.einsum("kij,jl,kml->kim", jacobians, anchor_cov, jacobians)
    return np.array([marginals.marginalCovariance(graphs.state_key(k))
                     for k in range(len(solve.states))])


def _gradient(times, positions):
    if len(times) < 2:
        return np.zeros_like(positions)
    return np.gradient(positions, times, axis=0)


def _best_observation(obs: Observations, name: str) -> SmootherResult:
    """The `none` model: the best-scored candidate at each time, as it is; unobserved times
    interpolated linearly between their neighbours (held constant beyond the ends)."""
    times, row_time = obs.times()
    rows = np.flatnonzero(obs.observed)
    order = np.lexsort((rows, -obs.score[rows], row_time[rows]))
    first = np.ones(len(order), dtype=bool)
    first[1:] = row_time[rows][order][1:] != row_time[rows][order][:-1]
    best = rows[order[first]]
    chosen = np.full(len(times), -1)
    chosen[row_time[best]] = best
    have = chosen >= 0
    positions = np.column_stack([
        np.interp(times, times[have], obs.p_world[chosen[have], axis])
        for axis in range(obs.dim)])
    inlier = np.where(have, 1.0, np.nan)
    return SmootherResult(model=name, t_s=times, p_world=positions,
                          v_world=_gradient(times, positions), inlier=inlier,
                          chosen_row=chosen, obs_sigma=float("nan"))

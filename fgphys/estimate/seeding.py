"""Where a batch solve starts: RANSAC picks the inliers and a trajectory through a minimal
sample, which is refitted as the model's exact (global) trajectory to all of RANSAC's
inliers (the local optimisation step of LO-RANSAC), so that a local smoother starts from
a trajectory that already obeys the dynamics through every bounce. A physical model's
RANSAC is sequential, to find unmodelled impulses (fgphys.estimate.impulses); a local
model's long sequence is seeded window by window."""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from factors.jacobians import FactorError
from fgphys.errors import InputError
from fgphys.estimate.impulses import segmented_ransac
from fgphys.estimate.noise import Noise, initial_noise
from fgphys.estimate.problem import Problem, Start
from fgphys.estimate.ransac import RansacResult, ransac
from fgphys.estimate.solve import MULTI_START, multi_start, solve
from fgphys.estimate.states import states_for
from fgphys.io.observations import Observations

SEED_WINDOW_TIMES = 100  # beyond twice this many times, a local model is seeded by windows


@dataclass(frozen=True)
class Seed:
    result: RansacResult
    states: np.ndarray  # RANSAC's trajectory refitted to its inliers
    breaks: tuple[int, ...]  # the unmodelled impulses found


def ransac_start(problem: Problem, seeder: Problem) -> Start:
    """The start of `problem`'s solve: the seed of `seeder` (the same problem, or another
    model's on the same observations), the parameters at the seed's best values."""
    model = problem.model
    space = model.parameters
    theta = None if space is None else space.theta0.copy()
    seed = seeded(seeder)
    if space is not None and seeder.model is model:
        seed, theta = _best_seed(problem, seed, theta)
    states = states_for(model, seed.states, problem.times, problem.dim)
    rows = np.flatnonzero(seed.result.inlier_rows)
    noise = initial_noise(problem, rows, seed.result.threshold, states)
    return Start(states, rows, noise, theta, seed.breaks, seed.result)


def seeded(problem: Problem) -> Seed:
    """RANSAC and its refit. A local model's long sequence is seeded in windows of
    SEED_WINDOW_TIMES times (the last one overlapping its neighbour), each time taking the
    window it is most central in: one two-point trajectory cannot span minutes of bounces
    (its errors grow with each), and RANSAC's cost then grows only linearly with the
    length. Times no window could seed are interpolated."""
    obs, model, times, row_time = problem.obs, problem.model, problem.times, problem.row_time
    if model.parametrisation != "local" or len(times) <= 2 * SEED_WINDOW_TIMES:
        return _window_seed(problem)
    T = len(times)
    starts = list(range(0, T - SEED_WINDOW_TIMES, SEED_WINDOW_TIMES)) + [T - SEED_WINDOW_TIMES]
    seeds, first_error = [], None
    for start in starts:
        stop = start + SEED_WINDOW_TIMES
        mask = (row_time >= start) & (row_time < stop)
        try:
            seeds.append((start, stop, _window_seed(problem.on(obs.subset(mask))),
                          np.flatnonzero(mask)))
        except InputError as exc:
            first_error = first_error or exc
    if not seeds:
        raise first_error
    return _joined(problem, seeds)


def _joined(problem: Problem, seeds) -> Seed:
    """The windows' seeds as one: each time from the window it is most central in."""
    times, row_time = problem.times, problem.row_time
    T = len(times)
    states = np.full((T, problem.model.dynamics.state_dim), np.nan)
    inliers = np.zeros(len(problem.obs.t_s), dtype=bool)
    centres = np.array([0.5 * (a + b - 1) for a, b, *_ in seeds])
    owner = np.argmin(np.abs(np.arange(T)[:, None] - centres[None, :]), axis=1)
    breaks = []
    for i, (start, stop, seed, window_rows) in enumerate(seeds):
        mine = np.flatnonzero((owner == i) & (np.arange(T) >= start) & (np.arange(T) < stop))
        states[mine] = seed.states[mine - start]
        picked = window_rows[seed.result.inlier_rows]
        inliers[picked[np.isin(row_time[picked], mine)]] = True
        breaks += [start + b for b in seed.breaks if owner[start + b] == i]
    known = ~np.isnan(states[:, 0])
    for j in range(states.shape[1]):
        states[~known, j] = np.interp(times[~known], times[known], states[known, j])
    results = [seed.result for _, _, seed, _ in seeds]
    composite = RansacResult(states, inliers, results[0].sample_rows,
                             float(np.median([r.threshold for r in results])),
                             int(sum(r.min_inliers for r in results)),
                             sum(r.iterations for r in results))
    return Seed(composite, states, tuple(sorted(breaks)))


def _window_seed(problem: Problem) -> Seed:
    """RANSAC's result, its refitted states, the breaks: a physical model's RANSAC is
    sequential, to find unmodelled impulses (fgphys.estimate.impulses)."""
    model = problem.model
    if problem.settings.detect_impulses and model.spec.physical:
        # drag free too (see fgphys.estimate.selection), on a simulator's analytic twin
        twin = model.analytic_twin or model
        merge_model = twin.extended(("drag",)) if "drag" in model.detectable else model
        segmented = segmented_ransac(problem, partial(_refit, problem.with_model(merge_model)))
        result, breaks = segmented.result, segmented.breaks
    else:
        result, breaks = ransac(problem), ()
    rows = np.flatnonzero(result.inlier_rows)
    noise = initial_noise(problem, rows, result.threshold, result.states)
    return Seed(result, refined_seed(problem, Start(result.states, rows, noise, breaks=breaks)),
                breaks)


def _refit(problem: Problem, obs: Observations, result: RansacResult) -> np.ndarray:
    """A RANSAC hypothesis refitted to its inliers (of `obs`) as the model's exact (global)
    trajectory, for fgphys.estimate.impulses; with the parameters estimated too where the
    model has them, from each of the multi-start values: whether one trajectory explains two
    segments is a question about the model with its parameters free, or a wrong
    restitution would look like a break at every bounce."""
    model = problem.model
    if model.dynamics.state_dim == obs.dim:
        return result.states
    here = problem.on(obs)
    rows = np.flatnonzero(result.inlier_rows)
    noise = Noise(initial_noise(here, rows, result.threshold).sigma)
    whole = here.with_model(replace(model, parametrisation="global"))
    theta = None if model.parameters is None else model.parameters.theta0
    start = Start(result.states, rows, noise, theta)
    try:
        fit = solve(whole, start)
        if theta is not None:
            fit = multi_start(whole, start, fit)
    except (FactorError, RuntimeError):
        return result.states  # keep the hypothesis RANSAC found
    return fit.states


def refined_seed(problem: Problem, start: Start) -> np.ndarray:
    """RANSAC's two-point trajectory (`start.states`) refitted, as the model's exact (global)
    trajectory, to all of RANSAC's inliers (`start.rows`)."""
    model = problem.model
    if model.parametrisation != "local" or model.dynamics.state_dim == problem.dim:
        return start.states
    whole = problem.with_model(replace(model, parametrisation="global"))
    try:
        return solve(whole, replace(start, noise=Noise(start.noise.sigma))).states
    except (FactorError, RuntimeError):
        return start.states  # keep the hypothesis RANSAC found


def _best_seed(problem: Problem, seed: Seed, theta: np.ndarray) -> tuple[Seed, np.ndarray]:
    """RANSAC at the configured parameters and at each MULTI_START value of restitution:
    a wrong restitution fits only the flight before the first bounce, and the inliers
    RANSAC then finds are too few to put it right. The seed with the most inliers wins
    (the first of equals), with the parameters it was found at."""
    model = problem.model
    space = model.parameters
    best = (int(seed.result.inlier_rows.sum()), seed, theta)
    if best[0] >= len(np.unique(problem.row_time[problem.obs.observed])):
        return seed, theta  # every observed time an inlier: another can only tie, and lose
    for j, name in enumerate(space.names):
        if name != "restitution":
            continue
        for value in MULTI_START[name]:
            start = theta.copy()
            start[j] = value
            try:
                other = seeded(problem.with_model(replace(model, dynamics=space.model(start))))
            except InputError:
                continue
            if int(other.result.inlier_rows.sum()) > best[0]:
                best = (int(other.result.inlier_rows.sum()), other, start)
    return best[1], best[2]

"""RANSAC, driven by the dynamics model: sample a minimal set of observations, solve the
model's trajectory through them (shooting, for models without a closed form), score every
observed time against it (MSAC: truncated squared distance, the threshold scaled by each
observation's weight, one candidate per time) and keep the best. Its trajectory seeds
Levenberg-Marquardt and its inliers pick the observations the smoother starts from."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from factors.capabilities import FloorContact, ForwardSimulator, Gravitating
from factors.jacobians import FactorError
from factors.rollout import propagate
from fgphys.errors import InputError
from fgphys.estimate.measurement import Pixels
from fgphys.estimate.pixel_samples import pixel_hypotheses, under_floor
from fgphys.estimate.noise import Noise
from fgphys.estimate.problem import Problem, Start
from fgphys.estimate.solve import solve
from fgphys.estimate.states import states_for
from fgphys.io.observations import Observations, cheapest_per_time

PAPER_THRESHOLD_FRACTION = 0.14  # Table I(a, c): a 140 cm threshold over 1000 cm sequences
MIN_THRESHOLD_M = 1e-9  # a ball at rest has no extent: its threshold must still be positive
# Shooting a simulator through a sample: a miss of 1% of the inlier threshold changes no
# inlier decision that matters; a few Gauss-Newton steps, each 2 x state_dim + 1 rollouts.
SHOOT_TOLERANCE = 0.01
SHOOT_REACH = 10.0
SHOOT_ITERATIONS = 4
LEADERS = 5  # pixels: RANSAC's best hypotheses that are refitted (LO-RANSAC) before one is chosen
MIN_PIXEL_ITERATIONS = 20  # pixels: samples enough where the best explains every time


@dataclass(frozen=True)
class RansacResult:
    states: np.ndarray  # (T, state_dim): the best hypothesis at every distinct time
    inlier_rows: np.ndarray  # (N,) bool: at most one per time
    sample_rows: tuple[int, ...]  # the minimal sample behind the best hypothesis
    threshold: float  # metres, for a weight-1 observation
    min_inliers: int
    iterations: int


def default_threshold(obs: Observations) -> float:
    """14% of the observations' extent, in their units (metres, or pixels)."""
    p = obs.z[obs.observed]
    extent = np.linalg.norm(np.percentile(p, 95, axis=0) - np.percentile(p, 5, axis=0))
    return max(PAPER_THRESHOLD_FRACTION * extent, MIN_THRESHOLD_M)


def default_min_inliers(times: np.ndarray, min_sample: int) -> int:
    """(t_f - t_i) / (5 t_s) with t_s the median step, and never below a determined fit
    (the minimal sample and one more)."""
    if len(times) < 2:
        return min_sample
    t_step = float(np.median(np.diff(times)))
    paper = int((times[-1] - times[0]) / (5.0 * t_step)) if t_step > 0 else 0
    return max(paper, min_sample + 1)


def ransac(problem: Problem) -> RansacResult:
    obs, model, settings = problem.obs, problem.model, problem.settings
    times, row_time = problem.times, problem.row_time
    rows = np.flatnonzero(obs.observed)
    observed_times = np.unique(row_time[rows])
    size = problem.min_sample
    if len(observed_times) < size:
        raise InputError(f"model '{model.name}' needs observations at {size} or "
                         f"more times; there are {len(observed_times)}")
    threshold = settings.ransac_threshold or default_threshold(obs)
    min_inliers = settings.ransac_min_inliers or default_min_inliers(times, size)
    rng = np.random.default_rng(settings.seed)
    weight = obs.score[rows]
    best = None
    leaders = []  # pixels: the best few, each refitted to its inliers before one is chosen
    needed = settings.ransac_iterations
    for iteration in range(settings.ransac_iterations):
        if iteration >= needed:
            break
        sample = _draw(rng, rows, row_time, size)
        if sample is None:
            continue
        for states in _hypotheses(problem, sample, threshold):
            scored = _score(problem, states, rows, weight, threshold) + (sample,)
            if best is None or scored[0] < best[0]:
                best = scored
                if obs.pixels:
                    needed = _adaptive_iterations(scored, len(observed_times),
                                                  settings.ransac_iterations)
            if obs.pixels:
                leaders = _kept(leaders, scored)
    if leaders:
        best = _locally_optimised(problem, leaders, rows, weight, threshold) or best
    if best is None:
        hint = ("; no trajectory in front of the camera and above the floor meets three of "
                "the pixels: check the camera's rvec and tvec (OpenCV's world-to-camera) and "
                "the floor") if obs.pixels else ""
        raise InputError(f"RANSAC could not solve model '{model.name}' through any sample{hint}")
    _, states, chosen, sq, sample = best
    states = states_for(model, states, times, obs.dim)  # a surrogate's: as the model's
    inliers = np.zeros(len(obs.t_s), dtype=bool)
    inlier_local = chosen[chosen >= 0]
    inlier_local = inlier_local[sq[inlier_local] < 1.0]
    inliers[rows[inlier_local]] = True
    if inliers.sum() < min_inliers:
        raise InputError(f"RANSAC: the best '{model.name}' trajectory has {int(inliers.sum())} "
                         f"inliers, fewer than the {min_inliers} needed (threshold "
                         f"{threshold:.3g} {problem.measure.unit}; see estimator.ransac_threshold "
                         "and ransac_min_inliers)")
    return RansacResult(states, inliers, tuple(int(s) for s in sample), threshold, min_inliers,
                        settings.ransac_iterations)


def _score(problem, states, rows, weight, threshold):
    """(MSAC cost, states, per time the local row chosen, the rows' truncated squares)."""
    sq = weight * np.sum(problem.residuals(states, rows) ** 2, axis=1) / threshold ** 2
    cost, chosen = _per_time_best(np.minimum(sq, 1.0), problem.row_time[rows], len(problem.times))
    return cost, states, chosen, sq


def _adaptive_iterations(scored, n_times: int, most: int) -> int:
    """Pixels: MIN_PIXEL_ITERATIONS samples where the best hypothesis explains every observed
    time, else the setting's. Adaptive RANSAC's usual stop (once an all-inlier sample was
    likely drawn, at the best's share of inliers) assumes that a clean sample gives
    a hypothesis near the truth; three pixels of a camera that sees depth poorly (TT3D's back
    camera, 25 m away with a long lens) give one metres off along the rays, which explains
    most of the flight but not its bounce, and stopping there lost flights 042 and 048."""
    _, _, chosen, sq, _ = scored
    picked = chosen[chosen >= 0]
    explained = int(np.sum(sq[picked] < 1.0))
    return MIN_PIXEL_ITERATIONS if explained >= n_times else most


def _kept(leaders: list, scored) -> list:
    """The LEADERS cheapest hypotheses so far."""
    return sorted(leaders + [scored], key=lambda s: s[0])[:LEADERS]


def _locally_optimised(problem, leaders, rows, weight, threshold):
    """LO-RANSAC for pixels: three pixels fix a trajectory only roughly where depth is
    weakly seen (a far camera), and a rough one can sit in another basin (another count of
    bounces); each of the best few is refitted, as the model's exact (global) trajectory, to
    the observations within the threshold of it, and scored again. The best refitted one,
    or None where no refit succeeds."""
    whole = problem.with_model(replace(problem.model, parametrisation="global"))
    best = None
    for cost, states, chosen, sq, sample in leaders:
        picked = chosen[chosen >= 0]
        inliers = rows[picked[sq[picked] < 1.0]]
        states = states_for(whole.model, states, problem.times, problem.dim)
        try:
            refit = solve(whole, Start(states, inliers, Noise(threshold / 3.0))).states
        except (FactorError, RuntimeError):
            continue
        if under_floor(problem, refit, whole.model.dynamics, problem.row_time[inliers]):
            continue  # the refit found its way through the floor, as no hypothesis may
        scored = _score(problem, refit, rows, weight, threshold) + (sample,)
        if best is None or scored[0] < best[0]:
            best = scored
    return best


def _draw(rng, rows, row_time, size):
    picked = rng.choice(rows, size=size, replace=False) if len(rows) >= size else None
    if picked is None or len(np.unique(row_time[picked])) < size:
        return None  # candidates at one time do not determine a motion
    return np.sort(picked)


def _per_time_best(cost_rows, row_time_rows, n_times):
    """MSAC cost with one candidate per time: the cheapest; and which local row it was."""
    chosen_local = cheapest_per_time(cost_rows, row_time_rows)
    chosen = np.full(n_times, -1)
    chosen[row_time_rows[chosen_local]] = chosen_local
    return float(cost_rows[chosen_local].sum()), chosen


def _hypotheses(problem, sample, threshold) -> list:
    """The model's trajectories through the sampled observations, at every distinct time:
    the one shot through both, and where both lie on the floor the one rolling from one
    to the other (the model's `rolling_through`); from pixels, the one through three."""
    if isinstance(problem.measure, Pixels):
        return pixel_hypotheses(problem, sample, threshold)
    model, obs, times, row_time = problem.model, problem.obs, problem.times, problem.row_time
    dyn = model.dynamics
    a = sample[0]
    z_a = obs.p_world[a]
    if model.min_sample == 1:
        starts = [z_a.copy()]
    elif isinstance(dyn, ForwardSimulator):
        states = _forward_hypothesis(dyn, obs, times, row_time, sample, threshold)
        return [] if states is None else [states]
    else:
        b = sample[1]
        dt = float(obs.t_s[b] - obs.t_s[a])
        starts = [solve_two_points(dyn, z_a, obs.p_world[b], dt)]
        if isinstance(dyn, FloorContact):
            starts.append(dyn.rolling_through(z_a, obs.p_world[b], dt, threshold))
    out = []
    for state in starts:
        if state is None:
            continue
        try:
            out.append(propagate(dyn, state, times, int(row_time[a]))[0])
        except Exception:  # a wild sample can overflow a model; it is just a bad hypothesis
            continue
    return out


def _forward_hypothesis(dyn, obs, times, row_time, sample, threshold):
    """For a model that runs forwards only (a simulator): the state at the earliest time
    whose simulated trajectory passes through both samples, by Gauss-Newton shooting from
    the analytic surrogate's guess. A guess missing by more than SHOOT_REACH thresholds is
    given up: shooting across an unmodelled contact rarely converges, and other samples
    will do."""
    a, b = sample
    ka, kb = int(row_time[a]), int(row_time[b])
    z = np.concatenate([obs.p_world[a], obs.p_world[b]])
    d = obs.dim
    guess = solve_two_points(dyn.surrogate, obs.p_world[a], obs.p_world[b],
                             float(obs.t_s[b] - obs.t_s[a]))
    if guess is None:
        return None
    try:
        state = dyn.lift(propagate(dyn.surrogate, guess, times[:ka + 1], ka)[0][0])
        head = times[:kb + 1]
        for _ in range(SHOOT_ITERATIONS):
            states, _ = dyn.rollout(state, head)
            miss = np.concatenate([states[ka, :d], states[kb, :d]]) - z
            size = float(np.linalg.norm(miss))
            if size <= SHOOT_TOLERANCE * threshold:
                return dyn.rollout(state, times)[0]
            if size > SHOOT_REACH * threshold:
                return None
            _, jac = dyn.rollout(state, head, True)
            both = np.concatenate([jac[ka, :d], jac[kb, :d]])
            state = state - np.linalg.lstsq(both, miss, rcond=None)[0]
    except Exception:  # a wild sample: just a bad hypothesis
        return None
    return None


def solve_two_points(dyn, z_a, z_b, dt, iterations: int = 30):
    """The state at z_a whose trajectory reaches z_b after dt: Gauss-Newton shooting on the
    velocity, from the closed-form free-flight solution (exact for the linear models)."""
    d = z_a.size
    gravity = dyn.gravity if isinstance(dyn, Gravitating) else np.zeros(d)
    v = (z_b - z_a) / dt - 0.5 * gravity * dt
    scale = max(1.0, float(np.linalg.norm(z_b - z_a)))
    for _ in range(iterations):
        state = np.concatenate([z_a, v])
        reached, jac = dyn.step_and_jacobian(state, dt)
        miss = reached[:d] - z_b
        if not np.all(np.isfinite(miss)):
            return None
        if np.linalg.norm(miss) <= 1e-10 * scale:
            return state
        jac_v = jac[:d, d:]
        try:
            v = v - np.linalg.solve(jac_v, miss)
        except np.linalg.LinAlgError:
            return None
    state = np.concatenate([z_a, v])
    miss = dyn.step(state, dt)[:d] - z_b
    return state if np.linalg.norm(miss) <= 1e-6 * scale else None

"""Noise levels: the observation sigma (m) and, for the adaptive local dynamics, the
white-noise acceleration intensity q (m^2 s^-3). They start from the data alone and are
re-estimated against each fit.

The start: divided differences of order three over four consecutive observations cancel
any locally quadratic motion (free flight under gravity, whatever the velocity), so what
remains is noise: each normalised difference has the observation sigma as its standard
deviation, and the median absolute value makes the estimate robust to the few windows that
straddle a bounce or an outlier. q starts where one step's displacement noise equals sigma,
as loose as the paper's rule. After each fit, Helmert's variance component estimation
scales each group (observations, dynamics; the dynamics of the steps on the floor apart from
flight's, see fgphys.estimate.contact_steps) by its weighted squared residuals over its
redundancy."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fgphys.estimate import graph as graphs
from fgphys.estimate import physical
from fgphys.estimate.contact_steps import (contact_band, contact_redundancy, contact_steps,
                                           has_floor, step_residuals, step_squares)

MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4)
VCE_TOLERANCE = 0.02  # relative change of a variance factor taken as settled
Q_FLOOR = 1e-6  # lowest dynamics intensity, relative to the initial (paper-like) one
# Where the seed is a physical trajectory the local model starts this much tighter than the
# paper-like rule, and variance components raise q from here where the data ask. Pixels:
# from one camera the loose start let the first pass slide the states along their rays
# (depth is seen only through the physics), which later passes did not undo: 4.7 m off a
# free flight seeded at 1.2 cm. Flight beside contact steps (fgphys.estimate.contact_steps):
# from the loose start the passes settled where the states follow the noise, a
# constant-velocity smoother's fixed point (real mocap throws: 10.5 mm in place of 6.6).
SEEDED_Q_START = 0.01
MIN_REDUNDANCY = 4.0  # below it a variance factor is noise: keep the level as it is


@dataclass(frozen=True)
class Noise:
    """The current noise levels: observation sigma (m) and, for the adaptive local
    dynamics, the white-noise acceleration intensity q (m^2 s^-3)."""

    sigma: float
    q: float | None = None
    q_floor: float = 0.0
    sigma_floor: float = 0.0
    # the steps on the floor's own intensity (fgphys.estimate.contact_steps); None: q's
    q_contact: float | None = None

    def settled(self, before: Noise) -> bool:
        close = lambda a, b: a is None or abs(np.log(a / b)) < VCE_TOLERANCE
        return close(self.sigma, before.sigma) and all(
            close(a, b) or a <= self.q_floor
            for a, b in ((self.q, before.q), (self.q_contact, before.q_contact)))

    def dynamics(self, dyn, settings) -> graphs.DynamicsNoise:
        return graphs.DynamicsNoise(dyn, self.sigma, self.q, settings.k1, settings.k2)

    def contact_dynamics(self, dyn, settings) -> graphs.DynamicsNoise | None:
        if self.q_contact is None:
            return None
        return graphs.DynamicsNoise(dyn, self.sigma, self.q_contact, settings.k1, settings.k2,
                                    contact=True)


def third_differences(t_s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The normalised third differences of time-sorted points at distinct times (each
    coordinate's), whose spread is the noise's."""
    values = []
    for i in range(len(t_s) - 3):
        t = t_s[i:i + 4]
        weights = np.array([1.0 / np.prod([t[j] - t[m] for m in range(4) if m != j])
                            for j in range(4)])
        weights /= np.linalg.norm(weights)
        values.append(weights @ z[i:i + 4])
    return np.asarray(values)


def third_difference_sigma(t_s: np.ndarray, z_world: np.ndarray) -> float | None:
    """Sigma per coordinate from time-sorted points at distinct times; None if under 4."""
    if len(t_s) < 4:
        return None
    return MAD_TO_SIGMA * float(np.median(np.abs(third_differences(t_s, z_world))))


def start_sigma(obs, rows, settings, threshold) -> tuple[float, float]:
    """The starting observation sigma (in the observations' units), and the floor it is
    never let below. Pixels are differenced camera by camera: each sees its own image."""
    if settings.obs_sigma is not None:
        return settings.obs_sigma, 0.0
    observed = obs.z[obs.observed]
    extent = float(np.max(np.ptp(observed, axis=0))) if len(observed) else 0.0
    floor = max(1e-7 * extent, 1e-12)  # noiseless data: weights finite, above round-off
    if obs.camera is None:
        estimate = third_difference_sigma(obs.t_s[rows], obs.p_world[rows])
    else:
        values = [third_differences(obs.t_s[mine], obs.uv_px[mine])
                  for c in np.unique(obs.camera[rows]) for mine in [rows[obs.camera[rows] == c]]
                  if len(mine) >= 4]
        values = np.concatenate([v.ravel() for v in values]) if values else np.empty(0)
        estimate = MAD_TO_SIGMA * float(np.median(np.abs(values))) if len(values) else None
    if estimate is None:
        estimate = threshold / 3.0
    return max(estimate, floor), floor


def initial_noise(problem, rows, threshold, states=None) -> Noise:
    """Sigma from third differences of the rows (RANSAC's inliers) or the scene; q such
    that one step's displacement noise equals sigma (in metres: a pixel is depth over
    focal length at `states`, the seed's), as loose as the paper's rule."""
    obs, model, settings = problem.obs, problem.model, problem.settings
    sigma, floor = start_sigma(obs, rows, settings, threshold)
    if model.parametrisation != "local" or settings.dynamics_noise != "adaptive":
        return Noise(sigma, sigma_floor=floor)
    if settings.process_noise is not None:
        return Noise(sigma, settings.process_noise ** 2, sigma_floor=floor)
    times = problem.times
    dt = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    sigma_m = sigma
    if obs.pixels and states is not None:
        sigma_m = sigma * problem.measure.metres_per_unit(
            states[problem.row_time[rows], :obs.dim], problem.which(rows))
    q0 = 3.0 * sigma_m ** 2 / dt ** 3 if model.dynamics.state_dim > obs.dim else sigma_m ** 2 / dt
    floor_q = Q_FLOOR * q0
    if obs.pixels:
        q0 *= SEEDED_Q_START
    if _seed_touches_floor(problem, states, sigma):
        # flight and contact apart (fgphys.estimate.contact_steps): the contact steps start
        # loose, the flight as tight as pixels do, for the same reason (a physical seed)
        return Noise(sigma, q0 * SEEDED_Q_START, q_floor=floor_q, sigma_floor=floor, q_contact=q0)
    return Noise(sigma, q0, q_floor=floor_q, sigma_floor=floor)


def _seed_touches_floor(problem, states, sigma: float) -> bool:
    """Whether the contact steps get an intensity of their own: asked for, a model with a
    floor, points (a pixel's sigma is not in metres: no band to the floor) and a seed with
    a step on the floor. A flight that never comes down (a real basketball throw with drag
    and a scale error) keeps one intensity and the loose start: from the tight one its
    first pass rejected most of the flight."""
    dyn, settings = problem.model.dynamics, problem.settings
    if (not settings.contact_noise or problem.obs.pixels or states is None
            or not has_floor(dyn) or np.shape(states)[1] < 2 * problem.dim):
        return False
    return bool(contact_steps(dyn, problem.times, np.asarray(states, dtype=float),
                              contact_band(sigma)).any())


def variance_components(problem, model, rows, noise: Noise, solve, cov: np.ndarray | None,
                        marginals=None) -> Noise:
    """Helmert's variance component estimation: each group's (observations, dynamics)
    weighted squared residuals over its redundancy, the redundancy from the marginal
    covariances. Scales sigma and q by their factors, for what the scene does not fix.
    `model` is the problem's at the solved parameters; `solve` its fgphys.estimate.solve.Solve;
    with `marginals` (GTSAM's, at the solve) the steps on the floor are a group of their own
    where both they and the flight have the redundancy to say."""
    obs, settings = problem.obs, problem.settings
    m = problem.measure.size
    n = model.dynamics.state_dim
    w = obs.score[rows]
    obs_sq = float(np.sum(w * np.sum(problem.residuals(solve.states, rows) ** 2,
                                     axis=1))) / noise.sigma ** 2
    # a local model's spin (the state past position and velocity) has a prior of its own
    # (fgphys.estimate.graph.extra_state_prior)
    extra = graphs.extra_state_dims(n, problem.dim) if model.parametrisation == "local" else 0
    redundancy_total = m * len(rows) - n + extra
    if redundancy_total < MIN_REDUNDANCY:
        return noise
    dynamics, contact_dynamics = (noise.dynamics(model.dynamics, settings),
                                  noise.contact_dynamics(model.dynamics, settings))
    residuals = step_residuals(model.dynamics, problem.times, solve.states)
    squares = step_squares(model.dynamics, problem.times, solve.states, dynamics,
                           contact_dynamics, solve.contact, solve.breaks, residuals=residuals)
    dyn_sq = float(np.sum(squares))
    if model.parametrisation == "global" or noise.q is None or cov is None:
        # One group: the dynamics weights (if any) move with sigma, as the paper's rule has it.
        factor = (obs_sq + dyn_sq) / redundancy_total
        sigma = noise.sigma if settings.obs_sigma else noise.sigma * np.sqrt(_clamp(factor))
        return replace(noise, sigma=max(sigma, noise.sigma_floor))
    obs_redundancy = m * len(rows) - float(np.sum(
        w * problem.measured_traces(solve.states, cov, rows))) / noise.sigma ** 2
    dyn_redundancy = redundancy_total - obs_redundancy
    contact = [k for k in solve.contact if k not in solve.breaks]
    coordinates = None
    if extra:
        # The spin's rows have a covariance of their own (SPIN_WALK), not q's: they are no
        # part of q's group (_spin_redundancy). The contact group's share of the first rows
        # can still come out negative on real throw 1; the flight's intensity is then
        # estimated alone (below).
        coordinates = 2 * problem.dim
        moving = step_squares(model.dynamics, problem.times, solve.states, dynamics,
                              contact_dynamics, solve.contact, solve.breaks, coordinates,
                              residuals)
        dyn_redundancy -= _spin_redundancy(problem, model.dynamics, solve, squares - moving,
                                           contact, contact_dynamics, marginals)
        squares = moving
        dyn_sq = float(np.sum(squares))
    sigma, q, q_contact = noise.sigma, noise.q, noise.q_contact
    if settings.obs_sigma is None and obs_redundancy >= MIN_REDUNDANCY:
        sigma = sigma * np.sqrt(_clamp(obs_sq / obs_redundancy))
    if settings.process_noise is None and dyn_redundancy >= MIN_REDUNDANCY:
        contact_r = (None if marginals is None or not contact else contact_redundancy(
            model.dynamics, problem.times, solve.states, contact_dynamics, contact, marginals,
            slice(None, coordinates)))
        # a negative contact share is round-off: the flight's is then all the dynamics'
        flight_r = None if contact_r is None else dyn_redundancy - max(contact_r, 0.0)
        if flight_r is not None and flight_r >= MIN_REDUNDANCY:
            contact_sq = float(np.sum(squares[contact]))
            q = max(q * _clamp((dyn_sq - contact_sq) / flight_r), noise.q_floor)
            # Where the contact steps cannot say (a landing of two or three steps) theirs is
            # kept. Scaled with the flight's (the two keeping their ratio), a real throw's
            # landing was held to the rigid bounce by q_contact 0.27: 34 mm off there.
            if contact_r >= MIN_REDUNDANCY:
                q_contact = max(q_contact * _clamp(contact_sq / contact_r), noise.q_floor)
        else:  # one group: the two intensities keep their ratio
            factor = _clamp(dyn_sq / dyn_redundancy)
            q = max(q * factor, noise.q_floor)
            q_contact = None if q_contact is None else max(q_contact * factor, noise.q_floor)
    return replace(noise, sigma=max(sigma, noise.sigma_floor), q=q, q_contact=q_contact)


def _spin_redundancy(problem, dyn, solve, spin_squares: np.ndarray, contact,
                     contact_dynamics, marginals) -> float:
    """The spin rows' share of the dynamics' redundancy: the steps' and the first state's
    prior's (fgphys.estimate.graph.extra_state_prior). In flight it is taken as their
    squares (what it is where their covariance is right): from the marginals it is lost to
    round-off, the spin being as loosely known as its prior where nothing observes it (real
    throw 1: a contact redundancy of -1,230 and q_contact 1e4 times too large). On the
    steps on the floor the spin's noise grows with q_contact
    (SpinningBall.extra_covariance), too loose for its squares to stand for its redundancy,
    and the prior's redundancy is what a bounce fixes of the spin: both from the marginals.
    Left in q's group, each overstated the flight's redundancy, and its q fell to its floor
    pass after pass (real throw 1, seed offset 1)."""
    on_floor = (None if marginals is None or not contact else contact_redundancy(
        dyn, problem.times, solve.states, contact_dynamics, contact, marginals,
        slice(2 * problem.dim, None)))
    prior = graphs.extra_state_prior_redundancy(
        solve.states[0], problem.dim, physical.DEFAULT_PRIOR_SIGMA["spin"], marginals)
    if on_floor is None:
        return float(np.sum(spin_squares)) + prior
    flight = np.setdiff1d(np.arange(len(spin_squares)), contact)
    return float(np.sum(spin_squares[flight])) + on_floor + prior


def _clamp(factor: float) -> float:
    return float(np.clip(factor, 1e-4, 1e4))

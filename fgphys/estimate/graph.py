"""Factor-graph assembly for the batch smoother, in small pieces that each return a
NonlinearFactorGraph: dynamics factors between consecutive states, observation factors on
states (local parametrisation) or on a shared rollout (global parametrisation)."""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors.capabilities import AffineSteps, DynamicsModel
from factors.dynamics_factor import (dynamics_factor, dynamics_noise, linear_dynamics_jacobian,
                                     white_acceleration_covariance, white_acceleration_noise,
                                     whitened_affine)
from factors.observation import observation_noise, point_factor
from factors.parameters import ParameterSpace, parametrised_dynamics_factor
from factors.rollout import Rollout, rollout_point_factor


_FIRST_STATE_KEY = gtsam.symbol("x", 0)


def state_key(k: int) -> int:
    # gtsam.symbol("x", k): the character in the top byte, the index below it; added here
    # rather than asked of GTSAM through pybind, once per key of every factor built
    return _FIRST_STATE_KEY + int(k)


def anchor_key(segment: int = 0) -> int:
    """A global model's anchor state: one per segment between unmodelled impulses."""
    return gtsam.symbol("a", segment)


ANCHOR_KEY = anchor_key(0)
THETA_KEY = gtsam.symbol("p", 0)  # the estimated physical parameters
BROKEN_VARIANCE = 1e6  # a broken step's dynamics covariance, relative to a sound one's
STEP_RESOLUTION_S = 1e-12  # step lengths are taken to the nearest picosecond
NOISE_CACHE = 64  # noise models kept per DynamicsNoise, by step length


def step_lengths(t_s: np.ndarray) -> list[float]:
    """The steps between consecutive times, to STEP_RESOLUTION_S. Times from a fixed rate
    differ in their last bits (k/30 s gives ten different steps over 300 frames), and each
    distinct length costs a noise model, a whitening and an affine map; a picosecond moves
    a ball by picometres. A step shorter than the resolution is kept as it is."""
    dts = np.diff(np.asarray(t_s, dtype=float))
    rounded = np.round(dts / STEP_RESOLUTION_S) * STEP_RESOLUTION_S
    return np.where(rounded > 0.0, rounded, dts).tolist()


def paper_weights(obs_sigma: float, dt: float, k1: float | None, k2: float | None):
    """The paper's rule: displacement weighted like an observation (1/sigma^2), velocity
    like a difference of two displacements over the step, K2 = K1 (1/(2 dt))^2."""
    k1 = 1.0 / obs_sigma ** 2 if k1 is None else k1
    k2 = k1 * (0.5 / dt) ** 2 if k2 is None else k2
    return k1, k2


@dataclass(frozen=True)
class DynamicsNoise:
    """The noise of the local dynamics factors over a step: white-noise acceleration of
    intensity q when q is set, else the paper's K1/K2 rule (from sigma, or k1/k2 given)."""

    model: DynamicsModel
    obs_sigma: float
    q: float | None = None
    k1: float | None = None
    k2: float | None = None
    contact: bool = False  # the steps on the floor's (fgphys.estimate.contact_steps)
    # per step length: a regular clock asks for the same few thousand times over
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def covariance(self, dt: float) -> np.ndarray:
        return self._cached(self._covariance, dt)

    def noise_model(self, dt: float) -> gtsam.noiseModel.Base:
        return self._cached(self._noise_model, dt)

    def _cached(self, make, dt: float):
        key = (make.__name__, dt)
        if key not in self._cache:
            if len(self._cache) >= NOISE_CACHE:  # jittered times: a new length every step
                self._cache.clear()
            self._cache[key] = make(dt)
        return self._cache[key]

    def broken_noise_model(self, dt: float) -> gtsam.noiseModel.Base:
        """A step with an unmodelled impulse inside: the covariance times BROKEN_VARIANCE,
        which leaves each side to its own observations while keeping the graph whole."""
        return self._cached(self._broken_noise_model, dt)

    def _broken_noise_model(self, dt: float) -> gtsam.noiseModel.Base:
        return gtsam.noiseModel.Gaussian.Covariance(BROKEN_VARIANCE * self._covariance(dt))

    def _covariance(self, dt: float) -> np.ndarray:
        if self.q is not None:
            return white_acceleration_covariance(self.model, dt, self.q, self.contact)
        k1, k2 = paper_weights(self.obs_sigma, dt, self.k1, self.k2)
        m = self.model
        return np.diag(np.r_[np.full(m.dim, 1.0 / k1), np.full(m.state_dim - m.dim, 1.0 / k2)])

    def _noise_model(self, dt: float) -> gtsam.noiseModel.Base:
        if self.q is not None:
            return white_acceleration_noise(self.model, dt, self.q, self.contact)
        return dynamics_noise(self.model, *paper_weights(self.obs_sigma, dt, self.k1, self.k2))


def affine_steps(model: DynamicsModel, t_s: np.ndarray, states: np.ndarray,
                 margin: float) -> list:
    """Per step, the model's affine map (A, b) where it has one for every state within
    `margin` metres of `states`, else None. Vectorised where the model can say at once
    which steps are free flight (`free_steps`); one map per distinct step length."""
    dts = step_lengths(t_s)
    if not isinstance(model, AffineSteps):
        return [None] * len(dts)
    states = np.asarray(states, dtype=float)
    free = free_steps(model, states[:-1], dts, margin)
    maps = {}
    out = []
    for k, dt in enumerate(dts):
        if not free[k]:
            out.append(None)
            continue
        if dt not in maps:
            maps[dt] = model.affine_at(states[k], dt, margin)
        out.append(maps[dt])
    return out


@dataclass(frozen=True)
class DynamicsFactors:
    """A local model's dynamics factors, in two parts: `nonlinear`, the model's own
    CustomFactors (or the parametrised ones); `linear`, the affine steps as GTSAM's
    whitened linear factors about zero states, for a solver that assembles them once
    (fgphys.estimate.chain_lm); `graph()` has both as one nonlinear graph."""

    nonlinear: gtsam.NonlinearFactorGraph
    linear: gtsam.GaussianFactorGraph
    count: int  # states
    state_dim: int

    def graph(self) -> gtsam.NonlinearFactorGraph:
        """Both parts, the linear steps as LinearContainerFactors."""
        graph = gtsam.NonlinearFactorGraph(self.nonlinear)
        graph.push_back(as_nonlinear(self.linear, self.state_dim, self.count))
        return graph


def as_nonlinear(linear: gtsam.GaussianFactorGraph, state_dim: int, count: int
                 ) -> gtsam.NonlinearFactorGraph:
    """Linear factors on the states about zero states (as the linear steps and Gaussian
    observations are built) as LinearContainerFactors: their error exact at any state,
    their linearisation free."""
    if linear.size() == 0:
        return gtsam.NonlinearFactorGraph()
    return gtsam.LinearContainerFactor.ConvertLinearGraph(linear, zero_values(state_dim, count))


def free_steps(model: DynamicsModel, states: np.ndarray, dts, margin: float) -> np.ndarray:
    """Per step from each of `states` over its `dts`, whether it is free flight (an affine
    map) for every state within `margin` metres: the model's own answer, and never for a
    model without affine steps (a simulator)."""
    if isinstance(model, AffineSteps):
        return model.free_steps(states, dts, margin)
    return np.zeros(len(dts), dtype=bool)


def dynamics_factors(model: DynamicsModel, t_s: np.ndarray, noise_for_step,
                     affine: list | None = None, parameters: ParameterSpace | None = None,
                     broken: tuple[int, ...] = (), broken_noise_for_dt=None) -> DynamicsFactors:
    """A factor per consecutive pair, its noise model `noise_for_step(k, dt)`: GTSAM's own
    linear factor where `affine` gives the step's map (see affine_steps), the model's
    CustomFactor elsewhere; with `parameters`,
    that CustomFactor also depends on theta (THETA_KEY). The `broken` steps (an unmodelled
    impulse inside) get `broken_noise_for_dt`: the same prediction, barely weighted."""
    nonlinear = gtsam.NonlinearFactorGraph()
    linear = gtsam.GaussianFactorGraph()
    blocks = {}
    for k, dt in enumerate(step_lengths(t_s)):
        step = None if affine is None else affine[k]
        if k in broken:
            step, noise = None, broken_noise_for_dt(dt)
        else:
            noise = noise_for_step(k, dt)
        if step is None and parameters is not None:
            nonlinear.add(parametrised_dynamics_factor(parameters, state_key(k), state_key(k + 1),
                                                       THETA_KEY, dt, noise))
            continue
        if step is None:
            nonlinear.add(dynamics_factor(model, state_key(k), state_key(k + 1), dt, noise))
            continue
        key = (dt, id(step))
        if key not in blocks:
            blocks[key] = whitened_affine(*step, noise)
        linear.push_back(linear_dynamics_jacobian(state_key(k), state_key(k + 1), blocks[key]))
    return DynamicsFactors(nonlinear, linear, len(t_s), model.state_dim)


def zero_values(state_dim: int, count: int) -> gtsam.Values:
    """Every state at zero: the linearisation point of the linear dynamics factors."""
    values = gtsam.Values()
    zero = np.zeros(state_dim)
    for k in range(count):
        values.insert(state_key(k), zero)
    return values


def _noise(dim, obs_sigma, score, kernel, kernel_scale, state_dim=None):
    return observation_noise(dim, obs_sigma, float(score), kernel, kernel_scale, state_dim)


def state_observation_factors(rows, row_time, z_world, score, state_dim, obs_sigma, kernel,
                              kernel_scale, measure=None, which=None) -> gtsam.NonlinearFactorGraph:
    """A factor per observation row on its time's state: a position (GTSAM's own prior),
    or, with a `measure` of pixels, a projection (`which`: each row's camera)."""
    graph = gtsam.NonlinearFactorGraph()
    pixels = measure is not None and not measure.linear
    dim = z_world.shape[1]
    noises = {}  # one noise model per distinct score (video scores repeat, points are all 1)
    for r in rows:
        w = float(score[r])
        if w not in noises:
            noises[w] = (measure.noise(obs_sigma, w, kernel, kernel_scale) if pixels
                         else _noise(dim, obs_sigma, w, kernel, kernel_scale, state_dim))
        key = state_key(int(row_time[r]))
        if pixels:
            graph.add(measure.state_factor(key, z_world[r], which[r], state_dim, noises[w]))
        else:
            graph.add(point_factor(key, z_world[r], state_dim, noises[w]))
    return graph


def linear_observation_factors(rows, row_time, z_world, score, state_dim, obs_sigma
                               ) -> gtsam.GaussianFactorGraph:
    """Gaussian observations of the states' positions (no robust kernel) as GTSAM's linear
    factors about zero states: the error of state_observation_factors with kernel "none",
    with a Jacobian that never changes (fgphys.estimate.chain_lm assembles it once)."""
    graph = gtsam.GaussianFactorGraph()
    dim = z_world.shape[1]
    unit = gtsam.noiseModel.Unit.Create(dim)
    select = np.zeros((dim, state_dim))
    select[:, :dim] = np.eye(dim)
    blocks = {}  # per distinct score
    for r in rows:
        w = float(score[r])
        if w not in blocks:
            blocks[w] = (np.sqrt(w) / obs_sigma * select, np.sqrt(w) / obs_sigma)
        A, scale = blocks[w]
        graph.push_back(gtsam.JacobianFactor(state_key(int(row_time[r])), A, scale * z_world[r], unit))
    return graph


def extra_state_dims(state_dim: int, dim: int) -> int:
    """How many of a state's coordinates come after position and velocity (a spin's 3)."""
    return max(state_dim - 2 * dim, 0)


def extra_state_prior(state_dim: int, dim: int, sigma: float) -> gtsam.GaussianFactorGraph:
    """A wide zero-mean prior on the first state's coordinates past position and velocity
    (the spinning ball's spin), as a linear factor about zero states; empty for a state
    without them. In free flight without lift nothing observes the spin: without this its
    chain is indeterminate, GTSAM gives no marginals, and the passes then keep the loose
    starting process noise (a caught real throw: 14.1 mm, against 6.5 without the spin)."""
    graph = gtsam.GaussianFactorGraph()
    extra = extra_state_dims(state_dim, dim)
    if not extra:
        return graph
    A = np.zeros((extra, state_dim))
    A[:, 2 * dim:] = np.eye(extra) / sigma
    graph.push_back(gtsam.JacobianFactor(state_key(0), A, np.zeros(extra),
                                         gtsam.noiseModel.Unit.Create(extra)))
    return graph


def extra_state_prior_redundancy(state_0: np.ndarray, dim: int, sigma: float,
                                 marginals=None) -> float:
    """The share of the redundancy of extra_state_prior's rows: their count less
    tr(P^-1 S), S the first state's marginal there (GTSAM's); their squares where it has
    none. Where a bounce fixes the spin the prior has redundancy the dynamics do not."""
    extra = extra_state_dims(len(state_0), dim)
    squares = float(np.sum(np.asarray(state_0[2 * dim:]) ** 2)) / sigma ** 2
    if not extra or marginals is None:
        return squares
    try:
        cov = marginals.marginalCovariance(state_key(0))
    except RuntimeError:
        return squares
    return extra - float(np.trace(cov[2 * dim:, 2 * dim:])) / sigma ** 2


def rollout_observation_factors(rollout: Rollout, rows, row_time, z_world, score, obs_sigma,
                                kernel, kernel_scale, segment: int = 0, first: int = 0,
                                measure=None, which=None) -> gtsam.NonlinearFactorGraph:
    """Observation factors on the shared rollout of a segment (anchored at time index
    `first`); on theta (THETA_KEY) too where the rollout has parameters. Positions, or with
    a `measure` of pixels, projections (`which`: each row's camera)."""
    graph = gtsam.NonlinearFactorGraph()
    dim = z_world.shape[1]
    theta_key = None if rollout.parameters is None else THETA_KEY
    pixels = measure is not None and not measure.linear
    for r in rows:
        k = int(row_time[r]) - first
        if pixels:
            noise = measure.noise(obs_sigma, score[r], kernel, kernel_scale)
            graph.add(measure.rollout_factor(rollout, anchor_key(segment), k, z_world[r],
                                             which[r], noise, theta_key))
        else:
            graph.add(rollout_point_factor(rollout, anchor_key(segment), k, z_world[r],
                                           _noise(dim, obs_sigma, score[r], kernel, kernel_scale),
                                           theta_key))
    return graph

"""The streaming API: a fixed-lag smoother fed one time at a time, for users' own code and
`fgphys stream`. Observations are buffered until a batch solve (RANSAC, Levenberg-Marquardt,
noise estimation) can seed the track; from then on each time adds one dynamics factor and,
when a candidate passes the gate on the predicted covariance, one robust observation
factor, and GTSAM's fixed-lag smoother (iSAM2 by default) marginalises what falls out of the
window. The seed is redone from a buffer of the last observations on a doubling schedule
until the buffer is full (so the noise estimates firm up), and whenever the track is lost.
Memory is bounded by the lag and that buffer, whatever the length of the stream."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import gtsam
import numpy as np

from fgphys.estimate import graph as graphs
from factors.capabilities import ForwardSimulator
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.gate import CHI_GATE
from fgphys.estimate.models import make_model
from fgphys.estimate.smoother import smooth
from fgphys.estimate.stream_factors import StreamFactors
from fgphys.estimate.stream_buffer import (SEED_WINDOW, ObservationBuffer, checked_candidates,
                                           on_one_trajectory)
from fgphys.estimate.stream_window import (check_above_floor, check_contacts, check_update,
                                           contact_chi2, frozen_contacts, new_smoother,
                                           solve_window, window_graph)
from fgphys.estimate.solve import AFFINE_MARGIN_SIGMAS
from fgphys.io.scene import Scene, load_scene

BACKENDS = ("isam2", "batch")
SEED_MIN_TIMES = 4  # observed times before the first seed
RESEED_MIN_TIMES = 8  # after a loss: enough for gravity to tell a throw from a distractor
LOST_AFTER = 3  # consecutive observed times rejected before the track counts as lost...
# ...if that many of them lie on one trajectory: a point predicted from two others (one step
# either side) errs by n3 - 2 n2 + n1, sqrt(6) sigma per axis, whose 3D 99% radius is
# sqrt(6) x 3.37 sigma
LOST_AGREE_SIGMAS = math.sqrt(6.0) * 3.37
# The stream's dynamics intensity, relative to the batch's paper-like start (3 sigma^2/dt^3),
# is kept within [floor, cap]: the floor so that it can still follow what its seed did not
# see (and iSAM2's factorisation stays well conditioned), the cap because a seed from a few
# observations cannot tell a loose dynamics from outliers, and the physics is the better bet.
STREAM_Q_FLOOR = 1e-4
STREAM_Q_CAP = 0.1
# A seed that failed is tried again once the buffer has this many more observed times,
# doubling with each failure in a row: a step that seeds costs a batch solve, and retrying
# at every step after a loss made the stream's tail (measured: 25 seeds, 8 in a row at
# 300-400 ms each, in 3,000 steps)
RESEED_BACKOFF = 1


@dataclass(frozen=True)
class StreamEstimate:
    t_s: float
    p_world: np.ndarray  # NaN before anything was observed
    v_world: np.ndarray  # NaN until the track is seeded
    covariance: np.ndarray | None  # state covariance, once seeded
    # None: nothing observed at t_s, or not yet seeded (nothing has tested the candidates)
    inlier: bool | None
    chosen: int | None  # index of the candidate used (or, before a seed, guessed) at t_s
    seeded: bool
    # standard deviations of p_world: the marginal's once seeded; before, the radius within
    # which the buffered observations agree with the guess (NaN with no guess)
    sd_world: np.ndarray | None = None


class FixedLagSmoother:
    """add(t, candidates) -> the current (causal) estimate at t; smoothed() -> the window."""

    def __init__(self, scene: Scene | str | Path, model: str, lag_s: float,
                 backend: str = "isam2"):
        if not isinstance(scene, Scene):
            scene = load_scene(scene)  # a path to the scene's TOML
        if scene.estimator.estimate:
            raise InputError("estimator.estimate: the fixed-lag smoother takes the parameters as "
                             "configured; estimate them with `fgphys smooth --params-out` and put "
                             "the values in the scene")
        choice = make_model(model, scene)
        if choice.parametrisation != "local":
            raise InputError(f"model '{model}': the fixed-lag smoother needs a locally "
                             "parametrised model (cd, cv, ballistic, bounce-local, bullet-local)")
        if not lag_s > 0 or not math.isfinite(lag_s):
            raise InputError(f"lag: {lag_s} must be a positive number of seconds")
        if backend not in BACKENDS:
            raise InputError(f"backend '{backend}' is not one of {', '.join(BACKENDS)}")
        if scene.estimator.held_model is not None:
            raise InputError("estimator.held_model: the batch smoother's (fgphys smooth); the "
                             "fixed-lag smoother does not cut a stream into segments")
        self.scene, self.model, self.lag_s, self.backend = scene, choice, float(lag_s), backend
        self.dyn = choice.dynamics
        # the pre-seed RANSAC runs pairs in both directions: a simulator (forwards only)
        # lends it its analytic surrogate
        self._judge = (self.dyn.surrogate if isinstance(self.dyn, ForwardSimulator)
                       and self.dyn.surrogate is not None else self.dyn)
        self.dim = scene.dim
        self.gate = scene.estimator.gate_sigmas or CHI_GATE[self.dim]
        self._contact_chi2 = contact_chi2(self.dyn.state_dim)
        self._buffer = ObservationBuffer(self.dim)  # the last SEED_WINDOW observed times
        self._smoother = None
        self._seed_min = SEED_MIN_TIMES  # observed times a seed needs (more after a loss)
        self._next_seed = SEED_MIN_TIMES  # observed times at which to refresh the seed
        self._failed_seeds = 0  # in a row: each doubles the wait before the next try
        self._observed = 0  # observed times so far (the buffer's count stops at its window)
        self._retry_at = 0  # the observed count at which to try a failed seed again
        # the seed's batch solve: the stream's model and parameters are as configured, so
        # it looks for no impulses and detects nothing (the stream itself handles a loss);
        # one dynamics intensity, the one the stream's steps all take
        self._seed_scene = replace(scene, estimator=replace(scene.estimator, detect=(),
                                                            detect_impulses=False,
                                                            contact_noise=False))
        self._rejected_run = 0
        self._rejected = []  # (t, chosen candidate) of the current run of rejections
        self._run_start_t = -math.inf
        self._key = -1
        self._t_last = -math.inf
        self._x_last = None
        self._factors = StreamFactors(self.dyn, scene.estimator)  # at sigma and q

    # the noise levels of the last seed: observation sigma (m), dynamics intensity
    sigma = property(lambda self: self._factors.sigma,
                     lambda self, value: setattr(self._factors, "sigma", value))
    q = property(lambda self: self._factors.q,
                 lambda self, value: setattr(self._factors, "q", value))

    # -- the API ---------------------------------------------------------------------
    def add(self, t_s: float, p_candidates=None, scores=None) -> StreamEstimate:
        t_s = float(t_s)
        if not t_s > self._t_last:
            raise InputError(f"time {t_s!r} does not come after {self._t_last!r}")
        z, w = checked_candidates(p_candidates, scores, self.dim)
        self._buffer.append(t_s, z, w)
        self._observed += bool(len(z))
        if self._smoother is None:
            estimate = self._seed(t_s) if self._observed >= self._retry_at else None
            self._t_last = t_s
            return estimate if estimate is not None else self._unseeded(t_s, z, w)
        if self._buffer.observed >= self._next_seed and self._next_seed <= SEED_WINDOW:
            estimate = self._seed(t_s, refresh=True)
            if estimate is not None:
                self._t_last = t_s
                return estimate
            self._next_seed *= 2  # the running smoother goes on; refresh later
        try:
            estimate = self._step(t_s, z, w)
        except RuntimeError:
            # GTSAM could not factor the window (or a step failed its check, the window
            # solved again too): start again from the buffer rather than let one bad step
            # end the stream
            self._smoother = None
            self._key += 1
            estimate = self._seed(t_s) or self._unseeded(t_s, z, w)
        self._t_last = t_s
        if self._rejected_run >= LOST_AFTER and self._rejections_agree():
            # Lost: what was rejected is the new evidence. Seed again, at the next time, from
            # the buffer without what came before the run of rejections.
            self._buffer.drop_before(self._run_start_t)
            self._smoother = None
            self._seed_min = RESEED_MIN_TIMES
        return estimate

    def smoothed(self):
        """(t_s, p_world, v_world) of the states inside the window, oldest first."""
        if self._smoother is None:
            return np.empty(0), np.empty((0, self.dim)), np.empty((0, self.dim))
        # converged by Levenberg-Marquardt from the smoother's estimate; the smoother itself
        # is untouched (iSAM2 takes one step per update, relinearising what moved enough)
        values = solve_window(window_graph(self._smoother), self._smoother.calculateEstimate(),
                              self.scene.estimator)
        stamps = self._smoother.timestamps()
        keys = sorted(stamps.keys(), key=lambda k: stamps[k])
        states = np.array([values.atVector(k) for k in keys])
        t = np.array([stamps[k] for k in keys])
        return t, states[:, :self.dim], self._velocity(t, states)

    # -- inside ----------------------------------------------------------------------
    def _velocity(self, t, states):
        if self.dyn.state_dim > self.dim:
            return states[:, self.dim:2 * self.dim]
        if len(t) < 2:
            return np.full((len(t), self.dim), np.nan)
        return np.gradient(states[:, :self.dim], t, axis=0)

    def _unseeded(self, t_s, z, w):
        """Before a seed: the buffer's guess (ObservationBuffer.guess), or no position with
        under three observed times. No candidate is called an inlier before a seed."""
        guess = self._buffer.guess(self._judge, t_s, z)
        nan = np.full(self.dim, np.nan)
        if guess is None:
            return StreamEstimate(t_s, nan, nan, None, None, None, False, nan)
        p, sd, chosen = guess
        return StreamEstimate(t_s, p, nan, None, None, chosen, False, sd)

    def _seed(self, t_s, refresh: bool = False):
        """Batch-solve the buffer and start a new fixed-lag smoother from its solution;
        None where it cannot (a refresh that cannot leaves the running smoother as it is)."""
        obs = self._buffer.observations()
        observed = int(np.unique(obs.t_s[obs.observed]).size)
        if observed < self._seed_min:
            return None
        try:
            # the noise floor on RANSAC's threshold for the first seed only: a re-seed's
            # buffer starts where the rejections began, often with a burst of outliers that
            # inflates the buffer's noise scale and would let RANSAC take them in
            settings = (self._buffer.seed_settings(self._seed_scene.estimator)
                        if self.sigma is None else self._seed_scene.estimator)
            result = smooth(obs, replace(self._seed_scene, estimator=settings), self.model.name)
        except (InputError, EstimationError):
            return None if refresh else self._seed_failed()
        previous = (self.sigma, self.q)
        self.sigma = result.obs_sigma
        self.q = result.process_noise
        if self.q is not None and self.scene.estimator.process_noise is None:
            dt = float(np.median(np.diff(result.t_s)))
            q0 = 3.0 * self.sigma ** 2 / dt ** 3 if self.dyn.state_dim > self.dim else self.sigma ** 2 / dt
            self.q = float(np.clip(self.q, STREAM_Q_FLOOR * q0, STREAM_Q_CAP * q0))
        states = (np.hstack([result.p_world, result.v_world]) if self.dyn.state_dim > self.dim
                  else result.p_world.copy())
        if result.w_world is not None and self.dyn.state_dim > 2 * self.dim:  # the spin too
            states = np.hstack([states, result.w_world])
        try:
            self._start(result.t_s, states, obs, result)
        except RuntimeError:  # GTSAM could not factor the seed: wait for more data
            self.sigma, self.q = previous
            return None if refresh else self._seed_failed()
        self._failed_seeds = self._retry_at = 0
        self._seed_min = SEED_MIN_TIMES
        self._next_seed = 2 * observed
        self._rejected_run = 0
        return self._estimate(t_s, result.inlier[-1], result.chosen_row[-1], obs)

    def _rejections_agree(self) -> bool:
        """Whether LOST_AFTER of the run's rejected candidates lie on one trajectory of the
        model (through a pair of them, the others within LOST_AGREE_SIGMAS of it): a ball
        gone elsewhere (an unmodelled hit, another ball) is lost; a run of scattered
        outliers is not, and the track goes on predicting through it."""
        return on_one_trajectory(self._judge, self._rejected, LOST_AGREE_SIGMAS * self.sigma,
                                 LOST_AFTER)

    def _seed_failed(self):
        """Wait RESEED_BACKOFF x 2^(failures in a row - 1) more observed times (at most
        RESEED_MIN_TIMES: the stream must not stay unseeded for long) before trying again."""
        self._failed_seeds += 1
        wait = min(RESEED_BACKOFF * 2 ** (self._failed_seeds - 1), RESEED_MIN_TIMES)
        self._retry_at = self._observed + wait
        return None

    def _start(self, times, states, obs, result):
        smoother = new_smoother(self.backend, self.lag_s, self.sigma)
        base = self._key + 1
        running = self._factors.begin()
        factors = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps = {}
        for i, (t, x) in enumerate(zip(times, states)):
            values.insert(graphs.state_key(base + i), x)
            stamps[graphs.state_key(base + i)] = float(t)
            if i:
                dt = float(t - times[i - 1])
                factors.add(self._factors.step(base + i - 1, base + i, dt,
                                               self._factors.affine(states[i - 1], dt),
                                               states[i - 1]))
        rows = result.chosen_row[result.inlier == 1.0]
        _, row_time = obs.times()
        for r in rows:
            factors.add(self._factors.observation(base + int(row_time[r]), obs.p_world[r],
                                                  obs.score[r]))
        try:
            smoother.update(factors, values, stamps)
        except RuntimeError:
            self._factors.resume(running)  # the running smoother's goes on
            raise
        self._smoother = smoother
        self._key = base + len(times) - 1
        self._x_last = states[-1]

    def _step(self, t_s, z, w):
        dt = t_s - self._t_last
        affine = self._factors.affine(self._x_last, dt)
        if affine is not None and AFFINE_MARGIN_SIGMAS >= 0.0:
            # free within a margin: the map is the model's own step from x_last
            x_pred, jac = affine[0] @ self._x_last + affine[1], affine[0]
        else:
            x_pred, jac = self.dyn.step_and_jacobian(self._x_last, dt)
        cov_prev = self._cov_last  # the marginal computed at the last time: nothing new since
        cov_pred = jac @ cov_prev @ jac.T + self._factors.dynamics_noise().covariance(dt)
        self._key += 1
        key = graphs.state_key(self._key)
        factors = gtsam.NonlinearFactorGraph()
        factors.add(self._factors.step(self._key - 1, self._key, dt, affine, self._x_last))
        inlier, chosen = None, None
        if len(z):
            d = self.dim
            innovation = z - x_pred[:d]
            m2 = np.empty(len(z))
            for wi in np.unique(w):  # one solve per distinct score (points all score 1)
                these = w == wi
                cov = cov_pred[:d, :d] + self.sigma ** 2 / wi * np.eye(d)
                m2[these] = np.sum(innovation[these] * np.linalg.solve(cov, innovation[these].T).T,
                                   axis=1)
            chosen = int(np.argmin(m2))
            inlier = bool(m2[chosen] < self.gate ** 2)
            if inlier:
                factors.add(self._factors.observation(self._key, z[chosen], w[chosen]))
            if not inlier and self._rejected_run == 0:
                self._run_start_t = t_s
                self._rejected = []
            if not inlier:
                self._rejected = (self._rejected + [(t_s, z[chosen])])[-RESEED_MIN_TIMES:]
            self._rejected_run = 0 if inlier else self._rejected_run + 1
        values = gtsam.Values()
        values.insert(key, x_pred)
        before = self._smoother.calculateEstimate()  # (about 1% of a step: 8 us)
        self._smoother.update(factors, values, {key: t_s})
        self._factors.restore_contacts(self._smoother)
        estimate = self._estimate(t_s, inlier, chosen, None)
        used = (z[chosen], w[chosen]) if inlier else None
        try:
            self._check(x_pred, cov_pred, used, before)
        except RuntimeError:
            graph, stamps = window_graph(self._smoother), self._smoother.timestamps()
            for solve in (False, True):  # the cheap way first
                self._resolve_window(graph, stamps, before, x_pred, solve)
                estimate = self._estimate(t_s, inlier, chosen, None)
                try:
                    self._check(x_pred, cov_pred, used, before)
                    break
                except RuntimeError:
                    if solve:
                        raise
        return estimate

    def _resolve_window(self, graph, stamps, before, x_pred, solve: bool):
        """An update that failed its check (a Gauss-Newton step on a contact can land on
        the other branch of its bounce) made again on a new smoother: the window's factors
        (`graph`, its marginal prior included) from the estimate before the step (the new
        state at its prediction), each contact step frozen (stream_window.frozen_contacts)
        there, or, with `solve`, at the window's Levenberg-Marquardt solution from there.
        A step's cost, or a solve the size of the window, where a new seed (a batch solve
        of the buffer, often failing the same way at its first step) costs ten times more."""
        initial = gtsam.Values()
        for k in stamps.keys():
            initial.insert(k, before.atVector(k) if before.exists(k) else x_pred)
        values = solve_window(graph, initial, self.scene.estimator) if solve else initial
        smoother = new_smoother(self.backend, self.lag_s, self.sigma)
        smoother.update(frozen_contacts(graph, values), values,
                        {k: stamps[k] for k in stamps.keys()})
        self._smoother = smoother
        self._factors.bounces = {}  # all frozen

    def _check(self, x_pred, cov_pred, used, before: gtsam.Values):
        check_update(self._x_last, x_pred, cov_pred, used, self.gate, self.sigma, self.dim)
        check_above_floor(self.dyn, self._x_last, self.gate * self.sigma)
        after = self._smoother.calculateEstimate()
        check_contacts(self._factors.older_bounces(before, after), after, before,
                       self._contact_chi2)

    def _marginal(self, key):
        if self.backend == "isam2":
            return self._smoother.marginalCovariance(key)
        return gtsam.Marginals(window_graph(self._smoother),
                               self._smoother.calculateEstimate()).marginalCovariance(key)


    def _estimate(self, t_s, inlier, chosen, obs):
        key = graphs.state_key(self._key)
        x = self._smoother.calculateEstimateVector(key)
        self._x_last = x
        cov = self._marginal(key)
        self._cov_last = cov
        if obs is not None:  # from a seed: the flags of the batch solve at its last time
            inlier = None if inlier != inlier else bool(inlier == 1.0)
            chosen = None if chosen < 0 else int(chosen - np.flatnonzero(obs.t_s == t_s)[0])
        v = x[self.dim:2 * self.dim] if self.dyn.state_dim > self.dim else self._cd_velocity(t_s)
        sd = np.sqrt(np.clip(np.diag(cov)[:self.dim], 0.0, None))
        return StreamEstimate(t_s, x[:self.dim].copy(), v, cov, inlier, chosen, True, sd)

    def _cd_velocity(self, t_s):
        if self._key < 1:
            return np.full(self.dim, np.nan)
        values = self._smoother.calculateEstimate()
        prev = graphs.state_key(self._key - 1)
        if not values.exists(prev):
            return np.full(self.dim, np.nan)
        dt = t_s - self._smoother.timestamps()[prev]
        return (values.atVector(graphs.state_key(self._key)) - values.atVector(prev)) / dt

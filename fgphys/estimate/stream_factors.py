"""The fixed-lag smoother's factors, made a step at a time: each dynamics step as GTSAM's
linear factor where it is free flight (iSAM2 then relinearises it without a Python call) or
as the model's own factor, put back where the estimate moves a linear step into contact;
each observation as a robust prior on its state. It keeps the window's record of which
steps are linear and which contact steps bounce fast enough to be checked after an update
(stream_window.check_contacts), and small bounded caches (stream_window.cached) of the
steps' maps and noises: with jittered times every step has its own length."""

from __future__ import annotations

import gtsam
import numpy as np

from factors.capabilities import DynamicsModel, FloorContact
from factors.dynamics_factor import dynamics_factor, linear_dynamics_factor, whitened_affine
from factors.observation import observation_noise, point_factor
from fgphys.estimate import graph as graphs
from fgphys.estimate.solve import AFFINE_MARGIN_SIGMAS
from fgphys.estimate.stream_window import cached
from fgphys.io.settings import EstimatorSettings


class StreamFactors:
    """Factors at the stream's current noise levels (`sigma`, m; `q`, the dynamics
    intensity), set by the smoother after each seed."""

    def __init__(self, dyn: DynamicsModel, settings: EstimatorSettings):
        self.dyn, self.settings = dyn, settings
        self.dim = dyn.dim
        self.sigma = self.q = None
        self._noise = None  # the DynamicsNoise at (sigma, q), remade when they change
        self._maps = {}  # dt -> free flight's map (A, b)
        self._blocks = {}  # (sigma, q, dt) -> that map whitened by the dynamics noise
        self._obs_noise = {}  # (sigma, score) -> the observation noise
        self.linear_steps = {}  # j -> (i, dt): window steps that are GTSAM's linear factors
        # j -> the model's factor over the step into state j, where it bounces fast enough
        # for the other branch to matter (see model_step)
        self.bounces = {}

    def begin(self):
        """A new window: the running one's records, for `resume` if it does not start."""
        running = self.linear_steps, self.bounces
        self.linear_steps, self.bounces = {}, {}
        return running

    def resume(self, running) -> None:
        self.linear_steps, self.bounces = running

    def older_bounces(self, before: gtsam.Values, after: gtsam.Values) -> list:
        """The noted bounces of an update's window (`after`: its estimate) that were in it
        before (`before`): the newest step is check_update's. Those marginalised by the
        update are forgotten."""
        self.bounces = {j: f for j, f in self.bounces.items() if after.exists(f.keys()[0])}
        return [f for f in self.bounces.values() if before.exists(f.keys()[1])]

    def dynamics_noise(self) -> graphs.DynamicsNoise:
        # (its own cache per step length is bounded: graph.NOISE_CACHE)
        if self._noise is None or (self._noise.obs_sigma, self._noise.q) != (self.sigma, self.q):
            self._noise = graphs.DynamicsNoise(self.dyn, self.sigma, self.q, self.settings.k1,
                                               self.settings.k2)
        return self._noise

    def affine(self, x, dt):
        """Free flight's map (A, b) over dt where every state within AFFINE_MARGIN_SIGMAS of
        x flies free over it (as in the batch solve), else None."""
        margin = AFFINE_MARGIN_SIGMAS * self.sigma
        if not graphs.free_steps(self.dyn, np.asarray(x, dtype=float)[None], [dt], margin)[0]:
            return None
        # free flight's map depends on the step's length alone
        return cached(self._maps, dt, lambda: self.dyn.affine_at(x, dt, margin))

    def step(self, i, j, dt, affine, x_i):
        """The factor over the step from state i (estimated at x_i) to j: GTSAM's linear
        factor where the step is free flight (`affine`, from `affine`), the model's
        elsewhere (model_step)."""
        if affine is None:
            return self.model_step(i, j, dt, x_i)
        key_i, key_j = graphs.state_key(i), graphs.state_key(j)
        noise = self.dynamics_noise().noise_model(dt)
        blocks = cached(self._blocks, (self.sigma, self.q, dt),
                        lambda: whitened_affine(*affine, noise))
        origin = gtsam.Values()
        zero = np.zeros(self.dyn.state_dim)
        origin.insert(key_i, zero)
        origin.insert(key_j, zero)
        self.linear_steps[j] = (i, dt)
        return linear_dynamics_factor(key_i, key_j, blocks, origin)

    def model_step(self, i, j, dt, x_i):
        """The model's own factor over the step from state i to j, noted in `bounces` if
        x_i moves along the floor's normal by the noise or more in the step: there the
        contact's two branches (the ball bounced before the later time or not yet) differ
        by more than the noise, and an update that crosses from one to the other is one to
        catch (stream_window.check_contacts). A ball coming to rest, slower, flips between
        resting and hopping at every step (measured: 74 failed checks in 40 s)."""
        factor = dynamics_factor(self.dyn, graphs.state_key(i), graphs.state_key(j), dt,
                                 self.dynamics_noise().noise_model(dt))
        if isinstance(self.dyn, FloorContact):
            speed = abs(float(np.asarray(x_i)[self.dim:2 * self.dim] @ self.dyn.up))
            if speed * dt >= self.sigma:
                self.bounces[j] = factor
        return factor

    def restore_contacts(self, smoother) -> None:
        """The linear steps of `smoother`'s window whose estimate no longer flies free get
        the model's factor back (a bounce the prediction did not see coming)."""
        stamps = smoother.timestamps()
        live = [(i, j, dt) for j, (i, dt) in self.linear_steps.items()
                if graphs.state_key(i) in stamps]
        self.linear_steps = {j: (i, dt) for i, j, dt in live}
        if not live:
            return
        states = np.array([smoother.calculateEstimateVector(graphs.state_key(i))
                           for i, _, _ in live])
        free = graphs.free_steps(self.dyn, states, [dt for _, _, dt in live], 0.0)
        if free.all():
            return
        pairs = {(graphs.state_key(i), graphs.state_key(j))
                 for (i, j, _), ok in zip(live, free) if not ok}
        window = smoother.getFactors()
        slots = [k for k in range(window.size())
                 if window.at(k) is not None and tuple(window.at(k).keys()) in pairs]
        factors = gtsam.NonlinearFactorGraph()
        for (i, j, dt), ok, x_i in zip(live, free, states):
            if not ok:
                factors.add(self.model_step(i, j, dt, x_i))
                del self.linear_steps[j]
        smoother.update(factors, gtsam.Values(), {}, slots)

    def observation(self, k, z, w):
        w = float(w)
        settings = self.settings
        noise = cached(self._obs_noise, (self.sigma, w), lambda: observation_noise(
            self.dim, self.sigma, w, settings.kernel, settings.kernel_scale, self.dyn.state_dim))
        return point_factor(graphs.state_key(k), z, self.dyn.state_dim, noise)

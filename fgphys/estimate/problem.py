"""What a batch solve works on and where it starts. A `Problem` is fixed for a solve: the
observations with their distinct times, the model and the estimator's settings (which a
probe may shorten). A `Start` is what a solve begins from, and what it ends at so that
another can begin there: the states, the observation rows in the graph, the noise levels,
the physical parameters, the dynamics breaks and the RANSAC seed behind them."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from fgphys.estimate.measurement import Pixels, Points
from fgphys.io.observations import Observations
from fgphys.io.settings import EstimatorSettings

if TYPE_CHECKING:  # types only: the modules that make them import this one
    from fgphys.estimate.models import ModelChoice
    from fgphys.estimate.noise import Noise
    from fgphys.estimate.ransac import RansacResult


@dataclass(frozen=True)
class Problem:
    obs: Observations
    model: ModelChoice
    settings: EstimatorSettings
    times: np.ndarray  # the distinct times
    row_time: np.ndarray  # each observation row's index into `times`
    measure: Points | Pixels  # what an observation measures of a state

    @classmethod
    def of(cls, obs: Observations, model: ModelChoice, settings: EstimatorSettings,
           measure: Points | Pixels | None = None) -> Problem:
        times, row_time = obs.times()
        return cls(obs, model, settings, times, row_time, measure or Points(obs.dim))

    def on(self, obs: Observations) -> Problem:
        """The same model, settings and cameras on other observations (a window, a segment)."""
        return Problem.of(obs, self.model, self.settings, self.measure)

    def with_model(self, model: ModelChoice) -> Problem:
        return replace(self, model=model)

    @property
    def dim(self) -> int:
        return self.obs.dim

    @property
    def min_sample(self) -> int:
        """Observations that fix a trajectory: RANSAC's minimal sample."""
        return self.measure.min_sample(self.model)

    def which(self, rows) -> np.ndarray | None:
        """The camera of each of `rows` (None for points)."""
        return None if self.obs.camera is None else self.obs.camera[rows]

    def measured_traces(self, states: np.ndarray, cov: np.ndarray, rows) -> np.ndarray:
        """Per row, the trace of the estimate's covariance as the row measures it: of the
        position block for points, through the projection's Jacobian for pixels."""
        d, k = self.dim, self.row_time[rows]
        if isinstance(self.measure, Points):
            return np.trace(cov[k, :d, :d], axis1=1, axis2=2)
        J = self.measure.jacobians(states[k, :d], self.which(rows))
        return np.einsum("kij,kjl,kil->k", J, cov[k, :d, :d], J)

    def residuals(self, states: np.ndarray, rows) -> np.ndarray:
        """The observations `rows` less what the states at their times predict, in the
        measurement's units."""
        p_world = states[self.row_time[rows], :self.dim]
        return self.measure.predict(p_world, self.which(rows)) - self.obs.z[rows]


@dataclass(frozen=True)
class Start:
    states: np.ndarray  # (T, state_dim) at every distinct time
    rows: np.ndarray  # the observation rows the graph holds
    noise: Noise
    theta: np.ndarray | None = None  # the physical parameters, where some are estimated
    breaks: tuple[int, ...] = ()  # steps with an unmodelled impulse inside
    seed: RansacResult | None = None

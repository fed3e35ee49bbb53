"""What the batch smoother returns: a frozen `SmootherResult`, the estimate at every
distinct input time with what made it (noise levels, costs, RANSAC's seed, covariances,
the estimated physical parameters, the dynamics breaks, and for poses the orientation)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fgphys.estimate.physical import ParameterEstimate
from fgphys.estimate.ransac import RansacResult

if TYPE_CHECKING:  # recording builds on this module
    from fgphys.estimate.recording import SegmentEstimate


@dataclass(frozen=True)
class SmootherResult:
    model: str
    t_s: np.ndarray  # (T,) distinct input times
    p_world: np.ndarray  # (T, dim)
    v_world: np.ndarray  # (T, dim)
    inlier: np.ndarray  # (T,) 1.0 used, 0.0 rejected, NaN nothing observed
    chosen_row: np.ndarray  # (T,) the observation row used at each time, -1 for none
    obs_sigma: float  # the observation sigma used (m)
    process_noise: float | None = None  # white-noise acceleration intensity q (m^2 s^-3)
    # the same on the steps on the floor (fgphys.estimate.contact_steps); None: q's
    process_noise_contact: float | None = None
    # the lowest q the variance components let it reach: at it, the dynamics are rigid
    process_noise_floor: float | None = None
    costs: tuple[float, ...] = ()  # graph error per LM iteration, last pass
    passes: int = 0
    rollouts: int | None = None  # global models: rollouts over the whole solve
    # global models: whole-trajectory runs per linearisation (last solve), see Rollout
    simulations_per_linearization: float | None = None
    ransac: RansacResult | None = None
    # (T, state_dim, state_dim) when asked for; None if GTSAM found the linearised system
    # too poorly conditioned to invert
    covariance: np.ndarray | None = None
    # the physical parameters `[estimator] estimate` asked for, with their marginal sigmas
    parameters: tuple[ParameterEstimate, ...] = ()
    # unmodelled impulses found: (t before, t after) of each step they fall in
    breaks: tuple[tuple[float, float], ...] = ()
    # when orientation was observed (fgphys.estimate.pose): (T, 4) quaternions w,x,y,z body
    # to world, (T, 3) spin in the world frame (rad/s), the orientation residuals' sigma
    q_world: np.ndarray | None = None
    w_world: np.ndarray | None = None
    rot_sigma: float | None = None
    # what the run should tell its user beyond the numbers (e.g. "no floor: free flight")
    notes: tuple[str, ...] = ()
    # from pixels: the estimate reprojected into each camera, (name, (T, 2) pixels)
    uv_px: tuple[tuple[str | None, np.ndarray], ...] = ()
    # with `[estimator] held_model`: the recording's flight, floor and held segments, each
    # a fgphys.estimate.recording.SegmentEstimate; empty otherwise
    segments: tuple[SegmentEstimate, ...] = ()
    # -log p(observations) under the final solve's noise levels, the states integrated out
    # (fgphys.estimate.evidence), in its observations' units; None where not solved as one
    neg_log_evidence: float | None = None

    @property
    def sd_world(self) -> np.ndarray:
        """(T, dim) the positions' marginal standard deviations, in the positions' unit; NaN
        where there are no covariances (not asked for, `none`, or GTSAM could not invert)."""
        dim = self.p_world.shape[1]
        if self.covariance is None:
            return np.full((len(self.t_s), dim), np.nan)
        variances = np.diagonal(self.covariance, axis1=1, axis2=2)[:, :dim]
        # a fallback's padded rows are NaN already; a tiny negative from round-off is 0
        return np.sqrt(np.clip(variances, 0.0, None))

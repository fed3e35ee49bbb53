"""A rolling shutter: a phone's (or any CMOS) camera reads its rows one after another, the
bottom row `readout_s` after the top one, so a frame shows a fast ball where it was when its
rows were read, not where it was at the frame's time. Vertical motion is stretched or
squeezed (a falling ball is read later the lower it is), which no dynamics model has: on
`thrown-green-ball.mp4` the image acceleration grows by half from the rise to the fall.

Here a frame's time `t = frame / fps` is when its middle row is read; a row v px down is
read `readout_s * (v / height - 1/2)` later. The candidates are moved to the frame's time
along the estimate's own motion (its state's velocity and gravity over the row's delay,
projected) and smoothed again (twice: the motion comes from the estimate before); the
estimate's pixels are put back where each frame shows the ball. An unknown readout
(`[camera] readout_s = "estimate"`) is the one that maximises the smoothing's profile
likelihood over 0 to one frame's time."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from fgphys.estimate.physical import ParameterEstimate
from fgphys.video.reading import Detections

CORRECTIONS = 2  # smoothings after the first; the second moves candidates by < 0.01 px
SEEN_ITERATIONS = 8  # where a frame shows a moving point: each cuts the error by
# |v| readout / height (under 0.1 for a ball crossing the frame in a third of a second)
SEARCH_TOLERANCE_S = 2e-4  # the search's bracket, far under a readout's uncertainty
# of one frame's time: the chord the profile's curvature (so the sd) is taken over. The
# profile is sharper at its minimum than its spread says (the noise levels are estimated
# at every point of it): the synthetic throw's readout errors, over seeds 20-39 of
# tests/fgphys/video/test_rolling_shutter.py, were 1.29 of their sd RMS with a chord of
# 0.2, 0.93 with 0.3, 0.66 with 0.45 (over seeds 7-16, 1.07 with 0.3)
CURVATURE_STEP = 0.3


@dataclass(frozen=True)
class Readout:
    """A rolling shutter's readout time and, where estimated, its sd (from the profile
    likelihood's curvature; NaN where the profile is flat or the readout is given)."""

    s: float
    sd_s: float = float("nan")
    estimated: bool = False

    def note(self) -> str:
        if not self.estimated:
            return f"camera.readout_s = {self.s:.4g} s: the rows moved to the frame's time"
        return ("camera.readout_s estimated (the smoothing's most likely, readout_s above): a "
                "rolling shutter, the rows moved to the frame's time")

    def parameter(self) -> ParameterEstimate:
        return ParameterEstimate("readout_s", (self.s,), (self.sd_s,), "s")


def row_delay_s(v_px: np.ndarray, readout_s: float, height_px: int) -> np.ndarray:
    """When a row is read, after the frame's (middle row's) time."""
    return readout_s * (np.asarray(v_px, dtype=float) / height_px - 0.5)


@dataclass(frozen=True)
class Motion:
    """A track's state at each frame's time and its camera: where it is a little before or
    after, in pixels (the state moved by its velocity and gravity, then projected: exact for
    free flight, a bounce's own velocity after it, the projection's perspective kept)."""

    p_world: np.ndarray  # (frames, dim)
    v_world: np.ndarray
    gravity: np.ndarray  # (dim,) m/s^2
    to_px: Callable[[np.ndarray], np.ndarray]  # world (n, dim) to pixels (n, 2)

    @classmethod
    def of(cls, result, gravity) -> "Motion":
        """A TrackResult's: its planar camera's map, or its pinhole camera's projection."""
        to_px = result.camera.to_px if result.pinhole is None else result.pinhole.project
        return cls(result.estimate.p_world, result.estimate.v_world,
                   np.asarray(gravity, dtype=float), to_px)

    def px(self, k: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
        dt = np.asarray(dt_s, dtype=float)[:, None]
        return self.to_px(self.p_world[k] + self.v_world[k] * dt + 0.5 * self.gravity * dt * dt)


def seen_px(motion: Motion, readout_s: float, height_px: int) -> np.ndarray:
    """Where each frame shows the track: at the row it has reached when that row is read."""
    k = np.arange(len(motion.p_world))
    seen = motion.px(k, np.zeros(len(k)))
    for _ in range(SEEN_ITERATIONS):
        seen = motion.px(k, row_delay_s(seen[:, 1], readout_s, height_px))
    return seen


def at_frame_time(detections: Detections, motion: Motion, readout_s: float) -> Detections:
    """The candidates moved to their frame's time by the track's motion there (each by its
    own row's delay: a frame's candidates are read at different times)."""
    moved = detections.uv_px.copy()
    found = np.flatnonzero(np.isfinite(moved[:, 0]))
    k = detections.frame[found]
    dt = row_delay_s(moved[found, 1], readout_s, detections.frame_size[1])
    moved[found] -= motion.px(k, dt) - motion.px(k, np.zeros(len(k)))
    return replace(detections, uv_px=moved)


def corrected(run: Callable[[Detections], object], detections: Detections, first,
              readout_s: float, gravity):
    """`run` (detections to a TrackResult) on the candidates moved to their frames' times,
    starting from `first` (the run on them as they are); the result's pixels where each
    frame shows the ball, its detections the ones given."""
    result = first
    for _ in range(CORRECTIONS):
        result = run(at_frame_time(detections, Motion.of(result, gravity), readout_s))
    seen = seen_px(Motion.of(result, gravity), readout_s, detections.frame_size[1])
    return replace(result, detections=detections, uv_px=seen)


def negative_log_likelihood(result) -> float:
    """The smoothing's profile negative log-likelihood at its noise levels: the graph's
    final cost plus half the log-determinants of its noise covariances: sigma^2 per
    observed coordinate of each inlier, and for a local model a step's white-noise
    acceleration, whose (position, velocity) covariance on each axis is q times a fixed
    matrix (the contact steps' own intensity, where there is one, taken as q). A planar
    camera's in pixels, so that an estimated scale does not move them."""
    estimate, camera = result.estimate, result.camera
    px = 1.0 if camera is None else camera.px_per_m
    axes = estimate.p_world.shape[1]
    observed = 2 if result.pinhole is not None else axes  # a pixel, or a planar position
    inliers = int(np.count_nonzero(estimate.inlier == 1.0))
    value = estimate.costs[-1] + inliers * observed * np.log(estimate.obs_sigma * px)
    if estimate.process_noise:
        value += (len(estimate.t_s) - 1) * axes * np.log(estimate.process_noise * px * px)
    return float(value)


def estimate_readout(run: Callable[[Detections], object], detections: Detections, first,
                     frame_s: float, gravity):
    """The readout between 0 and one frame's time that makes the smoothing most likely
    (bounded golden-section search), its sd from the profile's curvature there; and the
    result at it."""
    results, costs = {}, {}

    def cost(readout_s: float) -> float:
        if readout_s not in costs:
            results[readout_s] = corrected(run, detections, first, readout_s, gravity)
            costs[readout_s] = negative_log_likelihood(results[readout_s])
        return costs[readout_s]

    found = minimize_scalar(cost, bounds=(0.0, frame_s), method="bounded",
                            options={"xatol": SEARCH_TOLERANCE_S})
    best = float(found.x)
    h = CURVATURE_STEP * frame_s
    curvature = (cost(best + h) - 2.0 * cost(best) + cost(best - h)) / (h * h)
    sd = 1.0 / np.sqrt(curvature) if curvature > 0 else float("nan")
    return Readout(best, float(sd), estimated=True), results[best]

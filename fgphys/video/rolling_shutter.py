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
(`[camera] readout_s = "estimate"`) is the one, from 0 to one frame's time, under which the
candidates are most likely (the smoothing's evidence, its states integrated out)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from fgphys.errors import EstimationError
from fgphys.estimate.gate import CHI_GATE
from fgphys.estimate.physical import ParameterEstimate
from fgphys.video.reading import Detections

CORRECTIONS = 2  # smoothings after the first; the second moves candidates by < 0.01 px
SEEN_ITERATIONS = 8  # where a frame shows a moving point: each cuts the error by
# |v| readout / height (under 0.1 for a ball crossing the frame in a third of a second)
SEARCH_TOLERANCE_S = 2e-4  # the search's bracket, far under a readout's uncertainty
# The readouts first tried, evenly from 0 to one frame's time, the ends included: a wrong
# readout bends the track until observations leave the gate, so the evidence has dips away
# from its minimum (a synthetic throw with a global shutter: a search from inside found 24
# ms, where 0 was 33 nats more likely). The search then refines about the best of them.
GRID_POINTS = 5
# of one frame's time: the spacing of the five points the evidence's curvature (so the
# sd) is fitted over. On the synthetic throw of tests/fgphys/video/test_rolling_shutter.py
# the readout's errors were 0.71 of their sd RMS over seeds 20-39 (20 ms), 1.10 over seeds
# 7-16, 0.77 over 20-29 at 10 ms; with twice the spacing 0.49 (before the rejected
# candidates were counted): the evidence flattens away from its minimum, where q grows to
# take up a wrong readout.
CURVATURE_STEP = 0.025


@dataclass(frozen=True)
class Readout:
    """A rolling shutter's readout time and, where estimated, its sd (from the evidence's
    curvature; NaN where it is flat or not convex there, or the readout is given)."""

    s: float
    sd_s: float = float("nan")
    estimated: bool = False

    def note(self) -> str:
        if not self.estimated:
            return f"camera.readout_s = {self.s:.4g} s: the rows moved to the frame's time"
        if self.s == 0.0:
            flat = "" if np.isfinite(self.sd_s) else " (no sd: the evidence still falls below 0)"
            return ("camera.readout_s estimated at 0, the least it can be: the candidates are "
                    f"most likely as a global shutter's{flat}")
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


def negative_log_likelihood(result, gate_sigmas: float) -> float:
    """How unlikely the frames' chosen candidates are under the smoothing: the evidence of
    its inliers (fgphys.estimate.evidence: the states integrated out, so that a process
    noise left a little unsettled moves it little), and each rejected candidate as unlikely
    as one on the gate (so that a candidate crossing the gate as the readout changes moves
    it little, where a clutter density would reward the readouts that keep more of them: the
    hand reaching the real throw's ball at frame 36 was kept at 16.8 ms). In pixels: a
    planar camera's metres scaled by its px_per_m, so that an estimated scale does not move
    it."""
    estimate, camera = result.estimate, result.camera
    if estimate.neg_log_evidence is None:
        raise EstimationError("camera.readout_s: the smoothing's evidence could not be "
                              "computed (an indeterminate system); give the readout")
    observed = 2  # a pixel, or a planar camera's position
    seen = int(np.count_nonzero(np.isfinite(estimate.inlier)))
    rejected = int(np.count_nonzero(estimate.inlier == 0.0))
    on_gate = 0.5 * gate_sigmas ** 2 + 0.5 * observed * np.log(2.0 * np.pi
                                                               * estimate.obs_sigma ** 2)
    value = estimate.neg_log_evidence + rejected * on_gate
    if result.pinhole is None:  # planar positions, in metres
        value += seen * observed * np.log(camera.px_per_m)
    return float(value)


def estimate_readout(run: Callable[[Detections], object], detections: Detections, first,
                     frame_s: float, gravity, gate_sigmas: float = CHI_GATE[2]):
    """The readout between 0 and one frame's time under which the candidates are most likely
    (the best of a grid, refined by a bounded search about it), its sd from the evidence's
    curvature there; and the result at it."""
    results, costs = {}, {}

    def cost(readout_s: float) -> float:
        if readout_s not in costs:
            results[readout_s] = corrected(run, detections, first, readout_s, gravity)
            costs[readout_s] = negative_log_likelihood(results[readout_s], gate_sigmas)
        return costs[readout_s]

    grid = np.linspace(0.0, frame_s, GRID_POINTS)
    start = int(np.argmin([cost(float(s)) for s in grid]))
    low, high = grid[max(start - 1, 0)], grid[min(start + 1, GRID_POINTS - 1)]
    found = minimize_scalar(cost, bounds=(float(low), float(high)), method="bounded",
                            options={"xatol": SEARCH_TOLERANCE_S})
    best = min((float(found.x), float(grid[start])), key=cost)
    # a parabola through five points: one of three can sit on a noise level's jitter
    offsets = CURVATURE_STEP * frame_s * np.arange(-2.0, 3.0)
    curvature = 2.0 * np.polyfit(offsets, [cost(best + h) for h in offsets], 2)[0]
    sd = 1.0 / np.sqrt(curvature) if curvature > 0 else float("nan")
    return Readout(best, float(sd), estimated=True), results[best]

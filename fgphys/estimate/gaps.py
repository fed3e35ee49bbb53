"""Gaps in one object's track bridged by free flight: where a ball goes unseen for longer
than a few steps (near its apex, out of the cameras' view) and the detections on both sides
of the gap are one free flight, the estimate inside the gap is that flight's, whatever
model smoothed the rest (a smoother that does not know gravity draws a straight line
across). The flight is found by growing a parabola (a constant acceleration near gravity's,
fitted by least squares) outwards from the gap, one detection at a time on whichever side
still fits, while its residuals stay at the noise's level; it is then smoothed by the global
free-flight model (bounce-global without a floor) with the acceleration's size and direction
estimated, and its states replace the gap's."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fgphys.errors import EstimationError, InputError
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene

BRIDGE_MODEL = "bounce-global"
MIN_GAP_STEPS = 4.0  # a gap: more than this many median steps between detections
MIN_SIDE = (5, 3)  # the fewest detections of the flight before and after the gap
MAX_SPAN_S = 0.8  # the longest flight grown
RMS_OF_NOISE = 1.3  # the flight's residual RMS may be at most this many noise levels
GRAVITY_SHARE = 0.15  # its acceleration within this share of gravity's


def bridged(obs: Observations, result: SmootherResult, scene: Scene) -> SmootherResult:
    """`result` (one object's, at obs's distinct times) with each gap a free flight explains
    replaced by that flight; `obs` has one row per time, NaN where unseen."""
    seen = np.flatnonzero(obs.observed)
    if len(seen) < sum(MIN_SIDE) or not np.any(np.asarray(scene.gravity) != 0.0):
        return result
    t_seen, p_seen = obs.t_s[seen], obs.p_world[seen]
    step = float(np.median(np.diff(t_seen)))
    sigma = result.obs_sigma
    if not np.isfinite(sigma) or sigma <= 0.0:  # model none: no noise level to fit to
        return result
    g = np.asarray(scene.gravity, dtype=float)
    p_world, v_world = result.p_world.copy(), result.v_world.copy()
    covariance = None if result.covariance is None else result.covariance.copy()
    notes = list(result.notes)
    for i in np.flatnonzero(np.diff(t_seen) > MIN_GAP_STEPS * step):
        span = _flight_around(t_seen, p_seen, i, g, sigma)
        if span is None:
            continue
        lo, hi = span
        inside = (obs.t_s > t_seen[i]) & (obs.t_s < t_seen[i + 1])
        flight = _smoothed_flight(obs, seen[lo], seen[hi - 1], scene, covariance is not None)
        if flight is None:
            continue
        at = np.searchsorted(flight.t_s, obs.t_s[inside])
        p_world[inside], v_world[inside] = flight.p_world[at], flight.v_world[at]
        if covariance is not None:  # the flight's uncertainty, where GTSAM gave one
            size = covariance.shape[1]
            covariance[inside] = np.nan if flight.covariance is None else \
                flight.covariance[at, :size, :size]
        notes.append(f"unseen t {t_seen[i]:.4g}-{t_seen[i + 1]:.4g} s: bridged by the free "
                     f"flight of {hi - lo} detections around it")
    return replace(result, p_world=p_world, v_world=v_world, covariance=covariance,
                   notes=tuple(notes))


def _flight_around(t_s, p_world, i: int, g, sigma: float) -> tuple[int, int] | None:
    """[lo, hi) of the detections around the gap after index i that one parabola fits, or
    None where too few on either side do."""
    lo, hi = i - MIN_SIDE[0] + 1, i + MIN_SIDE[1] + 1
    if lo < 0 or hi > len(t_s) or not _fits(t_s, p_world, lo, hi, g, sigma):
        return None
    while True:
        grown = False
        for a, b in ((lo - 1, hi), (lo, hi + 1)):
            if a >= 0 and b <= len(t_s) and t_s[b - 1] - t_s[a] <= MAX_SPAN_S \
                    and _fits(t_s, p_world, a, b, g, sigma):
                lo, hi, grown = a, b, True
        if not grown:
            return lo, hi


def _fits(t_s, p_world, lo: int, hi: int, g, sigma: float) -> bool:
    """Whether a constant acceleration near gravity's fits the detections [lo, hi) at the
    noise's level."""
    tau = t_s[lo:hi] - t_s[lo]
    design = np.column_stack([np.ones_like(tau), tau, 0.5 * tau ** 2])
    coefficients, *_ = np.linalg.lstsq(design, p_world[lo:hi], rcond=None)
    residual = p_world[lo:hi] - design @ coefficients
    rms = float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))
    near_g = np.linalg.norm(coefficients[2] - g) <= GRAVITY_SHARE * np.linalg.norm(g)
    return bool(near_g and rms <= RMS_OF_NOISE * sigma * np.sqrt(p_world.shape[1]))


def _smoothed_flight(obs: Observations, first: int, last: int, scene: Scene,
                     covariances: bool) -> SmootherResult | None:
    """The rows first..last (every time between, seen or not) smoothed as one free flight
    with its acceleration estimated; None where the solve fails or rejects detections."""
    piece = obs.subset(np.arange(first, last + 1))
    settings = replace(scene.estimator, estimate=("gravity_magnitude", "gravity_direction"),
                       held_model=None, detect=(), detect_impulses=False)
    flight_scene = replace(scene, floor_height=None, estimator=settings)
    try:
        result = smooth(piece, flight_scene, BRIDGE_MODEL, covariances)
    except (InputError, EstimationError):
        return None
    if np.any(result.inlier[piece.observed] != 1.0):  # one row per time: rows are times
        return None
    return result

"""A whole recording with a hand in it (thrown, caught, carried, picked up from the floor):
cut into flight, floor and held segments (fgphys.estimate.segmentation), each flight and
floor segment smoothed on its own with the physics model, each held one with the
model-free fallback the scene names (`[estimator] held_model`), and the pieces joined into
one estimate that says which segments it found. Each piece is a small problem of its own,
so the cost grows with the recording's length, not faster."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fgphys.errors import EstimationError, InputError
from fgphys.estimate.models import make_model
from fgphys.estimate.noise import third_difference_sigma
from fgphys.estimate.physical import CONTACT_ONLY, ParameterEstimate
from fgphys.estimate.positions import best_observation, smooth_positions
from fgphys.estimate.processes import map_in_processes
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.segmentation import (FLOOR_BAND_RADII, WINDOW_TIMES, Floor, Segment,
                                          find_segments, gross_outliers)
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene


# below any real sensor's noise: exact (synthetic) positions would otherwise make every
# round-off a wild point and every window's test infinitely strict
SIGMA_FLOOR_M = 1e-6


@dataclass(frozen=True)
class SegmentEstimate:
    kind: str  # flight, floor or held (fgphys.estimate.segmentation.KINDS)
    t_start_s: float  # its first and last time
    t_end_s: float
    model: str  # the model that smoothed it
    times: int  # distinct times in it
    inliers: int  # observed times used
    observed: int  # observed times
    obs_sigma: float  # the noise its solve estimated (m; NaN for model none)
    # a flight's first contact with the floor: its first time after its apex whose estimate
    # is within the floor's band, else the next segment's first time where that starts on
    # the floor
    landing_s: float | None = None
    parameters: tuple[ParameterEstimate, ...] = ()
    failed: str | None = None  # why its model failed on it (then the fallback smoothed it)

    def describe(self) -> str:
        what = f"{self.kind} t {self.t_start_s:.4g}-{self.t_end_s:.4g} s"
        how = (f"{self.times} times, {self.inliers} of {self.observed} observed inliers, "
               f"{self.model}")
        extra = "" if self.landing_s is None else f", lands at t = {self.landing_s:.4g} s"
        extra += "".join(f", {p.name} {', '.join(f'{v:.3g}' for v in p.value)}"
                         for p in self.parameters)
        if self.failed:
            extra += f" (failed: {self.failed})"
        return f"segment {what}: {how}{extra}"


def smooth_recording(obs: Observations, scene: Scene, model_name: str,
                     covariances: bool = False, jobs: int = 1) -> SmootherResult:
    """The trajectory behind a recording with held phases: `model_name` (a physical model)
    on its flight and floor segments, `scene.estimator.held_model` on the rest. The
    segments are independent problems: with `jobs` > 1 they are solved on that many
    spawned processes (fgphys.estimate.processes), to the same bits as on one (a script
    that asks for it needs the usual `if __name__ == "__main__":` guard)."""
    if obs.pixels:
        raise InputError("estimator.held_model: cutting a recording into segments takes "
                         "positions, not pixels")
    model = make_model(model_name, scene)  # the scene's errors before any work
    if not model.spec.physical:
        raise InputError(f"estimator.held_model: model '{model_name}' has no physics to "
                         "tell a flight from a hand; give ballistic, a bounce or a bullet model")
    if not np.any(np.asarray(scene.gravity) != 0.0):
        raise InputError("estimator.held_model: without gravity nothing tells a flight "
                         "from a hand")
    times, row_time = obs.times()
    first_seen = best_observation(obs, "none")
    p_seen = np.full((len(times), obs.dim), np.nan)
    have = first_seen.chosen_row >= 0
    p_seen[have] = obs.p_world[first_seen.chosen_row[have]]
    sigma = max(scene.estimator.obs_sigma or third_difference_sigma(times[have], p_seen[have])
                or 0.0, SIGMA_FLOOR_M)
    floor = _floor(scene, model, sigma)
    segments = find_segments(times, p_seen, np.asarray(scene.gravity), floor, sigma)
    seen = np.flatnonzero(have)
    wild = first_seen.chosen_row[seen[gross_outliers(times[seen], p_seen[seen], sigma)]]
    spans = _spans(segments)
    touches = [floor is not None and bool(floor.near(p_seen[a:b + 1]).any()) for a, b in spans]
    rows = [np.flatnonzero((row_time >= a) & (row_time <= b)) for a, b in spans]
    tasks = [_Piece(obs.subset(r), np.isin(r, wild), seg.kind, scene, model_name, covariances,
                    touch) for seg, r, touch in zip(segments, rows, touches)]
    solved = map_in_processes(_solved_piece, tasks, jobs, cost=_piece_cost)
    pieces = [_core((result, r, failed), times, seg)
              for (result, failed), r, seg in zip(solved, rows, segments)]
    return _joined(model_name, times, segments, pieces, p_seen, floor)


def _floor(scene: Scene, model, sigma: float) -> Floor | None:
    if not model.spec.floor or scene.floor_height is None or not scene.radius:
        return None
    g = np.asarray(scene.gravity, dtype=float)
    up = -g / np.linalg.norm(g)
    return Floor(up, scene.floor_height + scene.radius,
                 max(FLOOR_BAND_RADII * scene.radius, 3.0 * sigma))


def _spans(segments) -> list[tuple[int, int]]:
    """The times each segment is solved over: a flight or floor segment reaches
    WINDOW_TIMES back into a flight or floor segment before it, so that it sees the ball
    arrive (its first times are a bounce); never into a held one. Not forwards: a flight
    solved into the floor after it must fit the bounce with the scene's guesses (a real
    throw's last flight time went from 2 to 60 mm off)."""
    spans = []
    for k, seg in enumerate(segments):
        first = seg.first
        if seg.kind != "held" and k > 0 and segments[k - 1].kind != "held":
            first = max(segments[k - 1].first, first - WINDOW_TIMES)
        spans.append((first, seg.last))
    return spans


def _core(piece, times, seg: Segment):
    """A piece solved over a wider span cut back to its segment's own times."""
    result, rows, failed = piece
    keep = (result.t_s >= times[seg.first]) & (result.t_s <= times[seg.last])
    if keep.all():
        return piece
    cov = None if result.covariance is None else result.covariance[keep]
    return replace(result, t_s=result.t_s[keep], p_world=result.p_world[keep],
                   v_world=result.v_world[keep], inlier=result.inlier[keep],
                   chosen_row=result.chosen_row[keep], covariance=cov), rows, failed


@dataclass(frozen=True)
class _Piece:
    """One segment's problem, all a worker process needs of it."""

    obs: Observations  # the observations over the segment's span
    left_out: np.ndarray  # which of them the segmentation found wild
    kind: str
    scene: Scene
    model_name: str
    covariances: bool
    touches_floor: bool


def _piece_cost(piece: _Piece) -> float:
    """About what a piece costs to solve: a physics segment's by its length (held ones are
    a model-free smoother's, cheap)."""
    return 0.0 if piece.kind == "held" else float(len(piece.obs.t_s))


def _solved_piece(piece: _Piece) -> tuple[SmootherResult, str | None]:
    """(the estimate over the piece's span, why its model failed): the physics on a flight
    or floor segment, else the fallback; the fallback, else the observations as they are
    (model none)."""
    scene, kind = piece.scene, piece.kind
    # In the hand, no gate: its pushes are the held model's large residuals against a
    # process noise fitted mostly to the ball at rest, and gated out they left cv
    # extrapolating through a fast swing (168 mm off at the end of one). The robust kernel
    # stays, and the wild points the segmentation found (`left_out`) are left out, of
    # every segment (an outlier at a segment's first time was kept by its solve,
    # 1.8 m off). A physics segment the physics failed on is a free motion still: there the
    # fallback keeps the scene's gate too.
    plain = replace(scene.estimator, estimate=(), detect=(), contact_noise=False,
                    held_model=None)
    held = replace(scene, estimator=replace(plain, gate_sigmas=1e9))
    settings = replace(scene.estimator, held_model=None)
    if kind == "floor":  # no hand in it, by construction: no impulses to look for
        settings = replace(settings, detect_impulses=False)
    elif not piece.touches_floor:
        # a flight that never comes near the floor says nothing of it (a floor height
        # estimated from a flight's arrival alone came out at -0.9 m)
        settings = replace(settings, estimate=tuple(p for p in settings.estimate
                                                    if p not in CONTACT_ONLY))
    clean = _without(piece.obs, piece.left_out)
    if kind == "held":
        tries = [(held, scene.estimator.held_model)]
    else:
        tries = [(replace(scene, estimator=settings), piece.model_name),
                 (replace(scene, estimator=plain), scene.estimator.held_model)]
    failed = None
    for here, name in tries:
        try:
            result = smooth_positions(clean, here, name, piece.covariances)
            return _rejected(result, clean, piece.left_out), failed
        except (EstimationError, InputError) as error:
            failed = f"{name}: {error}" if failed is None else f"{failed}; {name}: {error}"
    return _rejected(best_observation(clean, "none"), clean, piece.left_out), failed


def _without(obs: Observations, rows: np.ndarray) -> Observations:
    """The observations with `rows` (a mask) made unobserved: their times kept."""
    if not rows.any():
        return obs
    p_world = obs.p_world.copy()
    p_world[rows] = np.nan
    return replace(obs, p_world=p_world)


def _rejected(result: SmootherResult, obs: Observations, left_out) -> SmootherResult:
    """Times whose only observation `_without` left out are rejected (0), not unobserved."""
    if not left_out.any():
        return result
    _, row_time = obs.times()
    inlier = result.inlier.copy()
    out = np.unique(row_time[left_out])
    inlier[out[np.isnan(inlier[out])]] = 0.0
    return replace(result, inlier=inlier)


def _joined(model_name: str, times, segments, pieces, p_seen, floor) -> SmootherResult:
    """The pieces as one estimate, in time order, with a note per segment."""
    described = []
    for k, (seg, (result, rows, failed)) in enumerate(zip(segments, pieces)):
        nxt = segments[k + 1] if k + 1 < len(segments) else None
        landing = _landing(result, floor, nxt, times, p_seen) if seg.kind == "flight" else None
        observed = result.inlier == result.inlier
        described.append(SegmentEstimate(
            seg.kind, float(times[seg.first]), float(times[seg.last]), result.model,
            seg.last - seg.first + 1, int((result.inlier == 1.0).sum()), int(observed.sum()),
            float(result.obs_sigma), landing, result.parameters, failed))
    results = [piece[0] for piece in pieces]
    chosen = np.concatenate([np.where(r.chosen_row >= 0, rows[np.maximum(r.chosen_row, 0)], -1)
                             for r, rows, _ in pieces])
    covariance = None
    if any(r.covariance is not None for r in results):  # NaN where a segment has none
        size = max(r.covariance.shape[1] for r in results if r.covariance is not None)
        covariance = np.concatenate([_padded(r.covariance, size, len(r.t_s)) for r in results])
    sigmas = [s.obs_sigma for s in described if s.kind != "held" and not s.failed]
    notes = tuple(s.describe() for s in described)
    notes += tuple(f"segment t {s.t_start_s:.4g} s: {note}"
                   for s, r in zip(described, results) for note in r.notes)
    return SmootherResult(
        model=model_name, t_s=times,
        p_world=np.concatenate([r.p_world for r in results]),
        v_world=np.concatenate([r.v_world for r in results]),
        inlier=np.concatenate([r.inlier for r in results]), chosen_row=chosen,
        obs_sigma=float(np.median(sigmas)) if sigmas else float("nan"),
        covariance=covariance, breaks=tuple(b for r in results for b in r.breaks),
        notes=notes, segments=tuple(described))


def _landing(result: SmootherResult, floor: Floor | None, nxt: Segment | None, times,
             p_seen) -> float | None:
    """A flight's first contact (SegmentEstimate.landing_s), or None."""
    if floor is None:
        return None
    above = floor.above(result.p_world)
    apex = int(np.argmax(above))  # a release may start near the floor: after the apex
    near = np.flatnonzero(above[apex:] <= floor.band_m)
    if len(near):
        return float(result.t_s[apex + near[0]])
    if nxt is None:
        return None
    after = p_seen[nxt.first:nxt.last + 1]
    seen = np.flatnonzero(~np.isnan(after[:, 0]))
    if len(seen) and floor.near(after[seen[0]]):
        return float(times[nxt.first + seen[0]])
    return None


def _padded(cov: np.ndarray | None, size: int, count: int) -> np.ndarray:
    """A fallback's position-only covariances padded to the physics' state size, NaN; all
    NaN for a segment without any (the observations as they are)."""
    if cov is not None and cov.shape[1] == size:
        return cov
    out = np.full((count, size, size), np.nan)
    if cov is not None:
        out[:, :cov.shape[1], :cov.shape[2]] = cov
    return out

"""Unmodelled impulses: a racket hit, a kick or a bounce off something the scene does not
know. One trajectory of the model cannot pass through both sides of such a break, so
RANSAC's best hypothesis covers one side and rejects the other as outliers. Sequential
RANSAC finds the breaks: where a long enough run of observed times lies outside the span
of the best hypothesis's inliers, and a second RANSAC on that run alone finds a trajectory
with most of it as inliers, the run is another segment of the motion. The break between two
segments sits where the observations in between are best split between the two
hypotheses. The smoother then solves each side with its own dynamics (local models: the
dynamics factor across the break made weak; global models: an anchor per segment)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from fgphys.errors import InputError
from fgphys.estimate.problem import Problem
from fgphys.estimate.ransac import RansacResult, ransac
from fgphys.io.observations import Observations, cheapest_per_time

MIN_SEGMENT_TIMES = 6  # observed times a side needs before it can be a segment of its own
MIN_SEGMENT_SHARE = 0.6  # of them, the share its own trajectory must explain
MERGE_SHARE = 0.9  # of two segments' inliers, the share one trajectory explains if no break
MAX_SEGMENTS = 8
OVERLAP_TIMES = 4  # how far a side's RANSAC reaches into the segment next to it


@dataclass(frozen=True)
class Segmented:
    result: RansacResult  # states and inliers of every segment, joined
    breaks: tuple[int, ...]  # k: the dynamics break inside the step from time k to k + 1


@dataclass(frozen=True)
class _Piece:
    lo: int  # first and last time index of its inliers
    hi: int
    first: int  # first and last time index it was solved over (its inliers' span and more)
    last: int
    result: RansacResult  # on its own observations
    rows: np.ndarray  # those observations' rows in the whole input
    times: np.ndarray  # its own distinct times (result.states' rows)

    def state_at(self, t: float) -> np.ndarray:
        k = min(int(np.searchsorted(self.times, t)), len(self.times) - 1)
        return self.result.states[k]


def segmented_ransac(problem: Problem,
                     refit: Callable[[Observations, RansacResult], np.ndarray] | None = None
                     ) -> Segmented:
    """RANSAC, then RANSAC again on every long run of observed times outside the best
    hypothesis's inlier span (recursively), as described above. Where there is more than
    one segment, `refit(observations, result) -> states` refits each hypothesis to its
    inliers first: the split between two segments needs trajectories better than RANSAC's
    two-point ones, whose error near the break is a good part of the inlier threshold."""
    obs, times, row_time = problem.obs, problem.times, problem.row_time
    pieces = sorted(_pieces(problem, np.arange(len(times)), MAX_SEGMENTS, refit),
                    key=lambda piece: piece.lo)
    if len(pieces) > 1 and refit is not None:
        pieces = [_refitted(obs, p, refit) for p in pieces]
    bounds = _bounds(problem, pieces)
    states = np.empty((len(times), pieces[0].result.states.shape[1]))
    inliers = np.zeros(len(obs.t_s), dtype=bool)
    for piece, start, stop in zip(pieces, bounds, bounds[1:]):
        states[start:stop] = [piece.state_at(t) for t in times[start:stop]]
        picked = piece.rows[piece.result.inlier_rows]
        inliers[picked[(row_time[picked] >= start) & (row_time[picked] < stop)]] = True
    first = pieces[0].result
    joined = RansacResult(states, inliers, first.sample_rows, first.threshold,
                          int(sum(p.result.min_inliers for p in pieces)),
                          int(sum(p.result.iterations for p in pieces)))
    return Segmented(joined, tuple(b - 1 for b in bounds[1:-1]))


def _bounds(problem: Problem, pieces) -> list[int]:
    """Each segment's first time index, and the number of times."""
    return [0] + [_split(problem, a, b) for a, b in zip(pieces, pieces[1:])] \
        + [len(problem.times)]


def _refitted(obs, piece: _Piece, refit) -> _Piece:
    """The piece's RANSAC trajectory refitted to its inliers."""
    states = refit(_observations(obs, piece.rows), piece.result)
    return replace(piece, result=replace(piece.result, states=states))


def _pieces(problem: Problem, time_index, budget, refit=None) -> list[_Piece]:
    """The segments among the times `time_index` (sorted, contiguous): at most `budget`."""
    obs, row_time = problem.obs, problem.row_time
    rows = np.flatnonzero(np.isin(row_time, time_index))
    sub = _observations(obs, rows)
    result = ransac(problem.on(sub))
    sub_times, sub_row_time = sub.times()
    inlier_times = time_index[np.unique(sub_row_time[result.inlier_rows])]
    pieces = [_Piece(int(inlier_times.min()), int(inlier_times.max()), int(time_index[0]),
                     int(time_index[-1]), result, rows, sub_times)]
    # each side reaches OVERLAP_TIMES into this segment: near a break both trajectories pass
    # within the threshold, and the split is chosen where both are known
    lo, hi = pieces[0].lo, pieces[0].hi
    for side, run in ((time_index[time_index < lo + OVERLAP_TIMES], time_index < lo),
                      (time_index[time_index > hi - OVERLAP_TIMES], time_index > hi)):
        observed = len(np.unique(row_time[np.isin(row_time, time_index[run]) & obs.observed]))
        if len(pieces) >= budget or observed < MIN_SEGMENT_TIMES:
            continue
        try:
            more = _pieces(problem, side, budget - len(pieces), refit)
        except InputError:
            continue  # no trajectory explains that run: outliers, not a segment
        explained = sum(int(p.result.inlier_rows.sum()) for p in more)
        if explained < max(MIN_SEGMENT_SHARE * observed, MIN_SEGMENT_TIMES):
            continue
        merged = None if refit is None else _one_trajectory(problem, pieces[0], more, refit)
        if merged is not None:
            pieces[0] = merged
            continue
        pieces += more
    return pieces


def _one_trajectory(problem: Problem, main: _Piece, more: list[_Piece], refit) -> _Piece | None:
    """`main` grown over the side segments `more`, if one trajectory, refitted to the
    inliers of all of them, passes within the threshold of MERGE_SHARE of them: then the side
    was RANSAC's two-point hypothesis falling short (an unmodelled drag, say), not a break.
    The grown piece has that trajectory, and as inliers the observations it passes within
    the threshold of; else None."""
    obs = problem.obs
    sub = _observations(obs, main.rows)
    here = problem.on(sub)
    inliers = main.result.inlier_rows.copy()
    for piece in more:
        inliers |= np.isin(main.rows, piece.rows[piece.result.inlier_rows])
    states = refit(sub, replace(main.result, inlier_rows=inliers))
    _, sub_row_time = sub.times()
    miss = np.linalg.norm(here.residuals(states, np.flatnonzero(inliers)), axis=1)
    # Within RANSAC's threshold, not the noise: tried with the chi-square gate of the
    # third-difference sigma, a refit from a wrong restitution that stayed in another basin
    # made breaks at bounces; the price is that a trajectory with many free parameters can
    # pass a weak hit within the threshold (docs/estimator.md, "Unmodelled impulses")
    if float(np.mean(miss < main.result.threshold)) < MERGE_SHARE:
        return None
    distance = np.linalg.norm(here.residuals(states, np.arange(len(sub.t_s))), axis=1)
    near = np.zeros(len(distance), dtype=bool)
    near[cheapest_per_time(distance, sub_row_time)] = True  # one row a time
    near &= distance < main.result.threshold
    spanned = main.rows[near]
    _, row_time = obs.times()
    return replace(main, lo=int(row_time[spanned].min()), hi=int(row_time[spanned].max()),
                   result=replace(main.result, states=states, inlier_rows=near))


def _observations(obs: Observations, rows: np.ndarray) -> Observations:
    return obs.subset(rows)


def _split(problem: Problem, before: _Piece, after: _Piece) -> int:
    """The first time index of the later segment: of the splits of the times between the
    two segments' inliers, the one that costs least, each observation scored (MSAC)
    against the hypothesis of the side it falls on."""
    lo, hi = max(before.lo + 1, after.first), min(after.hi, before.last + 1)
    obs, row_time, times, d = problem.obs, problem.row_time, problem.times, problem.dim

    def cost(k, piece):
        at_k = np.flatnonzero((row_time == k) & obs.observed)
        if not len(at_k):
            return 0.0
        p_world = np.tile(piece.state_at(times[k])[:d], (len(at_k), 1))
        sq = np.sum((problem.measure.predict(p_world, problem.which(at_k)) - obs.z[at_k]) ** 2,
                    axis=1)
        return float(np.min(np.minimum(sq / piece.result.threshold ** 2, 1.0)))

    totals = np.array([sum(cost(k, before) for k in range(lo, split))
                       + sum(cost(k, after) for k in range(split, hi)) for split in range(lo, hi + 1)])
    # splits that cost the same (times with no observation, or outliers, between the two)
    # are equally likely: the middle one halves the worst time given to the wrong side
    best = np.flatnonzero(totals <= totals.min() + 1e-12)
    return lo + int(best[len(best) // 2])

"""Tracklets chained into objects with one identity each, across the gaps the frame-to-frame
step cannot bridge (a ball unseen near its apex, or in a hand): each tracklet's end is
extrapolated with gravity (fgphys.associate.tracklets.predict) from its last
join_fit_points points (its flight) and from its last two (a catch) to the first time of
every tracklet that starts after it (or up to max_overlap_points before its end: the points
past that start are dropped, as clutter it took while coasting; and at any of the later
tracklet's first max_overlap_points + 1 points, the ones before dropped as clutter), within
max_gap_s; ends and starts are paired one to one by the Hungarian method on the smaller miss, within
join_gate_m plus what the largest unmodelled acceleration adds over the gap. The number of
objects, where given, keeps the chains with the most detections; `auto` keeps those with at
least min_detections."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from fgphys.associate.tracklets import AssociationSettings, Tracklet, predict

NOT_JOINED = 1e6


def chains(tracklets: list[Tracklet], p_world: np.ndarray, gravity: np.ndarray,
           settings: AssociationSettings = AssociationSettings()) -> list[list[int]]:
    """Each object's observation rows, in time order; objects in order of first time."""
    g = np.asarray(gravity, dtype=float)
    n = len(tracklets)
    miss = np.full((n, n), np.inf)
    cut = {}  # (i, j): the points of i kept and of j skipped, if joined
    for i, end in enumerate(tracklets):
        for j, later in enumerate(tracklets):
            if i != j:
                joined = _join(end, later, p_world, g, settings)
                if joined is not None:
                    miss[i, j], cut[i, j] = joined[0], joined[1:]
    successor = {}
    if n:
        pairs = linear_sum_assignment(np.where(np.isfinite(miss), miss, NOT_JOINED))
        successor = {int(i): int(j) for i, j in zip(*pairs) if np.isfinite(miss[i, j])}
    out = []
    for i in sorted(set(range(n)) - set(successor.values()), key=lambda i: tracklets[i].times[0]):
        rows, skip = [], 0
        while i in successor:
            j = successor[i]
            keep, next_skip = cut[i, j]
            rows += tracklets[i].rows[skip:keep]
            i, skip = j, next_skip
        rows += tracklets[i].rows[skip:]
        out.append(rows)
    return out


def _join(end: Tracklet, later: Tracklet, p_world, g, settings: AssociationSettings):
    """(miss, points of `end` kept, points of `later` skipped) of the best way to continue
    `end` with `later`, or None. A tracklet that ran on a few points past the other's start
    (clutter taken while coasting) joins from its last point before that start; one whose
    first points are clutter (a clutter point that took the ball's detection when its own
    tracklet missed it, as at a catch) is joined at its first point that fits."""
    for skip in range(min(settings.max_overlap_points + 1, len(later.rows) - 1)):
        start_t, start_p = later.times[skip], p_world[later.rows[skip]]
        keep = int(np.searchsorted(end.times, start_t))
        if len(end.times) - keep > settings.max_overlap_points or keep < settings.min_points:
            continue
        t_end, rows = np.asarray(end.times[:keep]), end.rows[:keep]
        gap = start_t - t_end[-1]
        if gap > settings.max_gap_s:
            continue
        # the flight's fit, or the last two points' where a hand caught it
        reached = [predict(t_end[-k:], p_world[rows[-k:]], start_t, g)
                   for k in (settings.join_fit_points, 2)]
        distance = min(float(np.linalg.norm(r - start_p)) for r in reached)
        if distance < settings.join_gate_m + 0.5 * settings.max_accel_m_s2 * gap ** 2:
            return distance, keep, skip  # the fewest points dropped that make it fit
    return None


def kept(objects: list[list[int]], count: int | None, min_detections: int) -> list[list[int]]:
    """The objects to report: the `count` with the most detections (count given), or those
    with at least min_detections (count None, `auto`); in order of first detection."""
    if count is None:
        return [rows for rows in objects if len(rows) >= min_detections]
    ranked = sorted(range(len(objects)), key=lambda i: (-len(objects[i]), i))[:count]
    return [objects[i] for i in sorted(ranked)]

"""Detections of several objects, without identities, linked frame to frame into tracklets
by physics. Each tracklet's next position is predicted with gravity known (the points less
gravity's drift fitted at constant velocity), from its last few points (exact in flight, the
noise averaged) or, where that misses, from its last two (no lag where a hand pushes it).
At each time the detections are assigned to the predictions by the Hungarian method within
the gate (wider by what the largest unmodelled acceleration adds over the horizon),
established tracklets first, then, among what is left, one-point tracklets within a ball's
reach (max_speed x the step); a detection left over starts a tracklet. A tracklet unmatched
for longer than coast_s ends: the identities step (fgphys.associate.identities) joins
tracklets across longer gaps with the whole flight's physics. Clutter seldom gets past two
points: a third point must agree with the first two's prediction within the gate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

NOT_ASSIGNED = 1e6  # the cost of a pair outside the gate: never chosen over one inside


@dataclass(frozen=True)
class AssociationSettings:
    gate_m: float = 0.05  # a detection this far from a tracklet's prediction is not its,
    # plus half this times the prediction's horizon squared: what a hand's push adds
    max_accel_m_s2: float = 40.0
    max_speed_m_s: float = 10.0  # how far a one-point tracklet reaches, per second
    coast_s: float = 0.1  # a tracklet unmatched this long ends (dropped detections)
    fit_points: int = 4  # the last points a prediction in flight is fitted to
    min_points: int = 5  # shorter tracklets are clutter
    join_gate_m: float = 0.15  # identities: a tracklet's extrapolation this close joins
    join_fit_points: int = 12  # identities: the end points the extrapolation is fitted to
    max_gap_s: float = 0.5  # identities: the longest gap a join spans
    max_overlap_points: int = 2  # identities: an end may run this far past the next start
    min_detections: int = 10  # objects = auto: fewer, and it is clutter


@dataclass
class Tracklet:
    rows: list[int]  # observation rows, one per time, in time order
    times: list[float]


def predict(t_s: np.ndarray, p_world: np.ndarray, t: float, gravity: np.ndarray) -> np.ndarray:
    """Where a ball seen at `t_s` (k,) `p_world` (k, dim) is at `t`: gravity's drift taken
    out, the rest fitted at constant velocity (least squares; one point stays put)."""
    if len(t_s) == 1:
        return p_world[0].copy()
    tau = t_s - t_s[-1]
    drift = 0.5 * np.outer(tau ** 2, gravity)
    design = np.column_stack([np.ones_like(tau), tau])
    coefficients, *_ = np.linalg.lstsq(design, p_world - drift, rcond=None)
    h = t - t_s[-1]
    return coefficients[0] + coefficients[1] * h + 0.5 * gravity * h * h


def link(t_s: np.ndarray, p_world: np.ndarray, gravity: np.ndarray,
         settings: AssociationSettings = AssociationSettings()) -> list[Tracklet]:
    """The tracklets of the observed rows (rows with NaN positions are skipped), in order of
    their first time; those shorter than settings.min_points are left out."""
    g = np.asarray(gravity, dtype=float)
    observed = np.flatnonzero(~np.isnan(p_world[:, 0]))
    times = np.unique(t_s[observed])
    tracklets: list[Tracklet] = []
    active: list[int] = []
    previous_t = None
    for t in times:
        rows = observed[t_s[observed] == t]
        step = 0.0 if previous_t is None else t - previous_t
        previous_t = t
        free = list(rows)
        active = [i for i in active if t - tracklets[i].times[-1] <= settings.coast_s]
        established = [i for i in active if len(tracklets[i].rows) > 1]
        newborn = [i for i in active if len(tracklets[i].rows) == 1]
        free = _assign(tracklets, established, free, t, p_world, g, settings)
        free = _assign(tracklets, newborn, free, t, p_world, g, settings,
                       reach=settings.max_speed_m_s * max(step, 1e-9))
        for row in free:
            tracklets.append(Tracklet([int(row)], [float(t)]))
            active.append(len(tracklets) - 1)
    return [tr for tr in tracklets if len(tr.rows) >= settings.min_points]


def _assign(tracklets, which: list[int], free: list[int], t: float, p_world, g,
            settings: AssociationSettings, reach: float | None = None) -> list[int]:
    """Assign the `free` rows at time t to the tracklets `which`, within `reach` of their
    last point (one-point tracklets) or within the gate of their prediction; the rows left
    free. A tracklet's miss is the smaller of two predictions': from its last fit_points
    points (flight: the noise averaged) and from its last two (a hand's push: no lag)."""
    if not which or not free:
        return free
    z = p_world[free]
    cost, gate = np.empty((len(which), len(free))), np.empty((len(which), 1))
    for a, i in enumerate(which):
        tr = tracklets[i]
        if reach is not None:
            cost[a] = np.linalg.norm(z - p_world[tr.rows[-1]], axis=1)
            gate[a] = reach
            continue
        flight, push = (np.linalg.norm(z - predict(np.asarray(tr.times[-k:]),
                                                   p_world[tr.rows[-k:]], t, g), axis=1)
                        for k in (settings.fit_points, 2))
        cost[a] = np.where(flight < settings.gate_m, flight, push)
        horizon = t - tr.times[-1]
        gate[a] = settings.gate_m + 0.5 * settings.max_accel_m_s2 * horizon ** 2
    inside = cost < gate
    taken = set()
    for a, b in zip(*linear_sum_assignment(np.where(inside, cost, NOT_ASSIGNED))):
        if inside[a, b]:
            tracklets[which[a]].rows.append(int(free[b]))
            tracklets[which[a]].times.append(float(t))
            taken.add(b)
    return [row for k, row in enumerate(free) if k not in taken]

"""The generalised optimal sub-pattern assignment (GOSPA) metric of Rahmathullah,
Garcia-Fernandez and Svensson (2017), with which the juggling study scores multi-object
trackers against the truth: per time, the estimates are assigned to the truth objects at
least cost, each assigned pair costs its distance cut off at c (raised to the order p),
each missed or false object costs c^p / 2 (alpha = 2), and the p-th root of the sum is the
time's distance in metres, not normalised by the number of objects. Over a run,
score_tracks averages it over the times and counts the identity switches of the pairing."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

TIME_MATCH_S = 1e-9  # a track "has a row at time t" within this


@dataclass(frozen=True)
class GospaTerms:
    """One time's GOSPA and its parts: value^p = localisation^p + c^p / 2 (missed + false)."""

    value: float  # m
    localisation: float  # m, (sum over the assigned pairs of distance^p)^(1/p)
    missed: int  # truth objects left unassigned
    false: int  # estimates left unassigned
    pairs: tuple[tuple[int, int], ...]  # (truth index, estimate index), distance < c


@dataclass(frozen=True)
class Track:
    """One estimated object: its positions (T, 3) at its times (T,)."""

    id: int
    t_s: np.ndarray
    p_world: np.ndarray


@dataclass(frozen=True)
class GospaSummary:
    """A run's GOSPA: means over the times, totals of missed and false, identity switches."""

    mean_gospa_m: float
    mean_localisation_m: float
    missed: int
    false: int
    identity_switches: int
    per_time: np.ndarray  # (K,) m


def gospa(truth_xyz: np.ndarray, est_xyz: np.ndarray, c: float = 0.1, p: float = 2.0,
          alpha: float = 2.0) -> GospaTerms:
    """GOSPA between the truth (m, 3) and the estimates (n, 3) at one time. With alpha = 2
    a pair at distance >= c costs c^p, exactly what leaving both unassigned costs, so the
    optimal assignment is the Hungarian one on the cut-off costs with such pairs dropped."""
    if alpha != 2.0:
        raise ValueError(f"gospa supports alpha = 2 only (its assignment shortcut), got {alpha}")
    truth_xyz = np.asarray(truth_xyz, float).reshape(-1, 3)
    est_xyz = np.asarray(est_xyz, float).reshape(-1, 3)
    pairs: list[tuple[int, int]] = []
    localisation_p = 0.0
    if len(truth_xyz) and len(est_xyz):
        distance = np.linalg.norm(truth_xyz[:, None, :] - est_xyz[None, :, :], axis=2)
        cost = np.minimum(distance, c) ** p
        for i, j in zip(*linear_sum_assignment(cost)):
            if distance[i, j] < c:
                pairs.append((int(i), int(j)))
                localisation_p += float(cost[i, j])
    missed = len(truth_xyz) - len(pairs)
    false = len(est_xyz) - len(pairs)
    value_p = localisation_p + c ** p / alpha * (missed + false)
    return GospaTerms(value_p ** (1.0 / p), localisation_p ** (1.0 / p), missed, false,
                      tuple(pairs))


def tracks_at(tracks: list[Track], t: float) -> tuple[list[int], np.ndarray]:
    """(ids, positions (n, 3)) of the tracks that have a row at time t."""
    ids, rows = [], []
    for track in tracks:
        k = int(np.searchsorted(track.t_s, t - TIME_MATCH_S))
        if k < len(track.t_s) and abs(track.t_s[k] - t) <= TIME_MATCH_S:
            ids.append(track.id)
            rows.append(track.p_world[k])
    return ids, np.asarray(rows, float).reshape(-1, 3)


def score_tracks(times: np.ndarray, truth: np.ndarray, tracks: list[Track], c: float = 0.1,
                 p: float = 2.0) -> GospaSummary:
    """GOSPA of the tracks against the truth (K, B, 3) (NaN rows: ball absent) at each of
    the K times. An identity switch is a truth ball paired with another track id than the
    one it was last paired with (unpaired times in between do not reset that memory)."""
    per_time = np.zeros(len(times))
    localisation = np.zeros(len(times))
    missed = false = switches = 0
    last_id: dict[int, int] = {}
    for k, t in enumerate(times):
        present = np.flatnonzero(~np.isnan(truth[k, :, 0]))
        ids, est = tracks_at(tracks, float(t))
        terms = gospa(truth[k, present], est, c, p)
        per_time[k], localisation[k] = terms.value, terms.localisation
        missed += terms.missed
        false += terms.false
        for i, j in terms.pairs:
            ball = int(present[i])
            if ball in last_id and last_id[ball] != ids[j]:
                switches += 1
            last_id[ball] = ids[j]
    return GospaSummary(float(per_time.mean()), float(localisation.mean()), missed, false,
                        switches, per_time)

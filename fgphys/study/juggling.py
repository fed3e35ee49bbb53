"""The juggling study's data: the real 300 Hz motion capture of a robot juggling five balls
(shared/data/real/mocap-juggling.csv, unlabelled markers) stitched into one truth track per
ball, and the observations the study smooths, made from it at a lower rate with noise,
dropped detections and clutter (a fixed seed).

Stitching, in two steps. (1) Frame to frame: each track's next position is predicted at
constant velocity (at 300 Hz a ball moves under 4 cm a frame and its velocity changes by
under 1 mm/s a frame in flight), markers are assigned to predictions by the Hungarian method
within STITCH_GATE_M, and a marker left over starts a track; a track unmatched for more than
STITCH_COAST_FRAMES frames ends. (2) Across the mocap's gaps (a ball untracked for 0.07-0.29
s comes back as a new marker): tracks shorter than GHOST_FRAMES are the ghost markers (3-12
frames, 4 cm from a ball) and are dropped; each track that ends is joined to the track that
starts later whose start its extrapolation (a per-axis fit of the track's last FIT_FRAMES
positions, z quadratic with its own curvature) misses by least, within JOIN_GATE_M, one end
to one start. Inside a gap the truth is the cubic Hermite curve between the two ends, with
each end's velocity from its fit: exact where the ball flies (three of the four gaps, near
the apex); in the hand (one gap, 0.1 s) a guess, good to a few cm."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

RATE_HZ = 300.0
STITCH_GATE_M = 0.03
STITCH_COAST_FRAMES = 3
GHOST_FRAMES = 30
FIT_FRAMES = 30
JOIN_GATE_M = 0.25
DEFAULT_CSV = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / "mocap-juggling.csv"


@dataclass(frozen=True)
class JugglingTruth:
    """The stitched recording: every 300 Hz frame's time and each ball's position, NaN
    where the ball was never measured near that time (before its first or after its last
    marker); `measured` says which positions are markers and which fill a gap."""

    t_s: np.ndarray  # (T,)
    p_world: np.ndarray  # (T, B, 3) m
    measured: np.ndarray  # (T, B) bool


@dataclass(frozen=True)
class JugglingObservations:
    """Detections without identities: rows sharing a time are different balls or clutter."""

    t_s: np.ndarray  # (N,) non-decreasing
    p_world: np.ndarray  # (N, 3) m
    truth_id: np.ndarray  # (N,) the ball each row was made from, -1 for clutter and ghosts
    times: np.ndarray  # (K,) every observation time, observed or not
    truth: np.ndarray  # (K, B, 3) the balls at those times, NaN where unknown


def load_markers(path: str | Path = DEFAULT_CSV) -> tuple[np.ndarray, np.ndarray]:
    """(frame index (N,), position (N, 3)) of every marker row of the recording."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return np.round(data[:, 0] * RATE_HZ).astype(int), data[:, 1:4]


def _frame_tracks(frame: np.ndarray, p: np.ndarray) -> list[dict[int, int]]:
    """Step (1): tracks as {frame: marker row}. Not fgphys.associate's linking: the truth
    must not be the output of the tracker it scores (and at 300 Hz constant velocity is
    enough)."""
    tracks: list[dict[int, int]] = []
    active: list[int] = []
    for f in range(int(frame.max()) + 1):
        rows = np.flatnonzero(frame == f)
        used = set()
        if active and len(rows):
            predicted = []
            for i in active:
                last = max(tracks[i])
                x = p[tracks[i][last]]
                before = tracks[i].get(last - 1)
                v = x - p[before] if before is not None else np.zeros(3)
                predicted.append(x + v * (f - last))
            cost = np.linalg.norm(np.asarray(predicted)[:, None, :] - p[rows][None, :, :], axis=2)
            for a, b in zip(*linear_sum_assignment(cost)):
                if cost[a, b] < STITCH_GATE_M:
                    tracks[active[a]][f] = int(rows[b])
                    used.add(b)
        active = [i for i in active if f - max(tracks[i]) <= STITCH_COAST_FRAMES]
        for b in range(len(rows)):
            if b not in used:
                tracks.append({f: int(rows[b])})
                active.append(len(tracks) - 1)
    return tracks


def _fit(frames: np.ndarray, xyz: np.ndarray):
    """Per-axis polynomial fits (x, y linear, z quadratic) of positions against frame."""
    return [np.polyfit(frames, xyz[:, a], 2 if a == 2 else 1) for a in range(3)]


def _evaluate(coefficients, frames) -> np.ndarray:
    return np.stack([np.polyval(c, frames) for c in coefficients], axis=-1)


def _joined(tracks: list[dict[int, int]], p: np.ndarray) -> list[list[dict[int, int]]]:
    """Step (2): the long tracks chained into balls, each end joined to the later start its
    extrapolation misses by least, one to one (the Hungarian method over all ends and
    starts, so that a poor extrapolation in the hand still finds the one start left)."""
    long = sorted((t for t in tracks if len(t) >= GHOST_FRAMES), key=min)
    miss = np.full((len(long), len(long)), np.inf)
    for i, end in enumerate(long):
        fs = np.array(sorted(end))[-FIT_FRAMES:]
        fit = _fit(fs, p[[end[f] for f in fs]])
        for j, later in enumerate(long):
            if min(later) > max(end):
                miss[i, j] = float(np.linalg.norm(_evaluate(fit, min(later)) - p[later[min(later)]]))
    finite = np.where(np.isfinite(miss), miss, 1e6)
    successor = {int(i): int(j) for i, j in zip(*linear_sum_assignment(finite))
                 if miss[i, j] < JOIN_GATE_M}
    starts = sorted(set(range(len(long))) - set(successor.values()))
    chains = []
    for i in starts:
        chain = [long[i]]
        while i in successor:
            i = successor[i]
            chain.append(long[i])
        chains.append(chain)
    return chains


def _bridge(before: dict[int, int], after: dict[int, int], gap: np.ndarray, p: np.ndarray
            ) -> np.ndarray:
    """The gap's positions: the cubic Hermite curve from the end of `before` to the start of
    `after`, with the velocities of each side's fit (a parabola where the ball flies)."""
    ends = []
    for track, side in ((before, slice(-FIT_FRAMES, None)), (after, slice(None, FIT_FRAMES))):
        fs = np.array(sorted(track))[side]
        fit = _fit(fs, p[[track[f] for f in fs]])
        f0 = fs[-1] if side.start is not None else fs[0]
        ends.append((f0, p[track[f0]], np.array([np.polyval(np.polyder(c), f0) for c in fit])))
    (f0, p0, v0), (f1, p1, v1) = ends
    span = float(f1 - f0)
    s = ((gap - f0) / span)[:, None]
    h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
    h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
    return h00 * p0 + h10 * span * v0 + h01 * p1 + h11 * span * v1


def stitch(frame: np.ndarray, p: np.ndarray) -> JugglingTruth:
    """The markers as one truth track per ball, gaps filled (see the module's paragraph)."""
    chains = _joined(_frame_tracks(frame, p), p)
    n_frames = int(frame.max()) + 1
    out = np.full((n_frames, len(chains), 3), np.nan)
    measured = np.zeros((n_frames, len(chains)), dtype=bool)
    for b, chain in enumerate(chains):
        for track in chain:
            fs = np.array(sorted(track))
            out[fs, b] = p[[track[f] for f in fs]]
            measured[fs, b] = True
        for before, after in zip(chain, chain[1:]):
            gap = np.arange(max(before) + 1, min(after))
            out[gap, b] = _bridge(before, after, gap, p)
    return JugglingTruth(np.arange(n_frames) / RATE_HZ, out, measured)


def observations(truth: JugglingTruth, frame: np.ndarray, p: np.ndarray, rate_hz: float = 60.0,
                 noise_m: float = 0.005, drop: float = 0.1, clutter_per_frame: float = 1.0,
                 seed: int = 0) -> JugglingObservations:
    """The study's input: at every (RATE_HZ / rate_hz)th frame, each measured ball with
    Gaussian noise of noise_m per axis unless dropped (probability `drop`), the ghost markers
    with the same noise, and Poisson(clutter_per_frame) points uniform in the balls' box
    grown by 0.1 m; rows shuffled within a time."""
    rng = np.random.default_rng(seed)
    step = int(round(RATE_HZ / rate_hz))
    kept = np.arange(0, len(truth.t_s), step)
    known = truth.p_world[truth.measured]
    low, high = known.min(axis=0) - 0.1, known.max(axis=0) + 0.1
    rows_t, rows_p, rows_id = [], [], []
    for f in kept:
        points, ids = [], []
        for b in np.flatnonzero(truth.measured[f]):
            if rng.random() >= drop:
                points.append(truth.p_world[f, b])
                ids.append(b)
        for marker in p[frame == f]:  # markers that are no ball: ghosts
            if not np.any(np.all(np.isclose(truth.p_world[f][truth.measured[f]], marker), axis=1)):
                points.append(marker)
                ids.append(-1)
        for _ in range(rng.poisson(clutter_per_frame)):
            points.append(rng.uniform(low, high))
            ids.append(-1)
        if not points:
            continue
        noisy = np.asarray(points) + rng.normal(0.0, noise_m, (len(points), 3))
        order = rng.permutation(len(points))
        rows_t += [truth.t_s[f]] * len(points)
        rows_p.append(noisy[order])
        rows_id.append(np.asarray(ids)[order])
    return JugglingObservations(np.asarray(rows_t), np.concatenate(rows_p),
                                np.concatenate(rows_id), truth.t_s[kept], truth.p_world[kept])

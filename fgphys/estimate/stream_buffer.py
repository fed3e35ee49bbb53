"""What a stream keeps of its recent past: the last SEED_WINDOW observed times (with the
unobserved times between them), from which the fixed-lag smoother is seeded by a batch
solve, and before it can be, the trajectory most of them agree with (RANSAC in miniature:
every pair of buffered observations through the model). Memory is bounded by the window
whatever the length of the stream."""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from fgphys.errors import InputError
from fgphys.estimate.noise import MAD_TO_SIGMA
from fgphys.estimate.ransac import PAPER_THRESHOLD_FRACTION, solve_two_points
from fgphys.io.observations import Observations
from fgphys.io.settings import EstimatorSettings

SEED_WINDOW = 40  # observed times kept for seeding and noise estimation (bounded memory)
# observed times the guess before a seed looks at: its pairs cost O(n^3) model steps, and
# before the first seed (or after a loss, when seeds fail) it runs at every step
HYPOTHESIS_TIMES = 12
MIN_SECOND_DIFFERENCES = 4  # per axis, for a noise scale from the buffer
# the seed's RANSAC threshold at least this many noise sigmas (the buffer's robust scale):
# the 99% radius of a 3D Gaussian is 3.4 sigma
SEED_THRESHOLD_SIGMAS = 3.4


def checked_candidates(p_candidates, scores, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """One time's candidates as given to the stream (None, or rows of `dim` coordinates,
    with optional scores in (0, 1]) as arrays (k, dim) and (k,); InputError if malformed."""
    if p_candidates is None:
        return np.empty((0, dim)), np.empty(0)
    z = np.atleast_2d(np.asarray(p_candidates, dtype=float))
    if z.size == 0:
        return np.empty((0, dim)), np.empty(0)
    if z.ndim != 2 or z.shape[1] != dim:
        raise InputError(f"candidates have {z.shape[1]} coordinates; the scene is {dim}D")
    if not np.isfinite(z).all():
        raise InputError("candidate coordinates must be finite")
    if scores is None:
        return z, np.ones(len(z))
    w = np.asarray(scores, dtype=float).reshape(-1)
    if len(w) != len(z) or not ((w > 0).all() and (w <= 1).all()):
        raise InputError("scores: one per candidate, each in (0, 1]")
    return z, w


def best_pair(dyn, t_rows: np.ndarray, p_rows: np.ndarray, threshold: float):
    """((agreeing rows, -speed), state, its time) of the trajectory of `dyn` through a pair of
    the rows that most rows lie within `threshold` of, ties to the slowest (an outlier in a
    pair implies a wild speed); None where no pair gives one."""
    dim = p_rows.shape[1]
    best = None
    for i in range(len(t_rows)):
        for j in range(i + 1, len(t_rows)):
            if t_rows[j] == t_rows[i]:
                continue
            state = solve_two_points(dyn, p_rows[i], p_rows[j], t_rows[j] - t_rows[i])
            if state is None:
                continue
            predicted = np.array([dyn.step(state, t - t_rows[i])[:dim] for t in t_rows])
            agree = int(np.sum(np.linalg.norm(predicted - p_rows, axis=1) <= threshold))
            key = (agree, -float(np.linalg.norm(state[dim:])))
            if best is None or key > best[0]:
                best = (key, state, float(t_rows[i]))
    return best


def on_one_trajectory(dyn, rows, radius: float, count: int) -> bool:
    """Whether `count` of `rows` ((t, p) pairs) lie on one trajectory of `dyn`: through a
    pair of them, the others within `radius`. A model without velocity draws no trajectory
    through two points: for it, always."""
    if dyn.state_dim == len(rows[0][1]):
        return True
    best = best_pair(dyn, np.array([t for t, _ in rows]), np.array([p for _, p in rows]), radius)
    return best is not None and best[0][0] >= count


class ObservationBuffer:
    def __init__(self, dim: int):
        self.dim = dim
        self._entries = deque()  # (t, candidates (k, d), scores (k,))
        self.observed = 0  # the buffered times with candidates

    def append(self, t_s: float, z: np.ndarray, w: np.ndarray) -> None:
        """One time's candidates; then leading unobserved times, and what is past the
        window, are let go."""
        self._entries.append((t_s, z, w))
        self.observed += bool(len(z))
        while self._entries and (not len(self._entries[0][1]) or self.observed > SEED_WINDOW):
            self._pop()

    def drop_before(self, t_s: float) -> None:
        while self._entries and self._entries[0][0] < t_s:
            self._pop()

    def _pop(self) -> None:
        self.observed -= bool(len(self._entries.popleft()[1]))

    def observations(self) -> Observations:
        """The buffer as observations: several rows where a time had several candidates,
        an unobserved row where it had none."""
        rows_t, rows_p, rows_w = [], [], []
        for t, z, w in self._entries:
            if len(z):
                rows_t += [t] * len(z)
                rows_p += list(z)
                rows_w += list(w)
            else:
                rows_t.append(t)
                rows_p.append(np.full(self.dim, np.nan))
                rows_w.append(1.0)
        return Observations(np.array(rows_t), np.array(rows_p).reshape(-1, self.dim),
                            np.array(rows_w))

    def seed_settings(self, settings: EstimatorSettings) -> EstimatorSettings:
        """The settings of a seed's batch solve of the buffer: RANSAC's threshold, where
        `settings` leave it to the paper's rule (14% of the observations' extent), no
        tighter than SEED_THRESHOLD_SIGMAS of the noise (the configured sigma, else the
        buffer's own scale): a short buffer spans little more than its noise, and a
        threshold inside the noise keeps a few points that agree by chance, a noise
        estimate from them far too small and a stream that then rejects the ball."""
        scale = settings.obs_sigma or self.noise_scale()
        if settings.ransac_threshold is not None or scale is None:
            return settings
        z = np.concatenate([zz for _, zz, _ in self._entries if len(zz)])
        paper = PAPER_THRESHOLD_FRACTION * float(np.linalg.norm(np.ptp(z, axis=0)))
        return replace(settings, ransac_threshold=max(paper, SEED_THRESHOLD_SIGMAS * scale))

    def noise_scale(self) -> float | None:
        """A robust scale of the observation noise (m) from the buffer's second differences
        (each time's best-scored candidate; at a steady rate a second difference is the
        acceleration's share plus noise of variance 6 sigma^2, the share small next to it
        at a tracker's rate): the MAD of all axes' differences, None with under
        MIN_SECOND_DIFFERENCES of them (each outlier spoils three)."""
        best = [(t, z[int(np.argmax(w))]) for t, z, w in self._entries if len(z)]
        if len(best) < 3:
            return None
        t = np.array([b[0] for b in best])
        p = np.array([b[1] for b in best])
        dt = np.diff(t)
        steady = np.abs(dt[1:] - dt[:-1]) <= 0.25 * np.minimum(dt[1:], dt[:-1])
        second = (p[2:] - 2.0 * p[1:-1] + p[:-2])[steady]
        if len(second) < MIN_SECOND_DIFFERENCES:
            return None
        # about each axis's median (gravity's share is along one axis)
        mad = float(np.median(np.abs(second - np.median(second, axis=0))))
        return MAD_TO_SIGMA * mad / np.sqrt(6.0)

    def guess(self, dyn, t_s: float, z: np.ndarray):
        """(p_world, its spread, the candidate taken or None) at t_s before a seed: RANSAC
        in miniature (hypothesis), the candidate in `z` that agrees with its trajectory,
        else its prediction, with its threshold as the spread; None with under three
        observed times, where nothing can tell the ball from an outlier."""
        best = self.hypothesis(dyn)
        if best is None:
            return None
        state, t_a, threshold = best
        predicted = dyn.step(state, t_s - t_a)[:self.dim]
        sd = np.full(self.dim, threshold)
        if not len(z):
            return predicted, sd, None
        distance = np.linalg.norm(z - predicted, axis=1)
        chosen = int(np.argmin(distance))
        if distance[chosen] > threshold:  # none agrees: the prediction, no candidate
            return predicted, sd, None
        return z[chosen].copy(), sd, chosen

    def hypothesis(self, dyn):
        """(state, its time, the threshold): best_pair over the last HYPOTHESIS_TIMES
        buffered observed times, within the paper's threshold (14% of their extent); None
        with under three observed times or a model without velocity."""
        recent = [entry for entry in self._entries if len(entry[1])][-HYPOTHESIS_TIMES:]
        rows = [(t, p) for t, zz, _ in recent for p in zz]
        if len(recent) < 3 or dyn.state_dim == self.dim:
            return None
        t_rows = np.array([t for t, _ in rows])
        p_rows = np.array([p for _, p in rows])
        threshold = PAPER_THRESHOLD_FRACTION * float(np.linalg.norm(np.ptp(p_rows, axis=0)))
        best = best_pair(dyn, t_rows, p_rows, threshold)
        return None if best is None else (best[1], best[2], threshold)

"""Seeded scenes of several balls in flight, for the association tests: parabolas at 60 Hz
with Gaussian noise per axis, dropped detections and uniform clutter, rows shuffled within a
time."""

from __future__ import annotations

import numpy as np

G = np.array([0.0, 0.0, -9.81])
RATE_HZ = 60.0


def flights(starts, velocities, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(times (K,), truth (K, B, 3)) of balls in free flight from `starts` with `velocities`."""
    t = np.arange(int(round(duration_s * RATE_HZ))) / RATE_HZ
    p0, v0 = np.asarray(starts, dtype=float), np.asarray(velocities, dtype=float)
    truth = p0[None] + t[:, None, None] * v0[None] + 0.5 * (t ** 2)[:, None, None] * G
    return t, truth


def detections(t, truth, seed: int, sigma_m=0.005, drop=0.1, clutter_per_frame=1.0):
    """(t_s (N,), p_world (N, 3), truth id (N,), -1 for clutter)."""
    rng = np.random.default_rng(seed)
    low, high = truth.reshape(-1, 3).min(axis=0) - 0.1, truth.reshape(-1, 3).max(axis=0) + 0.1
    rows_t, rows_p, rows_id = [], [], []
    for k, tk in enumerate(t):
        points = [(truth[k, b] + rng.normal(0.0, sigma_m, 3), b) for b in range(truth.shape[1])
                  if rng.random() >= drop]
        points += [(rng.uniform(low, high), -1) for _ in range(rng.poisson(clutter_per_frame))]
        for i in rng.permutation(len(points)):
            rows_t.append(tk)
            rows_p.append(points[i][0])
            rows_id.append(points[i][1])
    return np.asarray(rows_t), np.asarray(rows_p).reshape(-1, 3), np.asarray(rows_id)


def five_balls(seed: int):
    """Five balls thrown from a 0.5 m row at 2-4 m/s up, drifting sideways, 1 s."""
    rng = np.random.default_rng(seed)
    starts = np.column_stack([np.linspace(0.0, 0.5, 5), rng.uniform(-0.1, 0.1, 5),
                              rng.uniform(0.8, 1.0, 5)])
    velocities = np.column_stack([rng.uniform(-0.3, 0.3, 5), rng.uniform(-0.3, 0.3, 5),
                                  rng.uniform(2.0, 4.0, 5)])
    return flights(starts, velocities, 1.0)

"""Reference smoothers to measure fgphys against: a constant-velocity Kalman filter with
an RTS smoother (white-noise acceleration, irregular steps, optional innovation gating),
and its "tuned to its best" version that picks the process noise and gate by the error
against a known truth (an oracle no real user has, which makes it a demanding baseline)."""

from __future__ import annotations

import numpy as np

GATES = (None, 3.0, 4.0, 6.0)  # innovation gates in sigmas tried by the tuned smoother
Q_GRID = np.logspace(-3, 5, 33)  # white acceleration spectral densities (m^2/s^3)


def first_candidate(t_s, p_world):
    """Distinct times and the first observed candidate at each (NaN where none)."""
    times, inverse = np.unique(t_s, return_inverse=True)
    z = np.full((len(times), p_world.shape[1]), np.nan)
    for row in range(len(t_s) - 1, -1, -1):
        if not np.isnan(p_world[row, 0]):
            z[inverse[row]] = p_world[row]
    return times, z


def cv_rts(t_s: np.ndarray, z_world: np.ndarray, sigma: float, q: float,
           gate: float | None = None, causal: bool = False,
           robust_start: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity RTS smoother per axis; z rows of NaN are skipped. Returns the
    smoothed positions and velocities (T, d), or the forward filter's with `causal`. It
    starts at the first observation with a huge covariance; with `robust_start`, at a
    robust straight line through the first observations (robust_line_start), so that an
    outlier among them (which the gate would then follow) cannot wreck the track."""
    t_s = np.asarray(t_s, float)
    n, d = z_world.shape
    x, P = initial_state(t_s, z_world, sigma, robust_start)
    R = sigma ** 2
    xs_f, Ps_f, xs_p, Ps_p, Fs = [], [], [], [], []
    for k in range(n):
        dt = t_s[k] - t_s[k - 1] if k else 0.0
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        x = F @ x
        P = F @ P @ F.T + Q
        xs_p.append(x.copy())
        Ps_p.append(P.copy())
        Fs.append(F)
        if not np.isnan(z_world[k, 0]):
            S = P[0, 0] + R
            innovation = z_world[k] - x[0]
            if gate is None or np.sum(innovation ** 2) / S <= gate ** 2 * d:
                K = P[:, 0] / S
                x = x + np.outer(K, innovation)
                P = P - np.outer(K, P[0, :])
        xs_f.append(x.copy())
        Ps_f.append(P.copy())
    if causal:
        filtered = np.array(xs_f)
        return filtered[:, 0, :], filtered[:, 1, :]
    xs = [xs_f[-1]]
    for k in range(n - 2, -1, -1):
        C = Ps_f[k] @ Fs[k + 1].T @ np.linalg.inv(Ps_p[k + 1])
        xs.append(xs_f[k] + C @ (xs[-1] - xs_p[k + 1]))
    xs = np.array(xs[::-1])
    return xs[:, 0, :], xs[:, 1, :]


def initial_state(t_s, z_world, sigma: float, robust: bool = False):
    """The filter's start: (x (2, d): position and velocity per axis, P (2, 2): their
    covariance, the same on each axis). Plain: the first observation, a huge covariance;
    robust: robust_line_start, (3 sigma)^2 and (1 m/s)^2."""
    d = z_world.shape[1]
    x = np.zeros((2, d))
    if robust:
        x[0], x[1] = robust_line_start(t_s, z_world, sigma)
        return x, np.diag([(3.0 * sigma) ** 2, 1.0])
    x[0] = z_world[np.flatnonzero(~np.isnan(z_world[:, 0]))[0]]
    spread = np.nanmax(z_world, axis=0) - np.nanmin(z_world, axis=0)
    big = (10.0 * float(np.max(spread)) + 10.0 * sigma) ** 2
    return x, np.diag([big, big / max(t_s[-1] - t_s[0], 1e-9) ** 2])


def robust_line_start(t_s, z_world, sigma: float, count: int = 10):
    """(p, v) at t_s[0] of a straight line through the first `count` observations, by
    iteratively reweighted least squares with Cauchy weights of scale 2 sigma."""
    rows = np.flatnonzero(~np.isnan(z_world[:, 0]))[:count]
    A = np.c_[np.ones(len(rows)), t_s[rows] - t_s[0]]
    w = np.ones(len(rows))
    for _ in range(20):
        root = np.sqrt(w)[:, None]
        coef, *_ = np.linalg.lstsq(A * root, z_world[rows] * root, rcond=None)
        w = 1.0 / (1.0 + (np.linalg.norm(z_world[rows] - A @ coef, axis=1) / (2.0 * sigma)) ** 2)
    return coef[0], coef[1]


def tuned(run, score_fn, starts: tuple[bool, ...] = (False,)):
    """The oracle's tuning: `run(q, gate, robust_start)` -> positions over GATES, `starts`
    and Q_GRID, the one that minimises `score_fn(positions)`; returns (positions, q, gate)."""
    best = None
    for gate, robust in ((g, r) for g in GATES for r in starts):
        for q in Q_GRID:
            positions = run(q, gate, robust)
            score = score_fn(positions)
            if best is None or score < best[0]:
                best = (score, positions, q, gate)
    return best[1], best[2], best[3]


def tuned_cv_rts(t_s, z_world, sigma, score_fn, causal: bool = False,
                 starts: tuple[bool, ...] = (False,)):
    """The CV RTS smoother (or, with `causal`, the forward Kalman filter) with the
    (q, gate) that minimises `score_fn(positions)`, and the start among `starts` (plain,
    robust: see cv_rts); returns (positions, q, gate)."""
    return tuned(lambda q, gate, robust: cv_rts(t_s, z_world, sigma, q, gate, causal, robust)[0],
                 score_fn, starts)

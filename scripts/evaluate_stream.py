"""The fixed-lag smoother as a live user meets it (fgphys.study.cases.stream_case: throws
with outliers, inelastic bounces, heavy tails, a gap over a bounce, unmodelled drag, 300
steps of bounces, free flight without a floor) against filterpy's constant-velocity Kalman
filter tuned to its best on the truth (an oracle no live user has): per case the causal RMS
and worst-row error of both, over the rows where the stream gave a position (those without
one are counted), and the per-step times' p50, p99 and max.

    PYTHONPATH=. python scripts/evaluate_stream.py [--seeds 5] [--lag 0.5] [--cases a,b]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from fgphys.estimate.fixed_lag import FixedLagSmoother
from fgphys.extras import require_for_script
from fgphys.study.baselines import initial_state, tuned
from fgphys.study.cases import SIGMA_M, STREAM_CASES, stream_case
from fgphys.study.metrics import rms

MODEL = "bounce-local"


def filterpy_cv_filter(t_s, z_world, sigma: float, q: float,
                       gate: float | None = None) -> np.ndarray:
    """The peer: filterpy's KalmanFilter, constant velocity per axis (continuous white-noise
    acceleration of spectral density q), started as fgphys.study.baselines.cv_rts starts;
    an observation whose innovation exceeds `gate` sigmas (chi-square style: gate^2 d) is
    skipped. Returns the causal positions (T, d)."""
    from filterpy.common import Q_continuous_white_noise
    from filterpy.kalman import KalmanFilter

    t_s = np.asarray(t_s, float)
    n, d = z_world.shape
    kf = KalmanFilter(dim_x=2 * d, dim_z=d)
    x, P = initial_state(t_s, z_world, sigma)
    kf.x = x.T.reshape(-1)  # (x, vx, y, vy, ...)
    kf.P = np.kron(np.eye(d), P)
    kf.H = np.zeros((d, 2 * d))
    kf.H[np.arange(d), 2 * np.arange(d)] = 1.0
    kf.R = sigma ** 2 * np.eye(d)
    out = np.empty((n, d))
    for k in range(n):
        dt = t_s[k] - t_s[k - 1] if k else 0.0
        if dt > 0:
            kf.F = np.kron(np.eye(d), np.array([[1.0, dt], [0.0, 1.0]]))
            kf.Q = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=q, block_size=d)
            kf.predict()
        if not np.isnan(z_world[k, 0]):
            y = z_world[k] - kf.H @ kf.x
            S = kf.H @ kf.P @ kf.H.T + kf.R
            if gate is None or float(y @ np.linalg.solve(S, y)) <= gate ** 2 * d:
                kf.update(z_world[k])
        out[k] = kf.x[0::2]
    return out


def tuned_filterpy_filter(t_s, z_world, sigma, score_fn):
    """filterpy_cv_filter tuned to its best by the oracle (fgphys.study.baselines.tuned)."""
    return tuned(lambda q, gate, _: filterpy_cv_filter(t_s, z_world, sigma, q, gate), score_fn)


def run_case(name: str, seed: int, lag_s: float) -> dict:
    case = stream_case(name, np.random.default_rng(seed))
    smoother = FixedLagSmoother(case.scene, MODEL, lag_s)
    p, step_ms = [], []
    for t, z in zip(case.obs.t_s, case.obs.p_world):
        began = time.perf_counter()
        estimate = smoother.add(t, z[None] if np.isfinite(z).all() else None)
        step_ms.append(1000.0 * (time.perf_counter() - began))
        p.append(estimate.p_world)
    p = np.array(p)
    truth = case.truth.p_world
    has = np.isfinite(p[:, 0])
    kf, _, _ = tuned_filterpy_filter(case.obs.t_s, case.obs.p_world, SIGMA_M,
                                     lambda q: rms(q[has], truth[has]))
    worst = lambda q: float(np.max(np.linalg.norm(q[has] - truth[has], axis=1)))
    return dict(fg=rms(p[has], truth[has]), kf=rms(kf[has], truth[has]), fg_worst=worst(p),
                kf_worst=worst(kf), missing=int(np.sum(~has)), step_ms=np.array(step_ms))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--lag", type=float, default=0.5)
    parser.add_argument("--cases", default=",".join(STREAM_CASES))
    args = parser.parse_args(argv)
    require_for_script("study", "evaluate_stream.py")
    print("| case | stream causal RMS (m), median (worst) | tuned KF | stream below KF | worst row: "
          "stream / KF (m) | rows without a position | step ms p50 / p99 / max |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    below = total = 0
    for name in args.cases.split(","):
        runs = [run_case(name, seed, args.lag) for seed in range(args.seeds)]
        fg = np.array([r["fg"] for r in runs])
        kf = np.array([r["kf"] for r in runs])
        steps = np.concatenate([r["step_ms"] for r in runs])
        wins = int(np.sum(fg < kf))
        below += wins
        total += len(runs)
        print(f"| {name} | {np.median(fg):.3f} ({fg.max():.3f}) | {np.median(kf):.3f} "
              f"({kf.max():.3f}) | {wins} of {len(runs)} | "
              f"{max(r['fg_worst'] for r in runs):.2f} / {max(r['kf_worst'] for r in runs):.2f} | "
              f"{sum(r['missing'] for r in runs)} | {np.median(steps):.2f} / "
              f"{np.percentile(steps, 99):.1f} / {steps.max():.0f} |", flush=True)
    print(f"stream below the tuned KF on {below} of {total} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())

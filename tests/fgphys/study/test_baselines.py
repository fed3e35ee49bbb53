from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter, rts_smoother

from fgphys.study.baselines import cv_rts
from tests.fgphys.helpers import load_script

EVALUATE_STREAM = Path(__file__).resolve().parents[3] / "scripts" / "evaluate_stream.py"


def test_cv_rts_matches_filterpy():
    rng = np.random.default_rng(0)
    t = np.arange(40) * 0.1
    z = np.column_stack([np.sin(t), 0.5 * t]) + rng.normal(0, 0.05, (40, 2))
    z[10:14] = np.nan
    sigma, q = 0.05, 2.0
    ours, _ = cv_rts(t, z, sigma, q)
    for axis in range(2):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        first = z[0, axis]
        spread = np.nanmax(z, 0) - np.nanmin(z, 0)
        big = (10.0 * float(np.max(spread)) + 10.0 * sigma) ** 2
        kf.x = np.array([[first], [0.0]])
        kf.P = np.diag([big, big / (t[-1] - t[0]) ** 2])
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[sigma ** 2]])
        Fs = [np.array([[1.0, dt], [0.0, 1.0]]) for dt in np.r_[0.0, np.diff(t)]]
        Qs = [q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]]) for dt in np.r_[0.0, np.diff(t)]]
        xs, Ps = [], []
        for k in range(len(t)):
            kf.predict(F=Fs[k], Q=Qs[k])
            if not np.isnan(z[k, axis]):
                kf.update(np.array([[z[k, axis]]]))
            xs.append(kf.x.copy())
            Ps.append(kf.P.copy())
        # filterpy's F[k] is the step leaving time k; ours arrives at k
        smoothed, _, _, _ = rts_smoother(np.array(xs), np.array(Ps), Fs[1:] + [np.eye(2)],
                                         Qs[1:] + [np.zeros((2, 2))])
        np.testing.assert_allclose(ours[:, axis], smoothed[:, 0, 0], rtol=1e-9, atol=1e-9)


def test_filterpy_filter_is_the_causal_cv_filter_with_its_gate(monkeypatch):
    """The streaming peer of scripts/evaluate_stream.py (filterpy's KalmanFilter, 3D,
    gated) against cv_rts's forward pass: the same filter, so the same numbers; the gate
    drops the outliers."""
    filterpy_cv_filter = load_script(EVALUATE_STREAM, monkeypatch).filterpy_cv_filter
    rng = np.random.default_rng(1)
    t = np.arange(60) / 30.0
    z = np.column_stack([t, np.cos(t), 2.0 - 4.9 * t ** 2]) + rng.normal(0, 0.05, (60, 3))
    z[[7, 30]] += 3.0  # outliers the gate must skip
    z[40:44] = np.nan
    for gate in (None, 3.0):
        ours, _ = cv_rts(t, z, 0.05, 50.0, gate, causal=True)
        peer = filterpy_cv_filter(t, z, 0.05, 50.0, gate)
        np.testing.assert_allclose(peer, ours, rtol=1e-9, atol=1e-9)
    assert np.linalg.norm(peer[30] - (z[30] - 3.0)) < 0.5  # the outlier was not followed


def test_the_robust_start_survives_an_outlier_first():
    """The plain start takes the first observation with a huge covariance: an outlier there,
    and the gate then rejects the track. The robust start's line through the first ten
    does not follow it."""
    rng = np.random.default_rng(2)
    t = np.arange(50) / 100.0
    truth = np.column_stack([3.0 * t, np.zeros(50), 1.0 + 2.0 * t - 4.905 * t ** 2])
    z = truth + rng.normal(0, 0.01, truth.shape)
    z[0] += np.array([0.0, 1.5, 0.0])
    error = lambda p: float(np.sqrt(np.mean(np.sum((p - truth) ** 2, axis=1))))
    plain, _ = cv_rts(t, z, 0.01, 30.0, 3.0)
    robust, _ = cv_rts(t, z, 0.01, 30.0, 3.0, robust_start=True)
    assert error(robust) < 0.02 < error(plain)


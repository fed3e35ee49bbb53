import sys
from types import SimpleNamespace

import numpy as np
import pytest

from fgphys.study.baselines import cv_rts
from fgphys.study.gospa import score_tracks
from fgphys.study.juggling import DEFAULT_CSV
from tests.fgphys.helpers import stonesoup_peer

PEER = stonesoup_peer()
BEST_ON_TRUTH, StoneSoupSettings = PEER.BEST_ON_TRUTH, PEER.StoneSoupSettings
run_stonesoup, tune_stonesoup = PEER.run_stonesoup, PEER.tune_stonesoup

SIGMA_M = 0.005


def _two_balls(seed: int, rate_hz: float = 60.0, n: int = 60):
    """Two balls at constant velocity 0.5 m apart, one detection each per time with
    SIGMA_M per axis, rows of a time in random order."""
    rng = np.random.default_rng(seed)
    times = np.arange(n) / rate_hz
    start = np.array([[0.1, 0.2, 1.0], [0.1, 0.7, 1.0]])
    velocity = np.array([0.8, 0.0, 0.3])
    truth = start[None, :, :] + times[:, None, None] * velocity  # (n, 2, 3)
    order = np.argsort(rng.random((n, 2)), axis=1)
    rows = np.take_along_axis(truth, order[:, :, None], axis=1).reshape(-1, 3)
    return np.repeat(times, 2), rows + rng.normal(0.0, SIGMA_M, rows.shape), times, truth


def test_two_constant_velocity_balls_are_tracked_to_the_noise_bound():
    pytest.importorskip("stonesoup")
    # The bound: as q -> 0 a CV smoother is the least-squares line through the n = 60
    # detections; a 2-parameter fit's leverages sum to 2, so its error averaged over the
    # points is sigma^2 * 2 / n per axis, sigma * sqrt(3 * 2 / n) = 1.58 mm per ball, and
    # the GOSPA of the two paired balls sigma * sqrt(2 * 3 * 2 / n) = 2.24 mm. Asserted:
    # 3x that, 6.7 mm (q = 0.1 m^2/s^3 lets the track bend a little: ~4 mm), well under the
    # raw detections' sigma * sqrt(2 * 3) = 12.2 mm and under the unsmoothed filter's ~7.0.
    bound_m = SIGMA_M * np.sqrt(2 * 3 * 2 / 60)
    settings = StoneSoupSettings(motion="cv", associator="gnn", process_noise=0.1)
    for seed in range(3):
        t_s, p_world, times, truth = _two_balls(seed)
        tracks = run_stonesoup(t_s, p_world, settings)
        summary = score_tracks(times, truth, tracks)
        assert [track.id for track in tracks] == [0, 1]
        assert summary.mean_gospa_m < 3.0 * bound_m
        assert (summary.identity_switches, summary.missed, summary.false) == (0, 0, 0)


# JPDA's posterior keeps a weight of ~1e-6 on the missed detection, so it is the Kalman
# update to a few micrometres only; Stone Soup's smoother on the raw track is 4 mm off
@pytest.mark.parametrize("associator, atol_m", [("gnn", 1e-6), ("jpda", 2e-5)])
def test_the_smoother_is_the_rts_recursion_through_coasted_steps(associator, atol_m):
    """One ball's track, its detections dropped at some times (a second ball 1 m away keeps
    a scan at every time, so the track coasts there): the peer's smoothed positions are
    the RTS smoother's of fgphys.study.baselines.cv_rts on the same detections, with the
    same prior (cv_rts's diffuse start) and noise. Stone Soup's smoother alone gets the
    steps before each coasted one wrong (scripts/stonesoup_peer.py's smoothable)."""
    pytest.importorskip("stonesoup")
    rate_hz, n, q = 50.0, 50, 2.0  # 0.02 s steps: exact in a datetime's microseconds
    rng = np.random.default_rng(4)
    times = np.arange(n) / rate_hz
    ball = np.column_stack([0.2 + 0.5 * times, 0.4 + 0.1 * np.sin(3 * times), 1.0 + times])
    z = ball + rng.normal(0.0, SIGMA_M, ball.shape)
    dropped = np.zeros(n, bool)
    dropped[[9, 17, 18, 30]] = True
    other = ball + np.array([0.0, 1.0, 0.0]) + rng.normal(0.0, SIGMA_M, ball.shape)
    t_s = np.concatenate([times[~dropped], times])
    p_world = np.concatenate([z[~dropped], other])
    order = np.argsort(t_s, kind="stable")
    # cv_rts's start: the first observation, then (10 * spread + 10 sigma)^2 / T^2 on velocity
    z_gapped = np.where(dropped[:, None], np.nan, z)
    big = (10.0 * float(np.max(np.nanmax(z_gapped, 0) - np.nanmin(z_gapped, 0)))
           + 10.0 * SIGMA_M) ** 2
    settings = StoneSoupSettings(motion="cv", associator=associator, process_noise=q,
                                 prior_speed_m_s=float(np.sqrt(big)) / times[-1],
                                 min_points=3, max_coast_steps=4)
    tracks = run_stonesoup(t_s[order], p_world[order], settings)
    mine = [track for track in tracks if np.linalg.norm(track.p_world[0] - ball[0]) < 0.1]
    assert len(tracks) == 2 and len(mine) == 1
    np.testing.assert_allclose(mine[0].t_s, times, atol=1e-12)
    reference, _ = cv_rts(times, z_gapped, SIGMA_M, q)
    np.testing.assert_allclose(mine[0].p_world, reference, rtol=0, atol=atol_m)


def test_without_stonesoup_it_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stonesoup.dataassociator.neighbour", None)
    with pytest.raises(ImportError, match=r"pip install 'fgphys\[study\]'"):
        run_stonesoup(np.zeros(1), np.zeros((1, 3)), StoneSoupSettings())


def test_unknown_settings_are_refused():
    pytest.importorskip("stonesoup")
    t_s, p_world, _, _ = _two_balls(0, n=5)
    with pytest.raises(ValueError, match="motion"):
        run_stonesoup(t_s, p_world, StoneSoupSettings(motion="singer"))
    with pytest.raises(ValueError, match="associator"):
        run_stonesoup(t_s, p_world, StoneSoupSettings(associator="mht"))


def test_tuning_returns_the_best_first():
    pytest.importorskip("stonesoup")
    t_s, p_world, times, truth = _two_balls(1)
    grid = [StoneSoupSettings("cv", "gnn", q) for q in (1e3, 0.1, 10.0)]
    best, results = tune_stonesoup(SimpleNamespace(t_s=t_s, p_world=p_world), times, truth,
                                   grid)
    gospas = [summary.mean_gospa_m for _, summary in results]
    assert gospas == sorted(gospas) and len(results) == 3
    assert best == results[0][0] == grid[1]  # the straight lines want the least noise


@pytest.mark.skipif(not DEFAULT_CSV.is_file(), reason="the juggling recording is not here")
def test_the_tuned_peer_reproduces_its_recorded_figure():
    """BEST_ON_TRUTH on the juggling study's detections (seed 0) gives the GOSPA and
    identity switches its comment records."""
    pytest.importorskip("stonesoup")
    from fgphys.study.juggling import load_markers, observations, stitch

    frame, p = load_markers()
    obs = observations(stitch(frame, p), frame, p, seed=0)
    summary = score_tracks(obs.times, obs.truth, run_stonesoup(obs.t_s, obs.p_world,
                                                                BEST_ON_TRUTH))
    assert summary.mean_gospa_m == pytest.approx(0.01761, abs=5e-5)
    assert (summary.identity_switches, summary.missed, summary.false) == (4, 60, 0)



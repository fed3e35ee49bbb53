"""The juggling study's truth and its figures on the real recording."""

from pathlib import Path

import numpy as np
import pytest

from fgphys.study.juggling import DEFAULT_CSV, load_markers, observations, stitch
from tests.fgphys.helpers import real_recording


@pytest.fixture(scope="module")
def recording():
    real_recording(DEFAULT_CSV.name)
    frame, p = load_markers()
    return frame, p, stitch(frame, p)


def test_the_markers_stitch_into_five_continuous_balls(recording):
    frame, p, truth = recording
    assert truth.p_world.shape == (2400, 5, 3)
    assert not np.isnan(truth.p_world).any()  # every ball from the first frame to the last
    # at 300 Hz a ball moves under 2 cm a frame (throws reach about 5 m/s): no jump where a
    # marker was handed to the wrong ball or a gap badly filled
    step = np.linalg.norm(np.diff(truth.p_world, axis=0), axis=2)
    assert step.max() < 0.02
    # the README's four spells of 0.07-0.29 s without a ball, and its ghosts left out
    unseen = (~truth.measured).sum(axis=0)
    assert sorted(unseen)[:3] == [0, 0, 0] and 0.07 * 300 * 2 <= unseen.sum() <= 0.29 * 300 * 4
    ghosts = len(p) - truth.measured.sum()
    assert 30 <= ghosts <= 5 * 12 * 3  # 30 frames with a 6th marker, each a ghost


def test_the_observations_as_the_issue_prepares_them(recording):
    frame, p, truth = recording
    obs = observations(truth, frame, p, seed=0)
    assert len(obs.times) == 480
    balls = (obs.truth_id >= 0).sum()
    assert abs(balls / truth.measured[::5].sum() - 0.9) < 0.02  # 10% dropped
    clutter = (obs.truth_id < 0).sum()
    assert 400 < clutter < 560  # a Poisson(1) point a frame, and the ghosts
    detected = obs.truth_id >= 0
    k = np.searchsorted(obs.times, obs.t_s[detected])
    noise = obs.p_world[detected] - obs.truth[k, obs.truth_id[detected]]
    assert abs(noise.std() - 0.005) < 0.0005


@pytest.fixture(scope="module")
def scores(recording):
    """Per seed, (fgphys's, Stone Soup's) GospaSummary: fgphys associates by physics and
    smooths each ball with cv (its gaps bridged by free flight); Stone Soup's tracker is
    the configuration tuned on the truth."""
    pytest.importorskip("stonesoup")
    from fgphys.estimate.objects import smooth_objects
    from fgphys.io.observations import Observations
    from fgphys.io.scene import load_scene
    from fgphys.study.gospa import Track, score_tracks
    from tests.fgphys.helpers import stonesoup_peer

    PEER = stonesoup_peer()

    frame, p, truth = recording
    scene = load_scene(Path(__file__).resolve().parents[3] / "examples" / "juggling.toml")
    out = {}
    for seed in (0, 1):
        obs = observations(truth, frame, p, seed=seed)
        result = smooth_objects(Observations(obs.t_s, obs.p_world, np.ones(len(obs.t_s))),
                                scene, "cv", 5)
        tracks = [Track(o.id, o.estimate.t_s, o.estimate.p_world) for o in result.objects]
        out[seed] = (score_tracks(obs.times, obs.truth, tracks),
                     score_tracks(obs.times, obs.truth,
                                  PEER.run_stonesoup(obs.t_s, obs.p_world,
                                                     PEER.BEST_ON_TRUTH)))
    return out


@pytest.mark.slow
def test_physics_beats_stone_soup_on_the_real_juggler(scores):
    """A lower mean GOSPA and no more identity switches than the tuned peer, on each seed
    (measured: 12.2 and 13.6 mm, 0 switches, against 17.6 and 17.5 mm, 4 switches)."""
    for seed, (ours, peer) in scores.items():
        assert ours.mean_gospa_m < 0.85 * peer.mean_gospa_m, seed
        assert ours.identity_switches <= peer.identity_switches, seed
        assert ours.identity_switches == 0, seed


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 23's goal, not met: 0.70-0.78x of Stone Soup's "
                   "GOSPA (docs/accuracy.md: the truth itself is no parabola to better than "
                   "1-2.5 mm, and a hand's motion is cv's)")
def test_the_issue_goal_half_of_stone_soups_gospa(scores):
    for seed, (ours, peer) in scores.items():
        assert ours.mean_gospa_m <= 0.5 * peer.mean_gospa_m, seed

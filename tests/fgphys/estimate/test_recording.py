"""A whole recording with a hand in it, smoothed segment by segment
(fgphys.estimate.recording, `[estimator] held_model`)."""

import dataclasses

import numpy as np
import pytest

from fgphys.errors import InputError
from fgphys.estimate.models import MODELS
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene, parse_scene
from fgphys.io.settings import EstimatorSettings
from tests.fgphys.estimate.recording_case import RADIUS, throw_recording
from tests.fgphys.helpers import run

SIGMA = 0.0005


def _scene(held_model="cv", **settings) -> Scene:
    return Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=RADIUS, mass=0.1,
                 restitution=0.3,
                 estimator=EstimatorSettings(held_model=held_model, **settings))


def _obs(rec) -> Observations:
    return Observations(t_s=rec.t_s, p_world=rec.p_obs, score=np.ones(len(rec.t_s)))


@pytest.fixture(scope="module")
def recording():
    rec = throw_recording(seed=7, sigma_m=SIGMA, rate_hz=100.0)
    return rec, smooth(_obs(rec), _scene(), "bounce-local")


def test_the_segments_are_said_and_cover_the_recording(recording):
    rec, result = recording
    kinds = [s.kind for s in result.segments]
    assert kinds == ["held", "flight", "floor", "held"]
    assert [s.model for s in result.segments] == ["cv", "bounce-local", "bounce-local", "cv"]
    assert result.segments[1].t_start_s == pytest.approx(rec.t_s[rec.release], abs=0.035)
    assert sum(s.times for s in result.segments) == len(rec.t_s)
    assert sum("segment flight" in note for note in result.notes) == 1
    np.testing.assert_array_equal(result.t_s, rec.t_s)
    used = result.chosen_row >= 0
    np.testing.assert_array_equal(rec.t_s[result.chosen_row[used]], result.t_s[used])


def test_the_physics_beats_the_raw_observations_in_flight(recording):
    rec, result = recording
    flight = slice(rec.release + 3, rec.settle - 3)
    err = np.linalg.norm(result.p_world[flight] - rec.p_true[flight], axis=1)
    raw = np.linalg.norm(rec.p_obs[flight] - rec.p_true[flight], axis=1)
    # the raw error's RMS is sqrt(3) sigma; six states' worth of a flight of ~110 times is
    # far below it: half of it is a loose bound
    assert np.sqrt(np.mean(err ** 2)) < 0.5 * np.sqrt(np.mean(raw ** 2))


def test_the_same_input_gives_the_same_output(recording):
    rec, result = recording
    again = smooth(_obs(rec), _scene(), "bounce-local")
    np.testing.assert_array_equal(again.p_world, result.p_world)


def test_two_processes_give_the_same_bits_as_one(recording):
    rec, result = recording
    spread = smooth(_obs(rec), _scene(), "bounce-local", covariances=False, jobs=2)
    for name in ("p_world", "v_world", "inlier", "chosen_row"):
        np.testing.assert_array_equal(getattr(spread, name), getattr(result, name))
    assert spread.notes == result.notes and spread.segments == result.segments


def test_held_model_none_keeps_the_hand_observations_as_they_are():
    rec = throw_recording(seed=8, sigma_m=SIGMA, rate_hz=100.0)
    result = smooth(_obs(rec), _scene("none"), "bounce-local")
    held = result.segments[0]
    assert held.kind == "held" and held.model == "none"
    n = held.times
    np.testing.assert_array_equal(result.p_world[:n], rec.p_obs[:n])


def test_a_model_without_physics_or_a_world_without_gravity_cannot_cut_a_recording():
    rec = throw_recording(seed=9, sigma_m=SIGMA, rate_hz=60.0)
    with pytest.raises(InputError, match="no physics"):
        smooth(_obs(rec), _scene(), "cv")
    weightless = dataclasses.replace(_scene(), gravity=(0.0, 0.0, 0.0))
    with pytest.raises(InputError, match="without gravity"):
        smooth(_obs(rec), weightless, "ballistic")


def test_exact_positions_are_cut_at_the_exact_release():
    rec = throw_recording(seed=7, sigma_m=0.0, rate_hz=100.0)
    result = smooth(_obs(rec), _scene(), "bounce-local")
    assert [s.kind for s in result.segments] == ["held", "flight", "floor", "held"]
    assert result.segments[1].t_start_s == pytest.approx(rec.t_s[rec.release])


def test_an_unknown_held_model_is_refused_in_the_scene():
    with pytest.raises(InputError, match="held_model"):
        parse_scene({"world": {"gravity": [0.0, -9.81]}, "estimator": {"held_model": "rts"}})


def test_the_command_line_says_the_segments(tmp_path):
    rec = throw_recording(seed=10, sigma_m=SIGMA, rate_hz=60.0)
    obs = tmp_path / "obs.csv"
    obs.write_text("t,x,y,z\n" + "".join(",".join(repr(float(v)) for v in (t, *p)) + "\n"
                                          for t, p in zip(rec.t_s, rec.p_obs)))
    scene = tmp_path / "scene.toml"
    scene.write_text("[world]\ngravity = [0.0, 0.0, -9.81]\nfloor_height = 0.0\n"
                     f"[ball]\nradius = {RADIUS}\nrestitution = 0.3\n"
                     "[estimator]\nheld_model = \"cv\"\n")
    done = run("smooth", obs, "--config", scene, "--model", "bounce-local",
               "--out", tmp_path / "est.csv")
    assert done.returncode == 0, done.stderr
    assert "segment flight t" in done.stderr and "segment held t 0-" in done.stderr
    rows = (tmp_path / "est.csv").read_text().splitlines()
    assert rows[0] == "t,x,y,z,sd_x,sd_y,sd_z,vx,vy,vz,inlier" and len(rows) == len(rec.t_s) + 1
    bad = tmp_path / "bad.toml"
    bad.write_text(scene.read_text().replace('"cv"', '"kalman"'))
    done = run("smooth", obs, "--config", bad, "--model", "bounce-local",
               "--out", tmp_path / "never.csv")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "never.csv").exists()
    done = run("smooth", obs, "--config", scene, "--model", "bounce-local",
               "--out", tmp_path / "never.csv", "--jobs", "0")
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "fgphys: --jobs: 0 is not a number of processes (at least 1)"]
    assert not (tmp_path / "never.csv").exists()


def test_settings_default_to_no_segmentation():
    assert EstimatorSettings().held_model is None
    assert dataclasses.replace(EstimatorSettings(), held_model="cd").held_model == "cd"


def test_the_hand_is_followed_through_its_push_and_a_wild_point_is_rejected():
    rec = throw_recording(seed=7, sigma_m=SIGMA, rate_hz=100.0)
    p_obs = rec.p_obs.copy()
    p_obs[20] += [0.0, 0.0, 0.3]  # a wild point while the ball is held still
    obs = Observations(t_s=rec.t_s, p_world=p_obs, score=np.ones(len(rec.t_s)))
    result = smooth(obs, _scene(), "bounce-local")
    held = result.segments[0]
    assert held.kind == "held"
    n = held.times
    err = np.linalg.norm(result.p_world[:n] - rec.p_true[:n], axis=1)
    # the push ends the held segment: a fallback that gave up on its fast end (a gate or a
    # robust kernel against a process noise fitted to the still part) is centimetres off
    # there; one that keeps each observation is within a few sigma of it
    assert err[-1] < 4 * SIGMA and np.sqrt(np.mean(err ** 2)) < 2 * SIGMA
    assert result.inlier[20] == 0.0 and np.sum(result.inlier[:n] == 0.0) == 1


def test_no_flight_spans_a_tracking_gap_that_free_fall_cannot_bridge():
    rec = throw_recording(seed=11, sigma_m=SIGMA, rate_hz=100.0)
    # the same throw twice, the ball carried back unseen for a second in between
    t_s = np.concatenate([rec.t_s, rec.t_s + rec.t_s[-1] + 1.0])
    p_obs = np.concatenate([rec.p_obs, rec.p_obs])
    result = smooth(Observations(t_s=t_s, p_world=p_obs, score=np.ones(len(t_s))), _scene(),
                    "bounce-local")
    assert [s.kind for s in result.segments] == ["held", "flight", "floor", "held"] * 2
    flights = [s for s in result.segments if s.kind == "flight"]
    for s, start in zip(flights, (0.0, rec.t_s[-1] + 1.0)):
        assert s.landing_s == pytest.approx(start + rec.t_s[rec.landing], abs=0.02)


def test_a_2d_recording_is_cut_the_same_way():
    rec = throw_recording(seed=3, sigma_m=SIGMA, rate_hz=100.0)
    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, radius=RADIUS, mass=0.1,
                  restitution=0.3, estimator=EstimatorSettings(held_model="cv"))
    obs = Observations(t_s=rec.t_s, p_world=rec.p_obs[:, [0, 2]], score=np.ones(len(rec.t_s)))
    result = smooth(obs, scene, "bounce-local")
    assert [s.kind for s in result.segments] == ["held", "flight", "floor", "held"]
    assert result.segments[1].landing_s == pytest.approx(rec.t_s[rec.landing], abs=0.02)


@pytest.mark.parametrize("model", [name for name, spec in MODELS.items() if spec.physical])
def test_every_physical_model_smooths_the_flight_between_the_holds(model):
    rec = throw_recording(seed=7, sigma_m=SIGMA, rate_hz=100.0)
    result = smooth(_obs(rec), _scene(), model)
    kinds = [s.kind for s in result.segments]
    # without a floor (ballistic) the roll is no motion of the model's: held
    expected = ["held", "flight", "floor", "held"] if MODELS[model].floor else \
        ["held", "flight", "held"]
    assert kinds == expected
    assert result.segments[1].model == model
    flight = slice(rec.release + 3, rec.landing - 3)
    err = np.linalg.norm(result.p_world[flight] - rec.p_true[flight], axis=1)
    # the raw error's RMS is sqrt(3) sigma; a physical trajectory through ~85 times is far
    # below it (as above: half of it is a loose bound)
    assert np.sqrt(np.mean(err ** 2)) < 0.5 * np.sqrt(3.0) * SIGMA

"""The video front end end to end on rendered videos (hold-out seeds) and the real throw:
every frame gets an estimate; the best physics model within 4 px of the labels where the
ball bounces; on the tilted roll, better than a constant-velocity RTS smoother tuned to its
best by an oracle; the real flight a parabola with its apex near frame 26."""

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from fgphys.study.baselines import first_candidate, tuned_cv_rts
from fgphys.errors import InputError
from fgphys.io.scene import load_scene
from fgphys.study.render import paper_sequence
from fgphys.video.reading import detect_video
from fgphys.video.track import planar_camera, to_observations, track
from tests.fgphys.conftest import HOLDOUT_SEED
from tests.fgphys.helpers import real_recording

ROOT = Path(__file__).resolve().parents[3]
BOUNCE_MODELS = ("bounce-local", "bounce-global")
# The contract: the best physics model within this of the labels (RMS over all frames,
# hidden ones included) on the bouncing sequences.
BOUNCE_BOUND_PX = 4.0


def _rms_px(result, truth):
    return float(np.sqrt(np.mean(np.sum((result.uv_px - truth.uv_px) ** 2, axis=1))))


def _oracle_rts_px(result, truth):
    """RMS (px) of the constant-velocity RTS smoother on the first candidates, its noise
    tuned by an oracle to its best against the labels."""
    camera = result.camera
    times, z = first_candidate(result.observations.t_s, result.observations.p_world)
    error = lambda p: float(np.sqrt(np.mean(np.sum((camera.to_px(p) - truth.uv_px) ** 2, axis=1))))
    rts, _, _ = tuned_cv_rts(times, z, 1.0 / camera.px_per_m, error)
    return error(rts)


def test_every_frame_gets_a_row_and_the_observations_follow_the_detections(rendered):
    seq = rendered("b", frames=40)
    scene = load_scene(seq.scene)
    detections = detect_video(seq.video, scene.track.first_bbox)
    assert detections.n_frames == 40 and detections.frame_size == (640, 480)
    assert set(detections.frame) == set(range(40))
    camera, notes = planar_camera(scene, detections)
    assert notes == () and camera.fps == 30.0
    obs = to_observations(detections, camera)
    np.testing.assert_allclose(obs.t_s, detections.frame / 30.0)
    hidden_frames = np.flatnonzero(seq.truth.visible == 0.0)
    assert len(hidden_frames) and np.all(np.isnan(obs.p_world[np.isin(obs.frame, hidden_frames), 0]))
    assert np.all((obs.score > 0) & (obs.score <= 1))
    result = track(seq.video, scene, "bounce-local")
    assert result.uv_px.shape == (40, 2) and np.all(np.isfinite(result.uv_px))
    assert np.all(np.isnan(result.estimate.inlier[hidden_frames]))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["a", "b", "d"])
def test_bouncing_best_physics_model_within_4_px(rendered, name):
    seq = rendered(name, frames=60)
    scene = load_scene(seq.scene)
    results = {m: track(seq.video, scene, m) for m in BOUNCE_MODELS}
    errors = {m: _rms_px(r, seq.truth) for m, r in results.items()}
    assert min(errors.values()) < BOUNCE_BOUND_PX, errors
    # the render's physics is the scene's: nothing for `detect` to find
    assert results["bounce-global"].estimate.parameters == ()


@pytest.mark.slow
def test_tilted_roll_beats_the_oracle_tuned_cv_rts(rendered):
    """The paper's finding holds for the paper's estimator (nothing detected): on a floor
    tilted against the model's level one, constant velocity is the best model here, not
    the bounce models."""
    seq = rendered("c", frames=60)
    scene = load_scene(seq.scene)
    scene = dataclasses.replace(scene, estimator=dataclasses.replace(scene.estimator, detect=()))
    errors = {m: _rms_px(track(seq.video, scene, m), seq.truth) for m in ("cv",) + BOUNCE_MODELS}
    oracle = _oracle_rts_px(track(seq.video, scene, "cv"), seq.truth)
    assert min(errors.values()) < oracle, (errors, oracle)
    assert errors["cv"] < min(errors[m] for m in BOUNCE_MODELS), errors


@pytest.mark.slow
def test_tilted_roll_with_the_tilt_estimated_beats_the_oracle_tuned_cv_rts(rendered):
    """Issue 10: the floor estimated, bounce-global follows the roll behind the box better
    than the constant-velocity RTS smoother at its oracle-tuned best (the level floor's
    model is 7 px off), and finds the render's tilt (the ball rolls without slipping, as
    the default `[ball] inertia` has it). The floor's height is estimated with its tilt:
    the model's floor turns about the point under the origin, the render's about another,
    and a ball rolling on the floor (as RANSAC's rolling guess and the solve keep it) is
    held to it."""
    seq = rendered("c", frames=60)
    scene = load_scene(seq.scene)
    scene = dataclasses.replace(scene, estimator=dataclasses.replace(
        scene.estimator, estimate=("floor_tilt", "floor_height")))
    result = track(seq.video, scene, "bounce-global")
    assert _rms_px(result, seq.truth) < _oracle_rts_px(result, seq.truth)
    tilt = {p.name: p.value for p in result.estimate.parameters}["floor_tilt"][0]
    true_tilt = np.radians(paper_sequence("c", HOLDOUT_SEED, 60).floor_tilt_deg)
    assert abs(tilt - true_tilt) < 0.1 * abs(true_tilt)


@pytest.mark.slow
def test_tilted_roll_finds_the_tilt_the_scene_does_not_give(rendered):
    """The rendered scene says the floor is level; bounce-global's test of the floor
    (`[estimator] detect`) finds it tilted, estimates tilt and height, and then beats the
    oracle-tuned RTS as when told to estimate the tilt."""
    seq = rendered("c", frames=60)
    scene = load_scene(seq.scene)
    assert scene.floor_tilt == () and scene.estimator.estimate == ()
    result = track(seq.video, scene, "bounce-global")
    found = {p.name: p.value for p in result.estimate.parameters}
    assert set(found) == {"floor_tilt", "floor_height"}
    true_tilt = np.radians(paper_sequence("c", HOLDOUT_SEED, 60).floor_tilt_deg)
    assert abs(found["floor_tilt"][0] - true_tilt) < 0.1 * abs(true_tilt)
    assert _rms_px(result, seq.truth) < _oracle_rts_px(result, seq.truth)


def test_scale_from_the_ball_when_px_per_m_is_missing(rendered):
    seq = rendered("b", frames=40)
    scene = load_scene(seq.scene)
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, px_per_m=None))
    detections = detect_video(seq.video, scene.track.first_bbox)
    camera, notes = planar_camera(scene, detections)
    assert camera.px_per_m == pytest.approx(200.0, rel=0.08)
    assert len(notes) == 1 and "px_per_m not given" in notes[0] and "ball.radius" in notes[0]


def test_the_model_box_may_be_on_a_later_frame(rendered):
    seq = rendered("b", frames=40)
    later = 10
    u, v = seq.truth.uv_px[later]
    r = 1.4 * 20.0  # a loose box: 1.4 radii of the 20 px ball each side
    box = [int(u - r), int(v - r), int(2 * r), int(2 * r)]
    detections = detect_video(seq.video, box, bbox_frame=later)
    first = detections.uv_px[detections.frame == 0]
    assert np.min(np.linalg.norm(first - seq.truth.uv_px[0], axis=1)) < 1.5
    with pytest.raises(InputError, match="bbox_frame: 99 is beyond the video's 40 frames"):
        detect_video(seq.video, box, bbox_frame=99)


@pytest.fixture(scope="module")
def real_throw():
    """The shipped scene's track of the real throw (its rolling shutter estimated)."""
    scene = load_scene(ROOT / "examples" / "green-ball.toml")
    return track(real_recording("thrown-green-ball.mp4"), scene, "ballistic")


@pytest.fixture(scope="module")
def real_throw_without_its_box():
    scene = load_scene(ROOT / "examples" / "green-ball.toml")
    scene = dataclasses.replace(scene, track=dataclasses.replace(scene.track, first_bbox=None,
                                                                 bbox_frame=0))
    return track(real_recording("thrown-green-ball.mp4"), scene, "ballistic")


def test_real_throw_is_a_parabola_with_its_apex_near_frame_26(real_throw):
    result = real_throw
    v = result.uv_px[:, 1]
    flight = np.arange(22, 32)  # free flight (the README of shared/data/real)
    detected = result.estimate.chosen_row[flight]
    assert np.all(detected >= 0)  # the ball is found in every frame of its flight
    assert any("estimated from gravity" in note for note in result.notes)
    z_v = result.detections.uv_px[detected][:, 1]
    a, b, c = np.polyfit(flight, z_v, 2)
    apex = -b / (2 * a)
    assert 25.5 < apex < 27.5
    assert abs(int(np.argmin(v)) - 26) <= 1  # the estimate's own apex, over all 60 frames
    # the detections follow a parabola to within the blur of a 50 px/frame streak
    assert np.sqrt(np.mean((np.polyval([a, b, c], flight) - z_v) ** 2)) < 4.0
    # and the estimate follows the detections
    assert np.sqrt(np.mean((v[flight] - z_v) ** 2)) < 4.0
    assert a > 0  # image v grows downwards: the ball decelerates up, accelerates down


# Free flight: the README's frames 22-32, and what the frames show: the hand is still in view
# below the ball at 18, and at 36 it reaches it (the detection there 14 px above free fall,
# where every other frame's is within 2 px)
FREE_FLIGHT = slice(18, 36)


def _rms_against(result, labels: Path) -> float:
    rows = list(csv.DictReader(open(labels)))
    frame = np.array([int(r["frame"]) for r in rows])
    uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    return float(np.sqrt(np.mean(np.sum((result.uv_px[frame] - uv) ** 2, axis=1))))


def _labels_readout_s(labels: Path, height_px: int = 720) -> tuple[float, float]:
    """The rolling shutter's readout that makes the labels' v a parabola in time, and its
    sd (least squares, from the residuals): a measure that shares nothing with the track."""
    rows = list(csv.DictReader(open(labels)))
    t = np.array([float(r["t"]) for r in rows])
    v = np.array([float(r["v"]) for r in rows])
    t = t - t.mean()
    fit = least_squares(lambda p: np.polyval(p[:3], t + p[3] * (v / height_px - 0.5)) - v,
                        [*np.polyfit(t, v, 2), 0.0])
    variance = np.sum(fit.fun ** 2) / (len(v) - 4)
    return float(fit.x[3]), float(np.sqrt(variance * np.linalg.inv(fit.jac.T @ fit.jac)[3, 3]))


@pytest.mark.parametrize("which", ["shipped", "without its box"])
def test_real_throw_every_free_flight_frame_an_inlier_within_1_5_px_of_the_labels(
        real_throw, real_throw_without_its_box, which):
    result = real_throw if which == "shipped" else real_throw_without_its_box
    if which != "shipped":
        assert any("found moving" in note for note in result.notes)
    assert np.all(result.estimate.inlier[FREE_FLIGHT] == 1.0)
    # issue 22's goal against the outline labels (scripts/label_green_ball.py)
    assert _rms_against(result, ROOT / "examples" / "green-ball.labels.csv") < 1.5


@pytest.mark.parametrize("labels", ["green-ball.labels.csv", "green-ball.labels-blurfit.csv"])
def test_real_throw_readout_agrees_with_the_labels_own(real_throw, labels):
    """The phone's rolling shutter, found from the track's likelihood, against the one that
    makes each label set a parabola: within two sd of the two together."""
    truth, truth_sd = _labels_readout_s(ROOT / "examples" / labels)
    readout = real_throw.readout
    assert readout.estimated and 0.0 < readout.sd_s < 0.003
    assert abs(readout.s - truth) < 2.0 * np.hypot(readout.sd_s, truth_sd)
    assert any("rolling shutter" in note for note in real_throw.notes)


@pytest.mark.xfail(strict=True, reason="issue 22: against the motion-blur model's labels the "
                   "estimate is 2.0 px RMS off, 1.5 px of it across the flight: the two label "
                   "sets differ by 1.4 px where the ball's lit side meets the wall")
def test_real_throw_within_1_5_px_of_the_blur_model_labels_too(real_throw_without_its_box):
    assert _rms_against(real_throw_without_its_box,
                        ROOT / "examples" / "green-ball.labels-blurfit.csv") < 1.5


def test_a_global_shutter_clip_is_found_to_read_its_rows_at_once():
    """examples/bounce2d.mp4 is rendered: every row of a frame at its time. Its readout
    estimated is 0 (the profile of cost and noise log-determinants found 5.2 +- 0.5 ms here,
    its process noise jumping between readouts), and the track the one without it."""
    scene = load_scene(ROOT / "examples" / "bounce2d.toml")
    video = ROOT / "examples" / "bounce2d.mp4"
    shuttered = dataclasses.replace(scene, camera=dataclasses.replace(
        scene.camera, readout_estimated=True))
    result = track(video, shuttered, "bounce-local")
    readout = result.readout
    assert readout.estimated and readout.s < (3.0 * readout.sd_s if readout.s > 0 else 1e-12)
    without = track(video, scene, "bounce-local")
    assert np.max(np.abs(result.uv_px - without.uv_px)) < 0.05


def test_video_scene_thresholds_in_ball_radii_and_the_papers_weights_from_the_camera():
    from fgphys.video.camera import PlanarCamera
    from fgphys.io.scene import parse_scene
    from fgphys.video.track import RANSAC_THRESHOLD_RADII, video_scene

    camera = PlanarCamera(250.0, (0.0, 480.0), 25.0)
    plain = video_scene(parse_scene({"world": {"gravity": [0.0, -9.81]}}), camera, 20.0)
    assert plain.estimator.ransac_threshold == pytest.approx(RANSAC_THRESHOLD_RADII * 20.0 / 250.0)
    assert plain.estimator.k1 is None  # adaptive dynamics noise: no paper weights
    paper = video_scene(parse_scene({"world": {"gravity": [0.0, -9.81]}, "estimator": {
        "dynamics_noise": "paper", "ransac_threshold": 0.3}}), camera, 20.0)
    assert paper.estimator.ransac_threshold == 0.3  # the scene's own wins
    assert paper.estimator.k1 == pytest.approx(250.0 ** 2)
    assert paper.estimator.k2 == pytest.approx(250.0 ** 2 * (0.5 * 25.0) ** 2)


def test_any_container_opencv_reads(rendered, tmp_path):
    import cv2

    from fgphys.video.reading import frames

    seq = rendered("b", frames=40)
    avi = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for frame in frames(seq.video):
        writer.write(frame)
    writer.release()
    scene = load_scene(seq.scene)
    mp4, mjpg = (track(path, scene, "bounce-global") for path in (seq.video, avi))
    assert mjpg.detections.n_frames == 40
    assert np.max(np.abs(mjpg.uv_px - mp4.uv_px)) < 1.0


def test_without_px_per_m_a_physical_model_estimates_the_scale_from_gravity(rendered):
    seq = rendered("b", frames=40)
    scene = load_scene(seq.scene)
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, px_per_m=None))
    result = track(seq.video, scene, "bounce-global")
    (scale,) = [p for p in result.estimate.parameters if p.name == "px_per_m"]
    # the rendered truth is 200 px/m: within 4 of the estimate's own sigmas
    assert abs(scale.value[0] - 200.0) < 4.0 * scale.sigma[0], scale
    assert result.camera.px_per_m == scale.value[0]
    assert "estimated from gravity" in result.notes[0]
    # a model without gravity cannot: it keeps the ball's ratio, and says so
    plain = track(seq.video, scene, "cv")
    assert plain.estimate.parameters == () and "estimated" not in plain.notes[0]
    assert plain.camera.px_per_m == pytest.approx(200.0, rel=0.08)


@pytest.mark.parametrize("model", ["bounce-global", "bounce-local"])
@pytest.mark.parametrize("name", ["a", "b"])
def test_a_wrong_damping_is_found_and_never_worse_than_the_detections(rendered, name, model):
    """Issue 22: clean detections and a linear damping of 0.2/s in the scene that the ball
    does not have: `bounce-global` tests the damping (`[estimator] detect`), finds it, and
    is no further from the truth than the detections (before: 2.7 and 2.9 px against 0.7
    and 0.5); `bounce-local`, which had failed on "b" (RANSAC: no trajectory), asks its
    global twin there."""
    seq = rendered(name, frames=60)
    scene = load_scene(seq.scene)
    assert scene.linear_damping == 0.0
    result = track(seq.video, dataclasses.replace(scene, linear_damping=0.2), model)
    if model == "bounce-global":
        found = {p.name: p for p in result.estimate.parameters}
        assert found["linear_damping"].value[0] < 3.0 * found["linear_damping"].sigma[0] + 1e-3
    k = np.flatnonzero((result.estimate.chosen_row >= 0) & (seq.truth.visible > 0.99))
    detections = result.detections.uv_px[result.estimate.chosen_row[k]]
    err_detections = np.sqrt(np.mean(np.sum((detections - seq.truth.uv_px[k]) ** 2, axis=1)))
    err_estimate = np.sqrt(np.mean(np.sum((result.uv_px[k] - seq.truth.uv_px[k]) ** 2, axis=1)))
    assert err_estimate <= err_detections, (err_estimate, err_detections)


@pytest.mark.parametrize("factor", [0.8, 1.2])
@pytest.mark.parametrize("model", ["bounce-global", "bounce-local"])
@pytest.mark.parametrize("name", ["a", "b"])
def test_a_wrong_restitution_is_found_and_never_worse_than_the_detections(rendered, name,
                                                                           model, factor):
    """Issue 22: clean detections and the scene's restitution 20% low or high;
    `bounce-global` tests the restitution (`[estimator] detect`), finds it, and is no
    further from the truth than the detections it used (before, 20% low: 19 and 41 px
    against 1 px detections). `bounce-local` asks its global twin and uses the restitution
    found, and says so: 20% low it had kept one bounce and rejected the rest (19 and 33
    px); 20% high its process noise had taken each bounce's misfit, keeping every time
    (0.79 and 0.56 px against the detections' 0.69 and 0.53)."""
    seq = rendered(name, frames=60)
    scene = load_scene(seq.scene)
    wrong = dataclasses.replace(scene, restitution=min(factor * scene.restitution, 1.0))
    result = track(seq.video, wrong, model)
    if model == "bounce-global":
        found = {p.name: p for p in result.estimate.parameters}
        assert "restitution" in found
        value, sigma = found["restitution"].value[0], found["restitution"].sigma[0]
        assert abs(value - scene.restitution) < 4.0 * sigma, found["restitution"]
    else:
        note, = [n for n in result.estimate.notes if "used its estimate" in n]
        assert "restitution" in note
    k = np.flatnonzero((result.estimate.chosen_row >= 0) & (seq.truth.visible > 0.99))
    detections = result.detections.uv_px[result.estimate.chosen_row[k]]
    err_detections = np.sqrt(np.mean(np.sum((detections - seq.truth.uv_px[k]) ** 2, axis=1)))
    err_estimate = np.sqrt(np.mean(np.sum((result.uv_px[k] - seq.truth.uv_px[k]) ** 2, axis=1)))
    assert err_estimate <= err_detections, (err_estimate, err_detections)

import numpy as np
import pytest
from rerun.chunk import RrdReader

from fgphys.rerun_log import RunLog
from fgphys.estimate.smoother import smooth
from tests.fgphys.helpers import paper_case


def _read(path):
    out = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        out.setdefault(chunk.entity_path, []).append((chunk.timeline_names, batch))
    return out


def _points(batches):
    (_, batch), = batches
    column = [n for n in batch.schema.names if n.endswith(":positions")][0]
    return sum(len(row) for row in batch.column(column).to_pylist())


def test_log_holds_observations_inliers_outliers_and_the_estimate(tmp_path):
    scene, truth, obs, outlier, _ = paper_case(13, outlier_rate=0.2)
    result = smooth(obs, scene, "bounce-global")
    log = RunLog(tmp_path / "run.rrd", 3)
    log.log_observations(obs)
    log.log_truth(truth.p_world)
    log.log_estimate(obs, result)
    log.close()
    entities = _read(tmp_path / "run.rrd")
    assert _points(entities["/world/observations/all"]) == int(obs.observed.sum())
    inliers = int((result.inlier == 1.0).sum())
    assert _points(entities["/world/bounce-global/inliers"]) == inliers
    assert _points(entities["/world/bounce-global/outliers"]) == int(obs.observed.sum()) - inliers
    assert "/world/truth" in entities and "/world/bounce-global/estimate" in entities
    timelines, batch = entities["/world/bounce-global/position"][0]
    assert {"frame", "time"} <= set(timelines)
    assert sorted(batch.column("frame").to_pylist()) == list(range(len(result.t_s)))
    assert len(entities["/plots/bounce-global/cost"][0][1]) == len(result.costs)


def test_a_simulator_run_logs_its_simulations_per_linearisation(tmp_path):
    scene, _, obs, _, _ = paper_case(14, outlier_rate=0.1)
    with RunLog(tmp_path / "run.rrd", 3) as log:
        log.log_estimate(obs, smooth(obs, scene, "bullet-global"))
        log.log_estimate(obs, smooth(obs, scene, "bounce-global"))
    entities = _read(tmp_path / "run.rrd")
    (_, batch), = entities["/plots/bullet-global/simulations_per_linearization"]
    text = [c for c in batch.schema.names if c.endswith(":text")][0]
    assert batch.column(text).to_pylist()[0][0].startswith("13 simulations per linearisation")
    assert "/plots/bounce-global/simulations_per_linearization" not in entities


def test_a_recording_logs_its_segments(tmp_path):
    from tests.fgphys.estimate.recording_case import throw_recording
    from tests.fgphys.estimate.test_recording import _obs, _scene

    rec = throw_recording(seed=12, sigma_m=0.0005, rate_hz=60.0)
    obs = _obs(rec)
    result = smooth(obs, _scene(), "bounce-local", covariances=True)
    with RunLog(tmp_path / "run.rrd", 3) as log:
        log.log_estimate(obs, result)
    (_, batch), = _read(tmp_path / "run.rrd")["/plots/bounce-local/segments"]
    text = [c for c in batch.schema.names if c.endswith(":text")][0]
    lines = batch.column(text).to_pylist()[0][0].splitlines()
    assert lines == [s.describe() for s in result.segments] and len(lines) == 4


def test_abandoned_log_leaves_no_file(tmp_path):
    log = RunLog(tmp_path / "run.rrd", 3)
    log.abandon()
    assert list(tmp_path.iterdir()) == []


def test_blueprint_is_in_the_file(tmp_path):
    log = RunLog(tmp_path / "run.rrd", 2)
    log.close()
    assert RrdReader(str(tmp_path / "run.rrd")).blueprints()


def test_uncertainty_ellipsoids_follow_the_covariance(tmp_path):
    scene, truth, obs, _, _ = paper_case(14, outlier_rate=0.0)
    result = smooth(obs, scene, "bounce-global", covariances=True)
    log = RunLog(tmp_path / "run.rrd", 3)
    log.log_estimate(obs, result)
    log.close()
    (_, batch), = _read(tmp_path / "run.rrd")["/world/bounce-global/uncertainty"]
    half = np.array(batch.column("Ellipsoids3D:half_sizes").to_pylist()[5][0])
    expected = 2.0 * np.sqrt(np.linalg.eigvalsh(result.covariance[5][:3, :3]))
    np.testing.assert_allclose(np.sort(half), np.sort(expected), rtol=1e-5)


def test_track_log_holds_a_subsample_of_frames_and_pixel_space_drawings(rendered, tmp_path):
    from fgphys.rerun_log import MAX_VIDEO_FRAMES
    from fgphys.io.scene import load_scene
    from fgphys.video.track import track

    seq = rendered("b", frames=40)
    result = track(seq.video, load_scene(seq.scene), "bounce-local", covariances=True)
    with RunLog(tmp_path / "run.rrd", 2, focus=("bounce-local",)) as log:
        log.log_track(seq.video, result)
    entities = _read(tmp_path / "run.rrd")
    frames = sum(len(batch) for _, batch in entities["/video/frame"])
    assert 0 < frames <= MAX_VIDEO_FRAMES
    (_, strip), = entities["/video/bounce-local/estimate"]
    column = [n for n in strip.schema.names if n.endswith(":strips")][0]
    points = np.array(strip.column(column).to_pylist()[0][0])
    np.testing.assert_allclose(points, result.uv_px + 0.5, atol=1e-4)  # rerun's pixel centres
    positions = sum(len(batch) for _, batch in entities["/video/bounce-local/position"])
    assert positions == 40 and "/video/bounce-local/uncertainty" in entities
    chosen = sum(len(row) for _, batch in entities["/video/detections/chosen"]
                 for row in batch.column([n for n in batch.schema.names
                                          if n.endswith(":positions")][0]).to_pylist())
    assert chosen == int((result.estimate.inlier == 1.0).sum())
    assert "/world/bounce-local/estimate" in entities  # the world view as for smooth
    assert RrdReader(str(tmp_path / "run.rrd")).blueprints()
    from fgphys.io.inspect_log import summarize

    # frame times of 1/30 s have no exact microsecond timedelta: read as nanoseconds
    assert summarize(tmp_path / "run.rrd").timelines["time"] == pytest.approx((0.0, 39 / 30))


def test_a_pose_run_logs_its_orientation_at_every_time(tmp_path):
    from tests.fgphys.helpers import pose_case

    scene, _, _, _, obs, _ = pose_case(31, turns_per_s=1.0, seconds=1.0)
    result = smooth(obs, scene, "bounce-global")
    with RunLog(tmp_path / "run.rrd", 3) as log:
        log.log_estimate(obs, result)
    entities = _read(tmp_path / "run.rrd")
    batches = entities["/world/bounce-global/orientation"]
    rows = []
    for _, batch in batches:
        column = [n for n in batch.schema.names if n.endswith(":quaternions")][0]
        frames = batch.column("frame").to_pylist()
        rows += [(f, q[0]) for f, q in zip(frames, batch.column(column).to_pylist())]
    assert sorted(f for f, _ in rows) == list(range(len(result.t_s)))
    for frame, xyzw in rows:  # the estimate's quaternion, w last
        w, x, y, z = result.q_world[frame]
        np.testing.assert_allclose(xyzw, [x, y, z, w], atol=1e-6)

import numpy as np
from rerun.chunk import RrdReader

from fgphys.rerun_log import RunLog
from fgphys.smoother import smooth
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

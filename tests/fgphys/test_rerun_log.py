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
    log = RunLog(tmp_path / "run.rrd")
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
    log = RunLog(tmp_path / "run.rrd")
    log.abandon()
    assert list(tmp_path.iterdir()) == []

import csv
import io
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from fgphys.cli import main
from tests.fgphys.helpers import SCENE, paper_case, run


@pytest.fixture
def files(tmp_path):
    scene, truth, obs, outlier, _ = paper_case(21)
    obs_path = tmp_path / "obs.csv"
    with open(obs_path, "w") as handle:
        handle.write("t,x,y,z\n")
        for t, p in zip(obs.t_s, obs.p_world):
            handle.write(",".join(repr(float(v)) for v in (t, *p)) + "\n")
        handle.write(f"{float(obs.t_s[-1]) + 0.1!r},,,\n")  # a time wanted but not observed
    (tmp_path / "scene.toml").write_text(SCENE)
    return tmp_path, truth, outlier


@pytest.mark.parametrize("model", ["none", "cd", "cv", "ballistic", "bounce-local", "bounce-global"])
def test_smooth_round_trip(files, model):
    tmp, truth, outlier = files
    out = tmp / f"{model}.csv"
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", model,
               "--out", out)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0]) == ["t", "x", "y", "z", "sd_x", "sd_y", "sd_z", "vx", "vy", "vz",
                             "inlier"]
    assert len(rows) == 31 and rows[-1]["inlier"] == ""
    estimate = np.array([[float(r[a]) for a in "xyz"] for r in rows[:30]])
    if model == "none":  # the observations as they are: no uncertainty to give
        assert {r[f"sd_{a}"] for r in rows for a in "xyz"} == {""}
    else:  # every row's, the extrapolated last one's wider than the last observed one's
        sd = np.array([[float(r[f"sd_{a}"]) for a in "xyz"] for r in rows])
        assert np.all(sd > 0.0) and np.all(sd[-1] > sd[29])
    if model.startswith("bounce"):
        assert np.sqrt(np.mean(np.sum((estimate - truth.p_world) ** 2, 1))) < 0.1
        flags = np.array([int(r["inlier"]) for r in rows[:30]])
        assert np.all(flags[outlier] == 0)


def _two_runs(tmp, observations: str, model: str) -> list[bytes]:
    """The estimate CSV of two runs of `smooth` on the same input."""
    outputs = []
    for i in range(2):
        out = tmp / f"est{i}.csv"
        assert run("smooth", tmp / observations, "--config", tmp / "scene.toml", "--model",
                   model, "--out", out).returncode == 0
        outputs.append(out.read_bytes())
    return outputs


def test_output_is_byte_identical_across_runs(files):
    tmp, _, _ = files
    outputs = _two_runs(tmp, "obs.csv", "bounce-local")
    assert outputs[0] == outputs[1]


def test_rrd_written_with_the_run(files):
    tmp, _, _ = files
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model",
               "bounce-global", "--out", tmp / "e.csv", "--rrd", tmp / "run.rrd")
    assert done.returncode == 0, done.stderr
    assert (tmp / "run.rrd").stat().st_size > 1000
    assert not list(tmp.glob(".*.tmp"))


BAD = [
    ("empty.csv", "", "empty file"),
    ("header.csv", "t,x,y,z\n", "no data rows"),
    ("twod.csv", "t,x,y\n0,1,2\n", "missing column 'z'"),
    ("nan.csv", "t,x,y,z\n0,1,2,nan\n", "not a finite number"),
    ("text.csv", "t,x,y,z\n0,1,2,3\n0.1,abc,2,3\n", "text.csv:3: column 'x': 'abc' is not a number"),
    ("back.csv", "t,x,y,z\n1,1,2,3\n0,1,2,3\n", "backwards"),
    ("score.csv", "t,x,y,z,score\n0,1,2,3,2\n", "outside"),
    ("garbage.csv", "\x00\x01\x02garbage", "binary"),
    ("few.csv", "t,x,y,z\n0,1,2,3\n", "needs observations at 2 or more times"),
    ("huge.csv", "t,x,y,z\n0,1,2,3\n0.1,1e300,2,3\n", "beyond"),
    ("qzero.csv", "t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0,0\n0.1,1,2,3,0,0,0,0\n",
     "qzero.csv:3: quaternion qw,qx,qy,qz has zero norm"),
    ("qnan.csv", "t,x,y,z,qw,qx,qy,qz\n0,1,2,3,nan,0,0,0\n", "qnan.csv:2: column 'qw'"),
    ("qpart.csv", "t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,,0,0\n", "qpart.csv:2: column 'qx' is empty"),
    ("qcols.csv", "t,x,y,z,qw,qx\n0,1,2,3,1,0\n", "missing qy, qz"),
    ("outliers.csv", "t,x,y,z\n" + "".join(f"{k / 10},{(k * 7919) % 13},{(k * 104729) % 11},"
                                              f"{(k * 1299709) % 7}\n" for k in range(30)),
     "RANSAC"),
]


@pytest.mark.parametrize("name, text, message", BAD, ids=[b[0] for b in BAD])
def test_bad_observations_exit_2_with_one_line(tmp_path, name, text, message):
    (tmp_path / name).write_text(text)
    (tmp_path / "scene.toml").write_text(SCENE)
    out = tmp_path / "est.csv"
    done = run("smooth", tmp_path / name, "--config", tmp_path / "scene.toml", "--model",
               "bounce-local", "--out", out)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert "Traceback" not in done.stderr
    assert not out.exists()


@pytest.mark.parametrize("scene, model, message", [
    ("[world]\ngravity = [0.0, -9.81, 0.0, 1.0]\n", "cv", "world.gravity"),
    ("[world]\ncolour = 1\n", "cv", "unknown key 'world.colour'"),
    ("[ball\n", "cv", "malformed TOML"),
    (SCENE.replace("radius = 0.5", "radius = 0.0"), "bullet-global", "radius > 0"),
    (SCENE.replace("[ball]", "[[world.box]]\ncenter = [1.0, 0.0, 0.5]\nhalf_extents = [0.1, 1.0, 0.5]\n"
                   "restitution = 1.5\n[ball]"), "bullet-local", "world.box[0].restitution"),
    (SCENE.replace("[ball]", "[[world.box]]\ncenter = [1.0, 0.0, 0.5]\nhalf_extents = [0.1, 1.0, 0.5]\n"
                   "[ball]"), "bounce-local", "need a bullet model"),
    (SCENE, "kalman", "unknown model 'kalman'"),
    ("[world]\ngravity = [0.0, 0.0, -9.81]\nfloor_height = 0.0\n", "bounce-local",
     "ball.radius: missing"),
    (SCENE + "drag = -0.1\n", "bounce-global", "ball.drag: -0.1 is negative"),
    (SCENE.replace("radius = 0.5", "radius = -0.5"), "cv", "ball.radius"),
    (SCENE + "mass = -1.0\n", "cv", "ball.mass"),
    (SCENE + "[camera]\nreadout_s = 0.02\n", "cv", "a rolling shutter is undone by fgphys track"),
    (SCENE.replace("restitution = 1.0", "restitution = 1.2"), "cv", "outside [0, 1]"),
    ("[world]\ngravity = [0.0, 0.0, -9.81]\n[estimator]\nkernel = 'bisquare'\n", "cv",
     "estimator.kernel"),
])
def test_bad_scene_or_model_exit_2(files, scene, model, message):
    tmp, _, _ = files
    (tmp / "bad.toml").write_text(scene)
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "bad.toml", "--model", model,
               "--out", tmp / "est.csv")
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp / "est.csv").exists()


def test_missing_files_and_arguments_exit_2(tmp_path):
    done = run("smooth", tmp_path / "nope.csv", "--config", tmp_path / "nope.toml", "--model",
               "cv", "--out", tmp_path / "e.csv")
    assert done.returncode == 2 and "no such file" in done.stderr
    done = run("smooth", "x.csv")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    (tmp_path / "scene.toml").write_text(TRACK_SCENE + "[track]\nfirst_bbox = [1, 1, 9, 9]\n")
    done = run("track", tmp_path / "x.mp4", "--config", tmp_path / "scene.toml", "--model", "cv",
               "--out", tmp_path / "e.csv")
    assert done.returncode == 2 and "x.mp4: no such file" in done.stderr


def test_demo_prints_every_model_and_writes_its_log_under_logs(tmp_path):
    from fgphys.estimate.models import MODEL_NAMES

    done = run("demo", "--trials", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = {line.split()[0] for line in done.stdout.splitlines()[2:] if line.strip()}
    assert set(MODEL_NAMES) | {"Cramer-Rao"} <= rows
    assert (tmp_path / "logs" / "demo.rrd").stat().st_size > 1000


def test_stream_round_trip(files):
    tmp, truth, outlier = files
    out = tmp / "stream.csv"
    done = run("stream", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model",
               "bounce-local", "--lag", "0.5", "--out", out)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0]) == ["t", "x", "y", "z", "sd_x", "sd_y", "sd_z", "vx", "vy", "vz",
                             "inlier"]
    assert len(rows) == 31 and rows[-1]["inlier"] == ""
    estimate = np.array([[float(r[a]) for a in "xyz"] for r in rows[10:30]])
    assert np.sqrt(np.mean(np.sum((estimate - truth.p_world[10:]) ** 2, 1))) < 0.2
    sd = np.array([[float(r[f"sd_{a}"]) for a in "xyz"] for r in rows[10:30]])
    assert np.all(sd > 0) and np.all(sd < 0.2)  # the noise is 0.1 m; smoothing shrinks it
    flags = np.array([r["inlier"] for r in rows[10:30]])
    assert np.all(flags[outlier[10:]] == "0")


@pytest.mark.parametrize("args, message", [
    (["--lag", "-1"], "lag"),
    (["--lag", "0.5", "--model", "bounce-global"], "locally parametrised"),
])
def test_stream_bad_arguments_exit_2(files, args, message):
    tmp, _, _ = files
    base = ["stream", tmp / "obs.csv", "--config", tmp / "scene.toml", "--out", tmp / "s.csv"]
    if "--model" not in args:
        base += ["--model", "cv"]
    done = run(*base, *args)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert not (tmp / "s.csv").exists()


def _entities(path):
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _count(batches, suffix=":positions"):
    return sum(len(row) for b in batches for n in b.schema.names if n.endswith(suffix)
               for row in b.column(n).to_pylist())


def test_smooth_log_matches_the_estimate_csv(files):
    tmp, _, _ = files
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model",
               "bounce-local", "--out", tmp / "e.csv", "--rrd", tmp / "s.rrd")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp / "e.csv")))
    inliers = sum(r["inlier"] == "1" for r in rows)
    rejected = sum(r["inlier"] == "0" for r in rows)
    log = _entities(tmp / "s.rrd")
    assert _count(log["/world/observations/all"]) == 30  # one per observed row
    assert _count(log["/world/bounce-local/inliers"]) == inliers
    assert _count(log["/world/bounce-local/outliers"]) == rejected
    frames = [f for b in log["/world/bounce-local/position"] for f in b.column("frame").to_pylist()]
    assert sorted(frames) == list(range(len(rows)))
    assert len(log["/world/bounce-local/uncertainty"][0]) == len(rows)


def test_stream_log_has_every_step(files):
    tmp, _, _ = files
    done = run("stream", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model",
               "bounce-local", "--lag", "0.5", "--out", tmp / "s.csv", "--rrd", tmp / "s.rrd")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp / "s.csv")))
    log = _entities(tmp / "s.rrd")
    assert sum(len(b) for b in log["/plots/bounce-local/step_ms"]) == len(rows)
    assert _count(log["/world/bounce-local/candidates/inlier"]) == sum(r["inlier"] == "1" for r in rows)


def test_rrd_alone_defaults_under_logs(files):
    tmp, _, _ = files
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", "cv",
               "--out", tmp / "mine.csv", "--rrd", cwd=tmp)
    assert done.returncode == 0, done.stderr
    assert (tmp / "logs" / "mine.rrd").exists() and "logs/mine.rrd" in done.stderr


@pytest.mark.parametrize("command", ["demo", "smooth", "stream"])
def test_inspect_summarises_a_log_from_each_command(files, command):
    tmp, _, _ = files
    log = tmp / f"{command}.rrd"
    common = ["--config", tmp / "scene.toml", "--model", "bounce-local"]
    args = {
        "demo": ["demo", "--trials", "1", "--rrd", log],
        "smooth": ["smooth", tmp / "obs.csv", *common, "--out", tmp / "e.csv", "--rrd", log],
        "stream": ["stream", tmp / "obs.csv", *common, "--lag", "0.5", "--out", tmp / "e.csv",
                   "--rrd", log],
    }[command]
    assert run(*args).returncode == 0
    done = run("inspect", log)
    assert done.returncode == 0, done.stderr
    assert "/world/observations/all" in done.stdout and "timeline frame: 0 to" in done.stdout
    if command != "stream":
        assert "final cost bounce-local:" in done.stdout


def test_inspect_bad_logs_exit_2(tmp_path):
    (tmp_path / "junk.rrd").write_text("not a log")
    for path in (tmp_path / "junk.rrd", tmp_path / "missing.rrd"):
        done = run("inspect", path)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
        assert "Traceback" not in done.stderr


def test_a_batch_beyond_its_limit_refuses_at_once(tmp_path):
    from fgphys.estimate.positions import MAX_BATCH_TIMES

    n = MAX_BATCH_TIMES + 1
    (tmp_path / "long.csv").write_text("t,x,y,z\n" + "".join(f"{k / 30},{k / 30},0,1\n" for k in range(n)))
    (tmp_path / "scene.toml").write_text(SCENE)
    done = run("smooth", tmp_path / "long.csv", "--config", tmp_path / "scene.toml", "--model",
               "cv", "--out", tmp_path / "e.csv")
    assert done.returncode == 2 and "fgphys stream" in done.stderr
    assert not (tmp_path / "e.csv").exists()


# -- fgphys track -----------------------------------------------------------------------
def _track_files(rendered, tmp_path, scene_text=None):
    seq = rendered("b", frames=30)
    scene = tmp_path / "scene.toml"
    scene.write_text(seq.scene.read_text() if scene_text is None else scene_text)
    return seq, scene


def test_track_round_trip(rendered, tmp_path):
    seq, scene = _track_files(rendered, tmp_path)
    outputs = []
    for i in range(2):
        out = tmp_path / f"est{i}.csv"
        done = run("track", seq.video, "--config", scene, "--model", "bounce-local", "--out", out,
                   "--rrd", tmp_path / f"run{i}.rrd")
        assert done.returncode == 0, done.stderr
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1]  # same video and scene, same bytes
    rows = list(csv.DictReader(open(tmp_path / "est0.csv")))
    assert list(rows[0]) == ["frame", "t", "u", "v", "sd_u", "sd_v", "x", "y", "sd_x", "sd_y",
                             "vx", "vy", "inlier"]
    assert [int(r["frame"]) for r in rows] == list(range(30))  # every frame, hidden ones too
    assert {r["inlier"] for r in rows} <= {"0", "1", ""} and "" in {r["inlier"] for r in rows}
    uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    assert np.sqrt(np.mean(np.sum((uv - seq.truth.uv_px) ** 2, axis=1))) < 4.0
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    np.testing.assert_allclose(uv, np.column_stack([200 * xy[:, 0], 480 - 200 * xy[:, 1]]))
    sd_uv = np.array([[float(r["sd_u"]), float(r["sd_v"])] for r in rows])
    sd_xy = np.array([[float(r["sd_x"]), float(r["sd_y"])] for r in rows])
    np.testing.assert_allclose(sd_uv, 200 * sd_xy)  # the scale, 200 px/m
    assert np.all(sd_uv > 0.0)
    assert (tmp_path / "run0.rrd").stat().st_size > 10_000
    assert not list(tmp_path.glob(".*.tmp"))
    assert "bounce-local: 30 frames" in done.stderr


TRACK_SCENE = """[world]
gravity = [0.0, -9.81]
floor_height = 0.4
[ball]
radius = 0.1
[camera]
kind = "planar"
origin_px = [0.0, 480.0]
px_per_m = 200.0
"""


@pytest.mark.parametrize("scene_text, args, message", [
    (TRACK_SCENE + "[track]\nfirst_bbox = [620, 100, 60, 60]\n", (), "not inside the 640x480 frame"),
    (TRACK_SCENE + "[track]\nfirst_bbox = [300, 430, 40, 40]\n", (), "nothing in the box stands out"),
    (TRACK_SCENE + "[track]\nfirst_bbox = [10, 10, 40]\n", (), "track.first_bbox: expected"),
    (TRACK_SCENE + "[track]\nfirst_bbox = [10, 10, 40, 40]\nbbox_frame = -1\n", (), "bbox_frame"),
    (TRACK_SCENE + "[track]\nfirst_box = [10, 10, 40, 40]\n", (), "unknown key 'track.first_box'"),
    (TRACK_SCENE.split("[camera]")[0] + "[track]\nfirst_bbox = [10, 10, 40, 40]\n", (),
     "needs a [camera] table"),
    (TRACK_SCENE.replace('"planar"', '"pinhole"') + "[track]\nfirst_bbox = [1, 1, 9, 9]\n", (),
     "unknown key 'camera.origin_px'"),  # a planar camera's keys on a pinhole one
    (TRACK_SCENE.replace("[0.0, -9.81]", "[0.0, 0.0, -9.81]"), (), "world.gravity needs 2"),
    (TRACK_SCENE.replace("radius = 0.1\n", "").replace("px_per_m = 200.0\n", ""), (),
     "camera.px_per_m is missing and so is ball.radius"),  # no box either: found, not scaled
    (None, ("--model", "kalman"), "unknown model 'kalman'"),
    (None, ("--params-out", "p.json"), "--params-out"),
    (TRACK_SCENE + "readout_s = -0.02\n", (), "camera.readout_s: expected the rolling shutter's"),
])
def test_track_bad_input_exits_2_with_one_line(rendered, tmp_path, scene_text, args, message):
    seq, scene = _track_files(rendered, tmp_path, scene_text)
    out = tmp_path / "est.csv"
    argv = ["track", str(seq.video), "--config", str(scene), "--model", "bounce-local",
            "--out", str(out)]
    for i in range(0, len(args), 2):  # later options override earlier ones
        argv += [args[i], str(tmp_path / args[i + 1]) if args[i] == "--params-out" else args[i + 1]]
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(argv)
    assert code == 2 and message in err.getvalue(), err.getvalue()
    assert len(err.getvalue().strip().splitlines()) == 1
    assert not out.exists()


def test_track_without_a_box_on_a_still_video_exits_2_with_one_line(rendered, tmp_path):
    import cv2

    _, scene = _track_files(rendered, tmp_path, TRACK_SCENE)  # no first_bbox: find the ball
    video = tmp_path / "still.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    still = np.full((480, 640, 3), 90, np.uint8)
    cv2.circle(still, (320, 240), 20, (50, 190, 70), -1)  # a ball that never moves
    for _ in range(30):
        writer.write(still)
    writer.release()
    out = tmp_path / "est.csv"
    done = run("track", video, "--config", scene, "--model", "bounce-local", "--out", out)
    assert done.returncode == 2, done.stderr
    assert "nothing ball-sized moves in the video: draw the box" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("content", [b"", b"\x00\x01not a video at all" * 100],
                         ids=["empty", "garbage"])
def test_track_unreadable_video_exits_2_with_one_line(rendered, tmp_path, content):
    _, scene = _track_files(rendered, tmp_path)
    video = tmp_path / "clip.mp4"
    video.write_bytes(content)
    out = tmp_path / "est.csv"
    done = run("track", video, "--config", scene, "--model", "cv", "--out", out)
    assert done.returncode == 2 and "not a video OpenCV can decode" in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.fixture
def pose_files(tmp_path):
    from tests.fgphys.helpers import pose_case

    scene, truth, q_true, w_true, obs, outlier = pose_case(31, 2.0, fps=20, seconds=2.0)
    with open(tmp_path / "poses.csv", "w") as handle:
        handle.write("t,x,y,z,qw,qx,qy,qz\n")
        for t, p, q in zip(obs.t_s, obs.p_world, obs.q_world):
            # unnormalised on purpose: the reader normalises
            handle.write(",".join(repr(float(v)) for v in (t, *p, *(2.0 * q))) + "\n")
        handle.write(f"{float(obs.t_s[-1]) + 0.05!r},,,,,,,\n")  # wanted, not observed
    (tmp_path / "scene.toml").write_text(SCENE)
    return tmp_path, truth, q_true, w_true, outlier


@pytest.mark.parametrize("model", ["none", "bounce-global", "bounce-local"])
def test_smooth_poses_round_trip(pose_files, model):
    from fgphys.study.metrics import rotation_angles

    tmp, truth, q_true, w_true, outlier = pose_files
    out = tmp / f"{model}.csv"
    done = run("smooth", tmp / "poses.csv", "--config", tmp / "scene.toml", "--model", model,
               "--out", out)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0]) == ["t", "x", "y", "z", "sd_x", "sd_y", "sd_z", "vx", "vy", "vz",
                             "qw", "qx", "qy", "qz",
                             "wx", "wy", "wz", "inlier"]
    assert len(rows) == 41 and rows[-1]["inlier"] == "" and rows[-1]["qw"] != ""
    q = np.array([[float(r[c]) for c in ("qw", "qx", "qy", "qz")] for r in rows[:40]])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.all(q[:, 0] >= 0.0)  # the canonical sign
    if model != "none":
        assert np.degrees(np.sqrt(np.mean(rotation_angles(q, q_true) ** 2))) < 5.0
        spin = np.array([[float(r[c]) for c in ("wx", "wy", "wz")] for r in rows[:40]])
        assert np.linalg.norm(spin[0]) == pytest.approx(np.linalg.norm(w_true), rel=0.05)
        flags = np.array([int(r["inlier"]) for r in rows[:40]])
        assert np.all(flags[outlier] == 0)


def test_pose_output_is_byte_identical_across_runs(pose_files):
    outputs = _two_runs(pose_files[0], "poses.csv", "bounce-global")
    assert outputs[0] == outputs[1]


def test_stream_refuses_poses_and_paper_cost_needs_a_radius(pose_files):
    tmp = pose_files[0]
    done = run("stream", tmp / "poses.csv", "--config", tmp / "scene.toml", "--model",
               "bounce-local", "--lag", "0.5", "--out", tmp / "s.csv")
    assert done.returncode == 2 and "positions only" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp / "s.csv").exists()
    (tmp / "bad.toml").write_text(SCENE + "[estimator]\npose_cost = 'chordal'\n")
    done = run("smooth", tmp / "poses.csv", "--config", tmp / "bad.toml", "--model", "cv",
               "--out", tmp / "e.csv")
    assert done.returncode == 2 and "estimator.pose_cost" in done.stderr
    (tmp / "point.toml").write_text(SCENE.replace("radius = 0.5", "radius = 0.0")
                                    + "[estimator]\npose_cost = 'paper'\n")
    done = run("smooth", tmp / "poses.csv", "--config", tmp / "point.toml", "--model", "cv",
               "--out", tmp / "e.csv")
    assert done.returncode == 2 and "ball.radius > 0" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp / "e.csv").exists()


# -- the command line itself ------------------------------------------------------------
def test_no_arguments_prints_the_usage_and_exits_2():
    done = run()
    assert done.returncode == 2 and "usage: fgphys" in done.stderr
    for command in ("demo", "smooth", "stream", "track", "smooth-batch", "inspect", "score"):
        assert command in done.stderr
    assert "fgphys: fgphys:" not in done.stderr


def test_version():
    import fgphys

    done = run("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"fgphys {fgphys.__version__}"


def test_a_closed_pipe_ends_quietly(files):
    """`fgphys inspect log.rrd | head`: the reader is gone before fgphys has written all;
    no traceback, nothing on stderr."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    tmp, _, _ = files
    assert run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", "cv",
               "--out", tmp / "e.csv", "--rrd", tmp / "log.rrd").returncode == 0
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    done = subprocess.run([sys.executable, "-m", "fgphys", "inspect", str(tmp / "log.rrd")],
                          stdout=write_end, stderr=subprocess.PIPE, text=True, env=env,
                          timeout=120)
    os.close(write_end)
    assert done.returncode == 141 and done.stderr == "", done.stderr


@pytest.mark.parametrize("where, message", [
    ("folder", "is a directory, not an output file"),
    ("missing/est.csv", "the output folder does not exist"),
    ("/sys/est.csv", "write"),  # a folder root may not write in either
])
def test_an_output_that_cannot_be_written_is_refused_at_once(files, where, message):
    tmp, _, _ = files
    (tmp / "folder").mkdir()
    out = where if where.startswith("/") else tmp / where
    for flag in ("--out", "--rrd"):
        args = ["--out", out] if flag == "--out" else ["--out", tmp / "e.csv", "--rrd", out]
        done = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", "cv",
                   *args)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and not (tmp / "e.csv").exists()


@pytest.mark.parametrize("change, model, message", [
    (("floor_height = 0.0", "floor_height = 1e9"), "bounce-global", "below the floor"),
    (("[ball]", "[[world.box]]\ncenter = [0.0, 0.0, 2.0]\nhalf_extents = [50.0, 50.0, 30.0]\n[ball]"),
     "bullet-local", "world.box[0]: "),
])
def test_observations_the_scene_makes_impossible_exit_2(files, change, model, message):
    tmp, _, _ = files
    (tmp / "bad.toml").write_text(SCENE.replace(*change))
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "bad.toml", "--model", model,
               "--out", tmp / "est.csv")
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp / "est.csv").exists()


def test_without_a_floor_the_bounce_models_are_free_flight(files):
    """bounce-local on a scene without a floor is the ballistic model, to the byte; the
    global models run too; each says there is no floor."""
    tmp, _, _ = files
    (tmp / "open.toml").write_text("[world]\ngravity = [0.0, 0.0, -9.81]\n")
    outputs = {}
    for model in ("ballistic", "bounce-local", "bounce-global", "bullet-global"):
        out = tmp / f"{model}.csv"
        done = run("smooth", tmp / "obs.csv", "--config", tmp / "open.toml", "--model", model,
                   "--out", out)
        assert done.returncode == 0, done.stderr
        assert ("no floor in the scene: free flight" in done.stderr) == (model != "ballistic")
        outputs[model] = out.read_bytes()
    assert outputs["bounce-local"] == outputs["ballistic"]
    done = run("stream", tmp / "obs.csv", "--config", tmp / "open.toml", "--model",
               "bounce-local", "--lag", "0.5", "--out", tmp / "stream.csv")
    assert done.returncode == 0, done.stderr


def test_score_against_the_truth(files, tmp_path):
    tmp, truth, _ = files
    assert run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model",
               "bounce-global", "--out", tmp / "est.csv").returncode == 0
    with open(tmp / "truth.csv", "w") as handle:
        handle.write("t,x,y,z\n" + "".join(",".join(repr(float(v)) for v in (t, *p)) + "\n"
                                           for t, p in zip(truth.t_s, truth.p_world)))
    done = run("score", tmp / "est.csv", tmp / "truth.csv", "--plot", tmp / "error.png")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp / "est.csv")))[:30]  # the 31st time has no truth
    estimate = np.array([[float(r[a]) for a in "xyz"] for r in rows])
    error = np.linalg.norm(estimate - truth.p_world, axis=1)
    assert "30 common times, x,y,z in m" in done.stdout
    assert f"RMS {np.sqrt(np.mean(error ** 2)):.4g} " in done.stdout
    assert f"max {error.max():.4g} " in done.stdout
    assert (tmp / "error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("truth_text, message", [
    ("x,y,z\n1,2,3\n", "no column 't'"),
    ("t,u,v\n0.0,1,2\n", "share no coordinates"),
    ("t,x,y,z\n100.0,1,2,3\n", "no common time"),
    ("t,x,y,z\n0.0,1,abc,3\n", "'y': 'abc' is not a number"),
    ("", "empty file"),
])
def test_score_bad_input_exits_2(files, truth_text, message):
    tmp, _, _ = files
    (tmp / "truth.csv").write_text(truth_text)
    done = run("score", tmp / "obs.csv", tmp / "truth.csv")
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1

"""`fgphys track` with a calibrated pinhole camera: a rendered clip of a ball thrown over a
floor and bouncing, seen in perspective (its apparent size changing with depth); the 3D
trajectory comes out of monocular video, the estimate reprojected first in each row."""

import csv
import json

import cv2
import numpy as np

from factors.projection import PinholeCamera
from fgphys.estimate.measurement import Pixels
from fgphys.estimate.models import make_model
from fgphys.io.scene import Scene
from fgphys.study.metrics import global_crb_mse
from fgphys.study.synthetic import simulate
from tests.fgphys.helpers import run

RVEC, TVEC, F_PX = (1.3574336, -1.3784685, 1.1363020), (-0.03, 0.38, 4.5), 900.0
RADIUS_M = 0.04
# A rendered centre is the anti-aliased disc's drawn at a whole pixel: off by up to half a
# pixel each way, a standard deviation of 1/sqrt(12) px, which the bound takes as the noise
ROUNDING_PX = 1.0 / np.sqrt(12.0)


def _render(tmp_path, readout_s: float = 0.0):
    """The clip, its scene, the truth at the frames' times and the camera. With `readout_s`
    the camera reads its rows over that time, the middle one at the frame's time: each
    frame draws the ball where it is when the row it is seen on is read."""
    camera = PinholeCamera(F_PX, F_PX, 320.0, 240.0, RVEC, TVEC, (), (640, 480))
    scene = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=RADIUS_M, restitution=0.8)
    p0, v0 = np.array([0.0, 1.2, 0.6]), np.array([0.2, -2.5, 2.0])
    t_s = np.arange(45) / 30.0
    truth = simulate(scene, p0, v0, t_s)
    uv = camera.project(truth.p_world)
    for _ in range(10 if readout_s else 0):
        seen_s = t_s + readout_s * (uv[:, 1] / 480.0 - 0.5)
        p = simulate(scene, p0, v0, np.r_[0.0, np.maximum(seen_s, 0.0)]).p_world[1:]
        before = seen_s < 0.0  # rows read before the throw's start: its free flight
        p[before] = p0 + np.outer(seen_s[before], v0) + 0.5 * np.outer(seen_s[before] ** 2,
                                                                        scene.gravity)
        uv = camera.project(p)
    video = cv2.VideoWriter(str(tmp_path / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0,
                            (640, 480))
    for k, (u, v) in enumerate(uv):
        frame = np.full((480, 640, 3), 200, np.uint8)
        r_px = max(3, int(round(F_PX * RADIUS_M / camera.depth(truth.p_world[k]))))
        if readout_s:  # drawn to a sixteenth of a pixel (cv2's shift): see the test below
            cv2.circle(frame, (int(round(16 * u)), int(round(16 * v))), 16 * r_px, (40, 200, 40),
                       -1, cv2.LINE_AA, shift=4)
        else:
            cv2.circle(frame, (int(round(u)), int(round(v))), r_px, (40, 200, 40), -1,
                       cv2.LINE_AA)
        video.write(frame)
    video.release()
    u0, v0 = uv[0]
    (tmp_path / "scene.toml").write_text(f"""[world]
gravity = [0.0, 0.0, -9.81]
floor_height = 0.0
[ball]
radius = {RADIUS_M}
restitution = 0.8
[camera]
kind = "pinhole"
image_size = [640, 480]
f_px = {F_PX}
rvec = {list(RVEC)}
tvec = {list(TVEC)}
fps = 30.0
[track]
first_bbox = [{int(u0) - 15}, {int(v0) - 15}, 30, 30]
""")
    return scene, truth, camera


def _bound(scene, truth, camera) -> float:
    """The Cramer-Rao bound on the RMS 3D error of bounce-global from the rendered pixels."""
    anchor = np.r_[truth.p_world[0], truth.v_world[0]]
    exact = make_model("bounce-global", scene).dynamics
    return float(np.sqrt(global_crb_mse(exact, anchor, truth.t_s, np.ones(len(truth.t_s), bool),
                                        ROUNDING_PX, measure=Pixels((camera,)),
                                        which=np.zeros(len(truth.t_s), dtype=int))))


def test_without_a_box_the_ball_is_found_moving_in_perspective_too(tmp_path):
    scene, truth, camera = _render(tmp_path)
    text = (tmp_path / "scene.toml").read_text()
    (tmp_path / "scene.toml").write_text(text[:text.index("[track]")])
    done = run("track", tmp_path / "clip.mp4", "--config", tmp_path / "scene.toml", "--model",
               "bounce-global", "--out", tmp_path / "est.csv")
    assert done.returncode == 0, done.stderr
    assert "track.first_bbox not given: the ball found moving" in done.stderr
    rows = list(csv.DictReader(open(tmp_path / "est.csv")))
    p = np.array([[float(r[a]) for a in "xyz"] for r in rows])
    error = np.sqrt(np.mean(np.sum((p - truth.p_world) ** 2, axis=1)))
    assert error < 1.5 * _bound(scene, truth, camera), error


def test_monocular_video_gives_the_3d_trajectory(tmp_path):
    scene, truth, camera = _render(tmp_path)
    done = run("track", tmp_path / "clip.mp4", "--config", tmp_path / "scene.toml", "--model",
               "bounce-global", "--out", tmp_path / "est.csv")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "est.csv")))
    assert list(rows[0])[:4] == ["frame", "t", "u", "v"] and "z" in rows[0]
    assert len(rows) == len(truth.t_s)
    p = np.array([[float(r[a]) for a in "xyz"] for r in rows])
    uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    np.testing.assert_allclose(uv, camera.project(p), atol=1e-6)  # u,v is the 3D estimate's
    bound = _bound(scene, truth, camera)
    error = np.sqrt(np.mean(np.sum((p - truth.p_world) ** 2, axis=1)))
    # within 1.5x the bound, as for pixels given (the detector adds the codec's blur and
    # its colour model to the rounding; measured: 1.77 mm against a bound of 1.80 mm)
    assert error < 1.5 * bound, (error, bound)


def _track_error(tmp_path, truth, *extra) -> float:
    done = run("track", tmp_path / "clip.mp4", "--config", tmp_path / "scene.toml", "--model",
               "bounce-global", "--out", tmp_path / "est.csv", *extra)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "est.csv")))
    p = np.array([[float(r[a]) for a in "xyz"] for r in rows])
    return float(np.sqrt(np.mean(np.sum((p - truth.p_world) ** 2, axis=1))))


READOUT_S = 0.02


def test_a_rolling_shutter_is_found_and_undone_in_perspective(tmp_path):
    """Rows read over 20 ms, the ball bouncing: with the readout estimated, the 3D estimate
    at the frames' times is within the bound of the global shutter's clip (a loose one
    here: this clip is drawn to a sixteenth of a pixel); with the shutter ignored, it is
    further. Drawn at whole pixels, the readout came out 16.3 +- 1.1 ms: near the apex the
    ball moves under a pixel a frame, so its rounding errors are alike from frame to frame,
    no noise; from the exact pixels with 0.3 px of noise added, 20.2 +- 0.9."""
    scene, truth, camera = _render(tmp_path, READOUT_S)
    bound = _bound(scene, truth, camera)
    ignored = _track_error(tmp_path, truth)
    text = (tmp_path / "scene.toml").read_text()
    (tmp_path / "scene.toml").write_text(text.replace("[track]", 'readout_s = "estimate"\n[track]'))
    undone = _track_error(tmp_path, truth, "--params-out", tmp_path / "p.json")
    readout = json.loads((tmp_path / "p.json").read_text())["readout_s"]
    assert abs(readout["value"] - READOUT_S) < 3.0 * readout["sigma"]
    assert undone < 1.5 * bound < ignored, (undone, bound, ignored)

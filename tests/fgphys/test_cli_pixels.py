"""`fgphys smooth` on pixels through pinhole cameras, as a user runs it: the scene's camera
blocks, the pixel CSV, the 3D estimate with its reprojections, and the one-line errors."""

import csv

import numpy as np
import pytest

from fgphys.estimate.smoother import smooth
from tests.fgphys.helpers import OBLIQUE_CAMERA, SIDE_CAMERA, pixel_case, run


def _camera_toml(table: str, camera: dict, name=None) -> str:
    lines = [table, 'kind = "pinhole"'] + ([f'name = "{name}"'] if name else [])
    lines += [f"image_size = {list(camera['image_size'])}", f"f_px = {camera['f_px']}",
              f"rvec = {list(camera['rvec'])}", f"tvec = {list(camera['tvec'])}"]
    return "\n".join(lines) + "\n"


SCENE = ("[world]\ngravity = [0.0, 0.0, -9.81]\nfloor_height = 0.0\n"
         "[ball]\nradius = 0.02\nmass = 0.0027\nrestitution = 0.9\n")


def _write(tmp_path, obs, names=None):
    path = tmp_path / "pixels.csv"
    with open(path, "w") as handle:
        handle.write("t,u,v" + (",camera" if names else "") + "\n")
        for t, uv, c in zip(obs.t_s, obs.uv_px, obs.camera):
            handle.write(",".join(repr(float(x)) for x in (t, *uv))
                         + (f",{names[c]}" if names else "") + "\n")
    return path


def _read(path):
    rows = list(csv.DictReader(open(path)))
    return list(rows[0]), rows


def test_one_camera_gives_the_library_estimate_and_its_reprojection(tmp_path):
    scene, truth, obs, _, _, cameras = pixel_case(31)
    (tmp_path / "scene.toml").write_text(SCENE + _camera_toml("[camera]", SIDE_CAMERA))
    done = run("smooth", _write(tmp_path, obs), "--config", tmp_path / "scene.toml",
               "--model", "bounce-global", "--out", tmp_path / "est.csv")
    assert done.returncode == 0, done.stderr
    header, rows = _read(tmp_path / "est.csv")
    assert header == ["t", "x", "y", "z", "sd_x", "sd_y", "sd_z", "vx", "vy", "vz",
                      "inlier", "u", "v"]
    p = np.array([[float(r[a]) for a in "xyz"] for r in rows])
    uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    expected = smooth(obs, scene, "bounce-global")
    # the CLI is the library: the same numbers (the scene read from TOML, not built)
    np.testing.assert_allclose(p, expected.p_world, atol=1e-9)
    np.testing.assert_allclose(uv, cameras[0].project(p), atol=1e-6)
    assert "px" in done.stderr  # the pixel noise, in pixels


def test_two_cameras_write_a_reprojection_each(tmp_path):
    scene, truth, obs, _, _, _ = pixel_case(32, (SIDE_CAMERA, OBLIQUE_CAMERA),
                                            offsets_s=(0.0, 0.013))
    (tmp_path / "scene.toml").write_text(SCENE + _camera_toml("[[cameras]]", SIDE_CAMERA, "side")
                                         + _camera_toml("[[cameras]]", OBLIQUE_CAMERA, "oblique"))
    done = run("smooth", _write(tmp_path, obs, ("side", "oblique")), "--config",
               tmp_path / "scene.toml", "--model", "bounce-local", "--out", tmp_path / "est.csv")
    assert done.returncode == 0, done.stderr
    header, rows = _read(tmp_path / "est.csv")
    assert header[-5:] == ["inlier", "u_side", "v_side", "u_oblique", "v_oblique"]
    assert len(rows) == len(np.unique(obs.t_s))  # a row per distinct time of either camera


@pytest.mark.parametrize("change, message", [
    (lambda text: text.replace("tvec", "tvex"), "unknown key 'camera.tvex'"),
    (lambda text: text.replace("f_px", "focal"), "unknown key 'camera.focal'"),
    (lambda text: text.replace(f"rvec = {list(SIDE_CAMERA['rvec'])}", "rvec = [1.0, 2.0]"),
     "camera.rvec: 2 numbers; give 3"),
    # the camera a metre under the table looking down (a pose given upside down): whatever
    # the pixels' rays meet in front of it is under the floor
    (lambda text: text.replace(f"rvec = {list(SIDE_CAMERA['rvec'])}", "rvec = [3.141592653589793, 0.0, 0.0]")
     .replace(f"tvec = {list(SIDE_CAMERA['tvec'])}", "tvec = [0.0, 0.0, -1.0]"), "rvec and tvec"),
])
def test_a_bad_camera_block_is_one_line_and_exit_2(tmp_path, change, message):
    _, _, obs, _, _, _ = pixel_case(33)
    (tmp_path / "scene.toml").write_text(change(SCENE + _camera_toml("[camera]", SIDE_CAMERA)))
    out = tmp_path / "est.csv"
    done = run("smooth", _write(tmp_path, obs), "--config", tmp_path / "scene.toml",
               "--model", "bounce-global", "--out", out)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert not out.exists()

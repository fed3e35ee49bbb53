import pytest

from fgphys.errors import InputError
from fgphys.io.scene import load_scene, parse_scene


def test_defaults_and_dimension():
    scene = parse_scene({"world": {"gravity": [0.0, -9.81], "floor_height": 0.0}})
    assert scene.dim == 2 and scene.floor_height == 0.0 and scene.radius is None  # not given
    assert parse_scene({"world": {"gravity": [0.0, 0.0, -9.81]}}).floor_height is None


def test_estimator_overrides():
    scene = parse_scene({"estimator": {"kernel": "cauchy", "ransac_iterations": 300,
                                       "dynamics_noise": "paper", "k1": 10.0,
                                       "contact_noise": True}})
    assert scene.estimator.contact_noise is True
    assert parse_scene({}).estimator.contact_noise is False
    assert scene.estimator.kernel == "cauchy"
    assert scene.estimator.ransac_iterations == 300
    assert scene.estimator.k1 == 10.0


@pytest.mark.parametrize("data, message", [
    ({"world": {"gravty": [0, -9.81]}}, "unknown key 'world.gravty'"),
    ({"bal": {}}, "unknown key 'bal'"),
    ({"world": {"gravity": [0, 0, 0, -9.81]}}, "world.gravity: 4 numbers"),
    ({"world": {"gravity": "down"}}, "world.gravity: expected a list"),
    ({"ball": {"radius": -1.0}}, "ball.radius: -1.0 is negative"),
    ({"ball": {"mass": 0}}, "ball.mass"),
    ({"ball": {"restitution": 1.5}}, "outside [0, 1]"),
    ({"ball": {"radius": "big"}}, "ball.radius: expected a number"),
    ({"estimator": {"kernel": "bisquare"}}, "estimator.kernel"),
    ({"estimator": {"pose_cost": "chordal"}}, "estimator.pose_cost"),
    ({"estimator": {"k1": 3.0}}, "dynamics_noise"),
    ({"estimator": {"ransac_iterations": 2.5}}, "whole number"),
    ({"estimator": {"obs_sigma": -0.1}}, "must be positive"),
    ({"estimator": {"contact_noise": "yes"}}, "estimator.contact_noise: expected true or false"),
    ({"world": {"box": [{"center": [0, 0, 0]}]}}, "missing 'half_extents'"),
])
def test_bad_scenes_name_the_key(data, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_scene(data, "scene.toml")


def test_malformed_and_missing_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\ngravity = 1")
    with pytest.raises(InputError, match="bad.toml: malformed TOML"):
        load_scene(bad)
    with pytest.raises(InputError, match="no such file"):
        load_scene(tmp_path / "missing.toml")


PINHOLE = {"kind": "pinhole", "image_size": [1280, 720], "f_px": 1283.4,
           "rvec": [1.357, -1.378, 1.136], "tvec": [-0.030, 0.377, 4.497]}
WORLD_3D = {"gravity": [0.0, 0.0, -9.81]}


def test_a_pinhole_camera_and_named_cameras():
    scene = parse_scene({"world": WORLD_3D, "camera": PINHOLE}, "scene.toml")
    camera = scene.camera
    assert camera.kind == "pinhole" and camera.fx_px == camera.fy_px == 1283.4
    assert camera.principal_px == (640.0, 360.0)  # the image centre by default
    assert scene.pinhole_cameras == (camera,)
    two = parse_scene({"world": WORLD_3D, "cameras": [dict(PINHOLE, name="side"),
                                                      dict(PINHOLE, name="back", fps=25.0)]},
                      "scene.toml")
    assert [c.name for c in two.pinhole_cameras] == ["side", "back"]
    assert two.pinhole_cameras[1].fps == 25.0


def _without(key):
    return {k: v for k, v in PINHOLE.items() if k != key}


@pytest.mark.parametrize("camera, message", [
    (_without("tvec"), "camera: missing 'tvec'"),
    (_without("f_px"), "camera: missing 'f_px'"),
    (dict(PINHOLE, rvec=[1.0, 2.0]), "camera.rvec: 2 numbers; give 3"),
    (dict(PINHOLE, rvec="up"), "camera.rvec"),
    (dict(PINHOLE, image_size=[1280.5, 720]), "camera.image_size"),
    (dict(PINHOLE, fx_px=1000.0, fy_px=1000.0), "give f_px or fx_px and fy_px, not both"),
    (dict(PINHOLE, distortion=[0.1, 0.2, 0.3]), "camera.distortion: 3 numbers"),
    (dict(PINHOLE, kind="fisheye"), "camera.kind: 'fisheye' is not supported"),
    (dict(PINHOLE, lens="zoom"), "unknown key 'camera.lens'"),
])
def test_bad_pinhole_cameras_name_the_key(camera, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_scene({"world": WORLD_3D, "camera": camera}, "scene.toml")


@pytest.mark.parametrize("data, message", [
    ({"world": {"gravity": [0.0, -9.81]}, "camera": PINHOLE}, "sees a 3D world"),
    ({"world": WORLD_3D, "cameras": [PINHOLE]}, "cameras[0]: missing 'name'"),
    ({"world": WORLD_3D, "cameras": [dict(PINHOLE, name="a"), dict(PINHOLE, name="a")]},
     "two cameras share a name"),
    ({"world": WORLD_3D, "camera": PINHOLE, "cameras": [dict(PINHOLE, name="a")]},
     "not both"),
])
def test_bad_camera_sets_say_what_is_wrong(data, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_scene(data, "scene.toml")

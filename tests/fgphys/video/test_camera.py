import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fgphys.io.scene import decode_scene
from fgphys.video.camera import PlanarCamera, scale_from_ball
from fgphys.video.track import check_track_scene
from fgphys.errors import InputError
from fgphys.estimate.graph import paper_weights

CAMERA = PlanarCamera(px_per_m=200.0, origin_px=(40.0, 440.0), fps=30.0)


def test_world_axes_in_the_image():
    np.testing.assert_allclose(CAMERA.to_px([0.0, 0.0]), [40.0, 440.0])
    np.testing.assert_allclose(CAMERA.to_px([1.0, 0.0]), [240.0, 440.0])  # x right
    np.testing.assert_allclose(CAMERA.to_px([0.0, 1.0]), [40.0, 240.0])  # y up, v down
    np.testing.assert_allclose(CAMERA.velocity_to_px([0.5, -2.0]), [100.0, 400.0])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2),
       st.floats(1e-2, 1e4), st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2))
def test_pixels_metres_round_trip(uv, scale, origin):
    camera = PlanarCamera(scale, tuple(origin), 25.0)
    uv = np.array(uv)
    np.testing.assert_allclose(camera.to_px(camera.to_world(uv)), uv, atol=1e-9 * (1 + np.abs(uv).max()))
    p = camera.to_world(uv)
    np.testing.assert_allclose(camera.to_world(camera.to_px(p)), p, rtol=1e-9, atol=1e-9)


def test_round_trip_keeps_array_shape():
    uv = np.arange(24, dtype=float).reshape(3, 4, 2)
    assert CAMERA.to_world(uv).shape == (3, 4, 2)
    np.testing.assert_allclose(CAMERA.to_px(CAMERA.to_world(uv)), uv)


def test_paper_weights():
    k1, k2 = CAMERA.paper_weights()
    assert k1 == pytest.approx(200.0 ** 2)  # x_m^2: a metre counts as 200 one-pixel errors
    assert k2 / k1 == pytest.approx((0.5 * 30.0) ** 2)  # (1/2 * 1/t_s)^2 = 225 s^-2 at 30 fps
    # the same rule as the smoother's for an observation sigma of one pixel
    assert (k1, k2) == pytest.approx(paper_weights(1.0 / 200.0, 1.0 / 30.0, None, None))


def test_scale_from_the_ball():
    assert scale_from_ball(20.0, 0.1) == pytest.approx(200.0)
    with pytest.raises(InputError, match="ball.radius"):
        scale_from_ball(20.0, 0.0)


@pytest.mark.parametrize("table, message", [
    ('kind = "fisheye"\norigin_px = [0, 0]', "camera.kind"),
    ('origin_px = [0, "a"]', "camera.origin_px"),
    ("origin_px = [0, 0, 0]", "camera.origin_px"),
    ("origin_px = [0, 0]\npx_per_m = -3.0", "camera.px_per_m"),
    ("origin_px = [0, 0]\nfps = 0", "camera.fps"),
    ("origin_px = [0, 0]\npx_per_m = true", "camera.px_per_m"),
    ("origin = [0, 0]", "unknown key 'camera.origin'"),
])
def test_bad_camera_tables(table, message):
    with pytest.raises(InputError, match=message):
        decode_scene(f"[world]\ngravity = [0.0, -9.81]\n[camera]\n{table}\n".encode(),
                     "scene.toml")


@pytest.mark.parametrize("table, message", [
    ("", "needs a \\[camera\\] table"),
    ('[camera]\nkind = "planar"', "camera.origin_px: missing"),
])
def test_what_track_needs_of_a_scene(table, message):
    scene = decode_scene(f"[world]\ngravity = [0.0, -9.81]\n{table}\n".encode(), "scene.toml")
    with pytest.raises(InputError, match=message):
        check_track_scene(scene, "scene.toml")


def test_camera_settings_optional_parts():
    scene = decode_scene(b'[camera]\nkind = "planar"\norigin_px = [1, 2]\n')
    camera = scene.camera
    assert camera.px_per_m is None and camera.fps is None and camera.origin_px == (1.0, 2.0)

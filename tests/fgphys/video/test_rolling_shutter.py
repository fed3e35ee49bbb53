"""The rolling shutter (fgphys.video.rolling_shutter) on a synthetic throw seen by a planar
camera whose rows are read over 20 ms: where a frame shows the ball and the candidates moved
back to the frame's time are exact for a parabola; the readout found from the smoothing's
evidence is within three of its sd of the truth, and the estimate then as close to the
truth as the pixel noise allows, where without the shutter it is pixels off; a global
shutter is found to read its rows at once."""

import numpy as np
import pytest

from fgphys.errors import InputError
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import parse_scene
from fgphys.video.reading import Detections
from fgphys.video.camera import PlanarCamera
from fgphys.video.rolling_shutter import Motion, at_frame_time, estimate_readout, seen_px
from fgphys.video.track import tracked

FPS, HEIGHT, PX_PER_M, READOUT_S = 30.0, 720, 1000.0, 0.02
NOISE_PX = 0.5
SCENE = {"world": {"gravity": [0.0, -9.81]}, "ball": {"radius": 0.01},
         "camera": {"kind": "planar", "px_per_m": PX_PER_M, "origin_px": [0.0, 720.0],
                    "fps": FPS}}


def _true_world(t_s):
    """A throw up and down through the frame: 100 px a frame at its ends."""
    t_s = np.asarray(t_s, dtype=float)
    p = np.column_stack([0.6 + 0.3 * t_s, 0.05 + 3.0 * t_s - 0.5 * 9.81 * t_s ** 2])
    v = np.column_stack([np.full_like(t_s, 0.3), 3.0 - 9.81 * t_s])
    return p, v


CAMERA = PlanarCamera(PX_PER_M, (0.0, 720.0), FPS)


def _true_px(t_s):
    return CAMERA.to_px(_true_world(t_s)[0])


def _seen_exactly(t_s, readout_s=READOUT_S):
    """Where each frame shows the true ball: at the row it is on when that row is read."""
    seen = _true_px(t_s)
    for _ in range(30):
        seen = _true_px(t_s + readout_s * (seen[:, 1] / HEIGHT - 0.5))
    return seen


def _detections(uv_px):
    n = len(uv_px)
    return Detections(np.arange(n), uv_px, np.ones(n), n, (1280, HEIGHT), FPS, 10.0, None)


T_S = np.arange(18) / FPS


def test_where_a_frame_shows_a_throw_and_back_are_exact():
    p_world, v_world = _true_world(T_S)
    motion = Motion(p_world, v_world, np.array([0.0, -9.81]), CAMERA.to_px)
    seen = _seen_exactly(T_S)
    assert np.max(np.abs(seen - _true_px(T_S))) > 20.0  # a shutter worth undoing
    assert np.allclose(seen_px(motion, READOUT_S, HEIGHT), seen, atol=1e-6)
    moved = at_frame_time(_detections(seen), motion, READOUT_S)
    assert np.allclose(moved.uv_px, _true_px(T_S), atol=1e-6)


def _noisy_throw(readout_s):
    scene = parse_scene(SCENE)
    rng = np.random.default_rng(7)
    seen = _seen_exactly(T_S, readout_s)
    detections = _detections(seen + rng.normal(0.0, NOISE_PX, (len(T_S), 2)))

    def run(moved):
        return tracked("synthetic", scene, moved, "ballistic", False, None, "scene")

    first = run(detections)
    readout, result = estimate_readout(run, detections, first, 1.0 / FPS, scene.gravity)
    return first, readout, result, seen


@pytest.fixture(scope="module")
def noisy_throw():
    return _noisy_throw(READOUT_S)


def _rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def test_the_readout_is_found_and_undone(noisy_throw):
    first, readout, result, seen = noisy_throw
    # 36 coordinates at 0.5 px against a shutter that moves them by up to 30 px
    assert readout.estimated and 0.0 < readout.sd_s < 0.002
    assert abs(readout.s - READOUT_S) < 3.0 * readout.sd_s
    at_frame_time_px = result.camera.to_px(result.estimate.p_world)
    # a ballistic fit of 6 numbers through 36 coordinates: about NOISE_PX * sqrt(6 / 36)
    assert _rms(at_frame_time_px, _true_px(T_S)) < NOISE_PX
    assert _rms(result.uv_px, seen) < NOISE_PX  # where the frames show it
    # the shutter not undone, the model's process noise bends it through the frames'
    # pixels, and where it puts the ball at the frames' times is about as far off as the
    # rows' delays move it (up to 10 ms at 3 m/s)
    shutter_px = _rms(seen, _true_px(T_S))
    assert _rms(first.uv_px, _true_px(T_S)) > 0.5 * shutter_px > 5 * NOISE_PX
    assert first.estimate.process_noise > 100 * result.estimate.process_noise


def test_a_global_shutter_is_found_to_have_none():
    """The same throw read all at once: the readout found is 0 within its sd (at the bound
    itself, where the evidence still falls below it, the sd is NaN and the note says so),
    and the track is the one without a shutter."""
    first, readout, result, seen = _noisy_throw(0.0)
    assert readout.s < (3.0 * readout.sd_s if readout.s > 0.0 else 1e-12)
    assert _rms(result.uv_px, _true_px(T_S)) < NOISE_PX
    assert _rms(result.uv_px, first.uv_px) < 0.1 * NOISE_PX


@pytest.mark.parametrize("value, message", [
    (-0.01, "camera.readout_s: expected the rolling shutter's readout time"),
    ("guess", "camera.readout_s: expected"),
    (True, "camera.readout_s: expected"),
])
def test_a_bad_readout_names_the_key(value, message):
    camera = dict(SCENE["camera"], readout_s=value)
    with pytest.raises(InputError, match=message):
        parse_scene(dict(SCENE, camera=camera), "scene.toml")


def test_smooth_refuses_a_readout_it_cannot_undo():
    scene = parse_scene(dict(SCENE, camera=dict(SCENE["camera"], readout_s="estimate")))
    assert scene.camera.readout_estimated
    obs = Observations(T_S, _true_px(T_S) / PX_PER_M, np.ones(len(T_S)), np.arange(len(T_S)))
    with pytest.raises(InputError, match="camera.readout_s: a rolling shutter is undone by "
                                         "fgphys track"):
        smooth(obs, scene, "ballistic")

"""What moves: ball-sized blobs of a foreground mask, MOG2's mask of a moving ball beside a
static ball-coloured shape, the colour candidates weighed by it (the static look-alike
loses), and the ball found without a box, by motion and physics, within a pixel of the
track a box gives."""

import dataclasses

import cv2
import numpy as np
import pytest

from fgphys.io.scene import load_scene
from fgphys.study.render import Distractor, SequenceSpec, first_bbox, render_frames
from fgphys.video.detect import detect, learn_ball, moving_fraction
from fgphys.video.motion import MotionDetector, MotionSettings, blobs
from fgphys.video.track import find_ball, track


def _mask_with(*discs, streak=None, size=(240, 320)):
    mask = np.zeros(size, np.uint8)
    for (u, v), r in discs:
        cv2.circle(mask, (u, v), r, 255, -1)
    if streak is not None:
        (u0, v0), (u1, v1), r = streak
        cv2.line(mask, (u0, v0), (u1, v1), 255, 2 * r)
    return mask


def test_blobs_keep_ball_sized_discs_and_streaks_and_drop_specks_and_people():
    mask = _mask_with(((60, 60), 10), ((200, 60), 1), streak=((100, 150), (140, 150), 8))
    cv2.rectangle(mask, (230, 100), (300, 230), 255, -1)  # a person: far too big
    found = blobs(mask)
    assert len(found) == 2
    disc = int(np.argmin(np.linalg.norm(found.uv_px - [60, 60], axis=1)))
    assert np.linalg.norm(found.uv_px[disc] - [60, 60]) < 0.5
    assert found.radius_px[disc] == pytest.approx(10.0, rel=0.1)
    streak = 1 - disc
    assert np.linalg.norm(found.uv_px[streak] - [120, 150]) < 1.0  # mid-exposure
    # its width, not its length: across a stadium the spread is between a disc's (r^2/4)
    # and a band's (r^2/3), so up to 2/sqrt(3) of the drawn 8.5 px half-width (cv2's line)
    assert 8.0 < found.radius_px[streak] < 8.5 * 2 / np.sqrt(3)
    assert np.all((found.score > 0.8) & (found.score <= 1.0))
    # a known radius narrows what is a ball (within radius_factor 2): at 9 px the disc and
    # the streak are, at 4 px neither is
    assert len(blobs(mask, MotionSettings(), radius_px=9.0)) == 2
    assert len(blobs(mask, MotionSettings(), radius_px=4.0)) == 0


def test_moving_fraction_of_discs():
    mask = _mask_with(((60, 60), 10))
    fraction = moving_fraction(mask, np.array([[60.0, 60.0], [200.0, 60.0], [70.0, 60.0]]), 10.0)
    assert fraction[0] == pytest.approx(1.0) and fraction[1] == 0.0
    assert 0.3 < fraction[2] < 0.7  # half on


LOGO = Distractor((420.0, 120.0), (30.0, 20.0), (50, 190, 70))  # the ball's colour, 5x its area
THROWN = SequenceSpec(name="logo", p0_m=(0.6, 1.0), v0_m_s=(2.0, 2.5), frames=30, seed=4321,
                      distractors=(LOGO,), noise_sigma=4.0)


def test_a_static_ball_coloured_shape_loses_to_the_moving_ball():
    frames = list(render_frames(THROWN))
    model = learn_ball(frames[0][0], first_bbox(THROWN))
    mover = MotionDetector()
    on_ball = []
    for k, (frame, (_, _, uv, _)) in enumerate(frames):
        found = detect(frame, model, mover.mask(frame))
        if k >= 3:  # MOG2 has learnt the background by then
            on_ball.append(len(found) > 0 and np.linalg.norm(found.uv_px[0] - uv) < 3.0)
            logo = np.linalg.norm(found.uv_px - LOGO.center_px, axis=1) < 30.0
            assert not logo.any() or found.score[logo].max() < found.score[0]
    assert all(on_ball)


def test_without_a_box_the_ball_is_found_moving_and_tracked_as_with_one(rendered):
    seq = rendered("b", frames=40)
    scene = load_scene(seq.scene)
    boxless = dataclasses.replace(scene, track=dataclasses.replace(scene.track, first_bbox=None))
    model, note = find_ball(seq.video, boxless, None, "scene")
    frame = int(note[0].rsplit("on frame ", 1)[1].rstrip(")"))
    # measured where the ball is: its centre and size those of the rendered ball
    assert np.linalg.norm(np.array(model.center_px) - seq.truth.uv_px[frame]) < 1.0, note
    assert model.radius_px == pytest.approx(20.0, rel=0.15) and "found moving" in note[0]
    with_box = track(seq.video, scene, "bounce-local")
    without = track(seq.video, boxless, "bounce-local")
    gap = np.linalg.norm(without.uv_px - with_box.uv_px, axis=1)
    assert np.sqrt(np.mean(gap ** 2)) < 1.0, gap

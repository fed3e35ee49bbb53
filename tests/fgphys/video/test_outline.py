"""Where a moving ball is from its outline (fgphys.video.outline): the middle of a blur streak
whose colours fade along it, not its colour centroid; a codec's faint ringing left out; no
outline where the silhouette runs into something else or off the frame; the colour
centroids no outline moved shifted by the outlines' offset; and, on a rendered clip, the
outlined candidates nearer the truth than the colour centroids."""

import csv

import cv2
import numpy as np
import pytest

from fgphys.io.scene import load_scene
from fgphys.video.motion import MotionDetector, MotionSettings
from fgphys.video.outline import aligned, outline_centre
from fgphys.video.reading import detect_video

WALL = np.array([170, 170, 170], np.float64)
BALL = np.array([60, 140, 60], np.float64)
R = 10.0


def _streak(size=(200, 240), start=(100.0, 60.0), end=(100.0, 120.0), fade=0.0):
    """A ball of radius R swept from `start` to `end` over the exposure, its weight falling
    linearly to 1 - fade at the end (the ball's colours fading along its streak), blended
    over a plain wall; the frame, the background and the moving mask."""
    height, width = size
    ys, xs = np.mgrid[:height, :width].astype(np.float64)
    alpha = np.zeros(size)
    steps = 60
    for i, s in enumerate((np.arange(steps) + 0.5) / steps):
        u = start[0] + s * (end[0] - start[0])
        v = start[1] + s * (end[1] - start[1])
        alpha += (1.0 - fade * s) * np.clip(R - np.hypot(xs - u, ys - v) + 0.5, 0.0, 1.0)
    alpha /= alpha.max()
    frame = (WALL * (1.0 - alpha[..., None]) + BALL * alpha[..., None]).round().astype(np.uint8)
    background = np.broadcast_to(WALL, frame.shape).astype(np.uint8).copy()
    mask = np.where(alpha > 0.02, 255, 0).astype(np.uint8)
    return frame, background, mask, alpha


@pytest.mark.parametrize("fade", [0.0, 0.3, 0.6])
def test_a_fading_streak_is_placed_nearer_its_middle_than_its_colour_centroid(fade):
    frame, background, mask, alpha = _streak(fade=fade)
    ys, xs = np.mgrid[:alpha.shape[0], :alpha.shape[1]]
    weighted = np.array([(alpha * xs).sum(), (alpha * ys).sum()]) / alpha.sum()
    middle = np.array([100.0, 90.0])  # mid-exposure
    found = outline_centre(mask, frame, background, *weighted, R)
    assert found is not None
    # the ringing floor (a fifth of the ball's contrast) still cuts more of the faded end
    # than of the bright one: the outline takes half or more of the colour's bias away
    assert np.linalg.norm(np.asarray(found) - middle) <= 0.5 * np.linalg.norm(weighted - middle) + 0.05
    if fade >= 0.3:
        assert np.linalg.norm(weighted - middle) > 1.5  # the faded end pulls a centroid back


def test_faint_ringing_beside_the_ball_is_not_its_outline():
    frame, background, mask, _ = _streak(end=(100.0, 60.0))  # a sharp disc
    # a block of compression ringing beside it: it moves (MOG2 flags it) but differs from
    # the wall by a tenth of the ball's contrast
    mask[50:70, 108:122] = 255
    frame[50:70, 111:122] = (WALL + 0.1 * (BALL - WALL)).astype(np.uint8)
    found = outline_centre(mask, frame, background, 100.0, 60.0, R)
    assert np.linalg.norm(np.asarray(found) - [100.0, 60.0]) < 0.5
    # the mask's own hull would have taken it: a shift of more than a pixel
    ys, xs = np.nonzero(mask)
    m = cv2.moments(cv2.convexHull(np.column_stack([xs, ys]).astype(np.int32)))
    assert m["m10"] / m["m00"] - 100.0 > 1.0


def test_no_outline_where_the_silhouette_runs_into_more_or_off_the_frame_or_is_absent():
    frame, background, mask, _ = _streak()
    person = mask.copy()
    person[:, 95:105] = 255  # a moving person behind the ball, the whole frame's height
    frame_person = frame.copy()
    frame_person[:, 95:105] = 30
    assert outline_centre(person, frame_person, background, 100.0, 90.0, R) is None
    cut = _streak(start=(5.0, 60.0), end=(5.0, 60.0))  # half out of the frame
    assert outline_centre(cut[2], cut[0], cut[1], 7.0, 60.0, R) is None
    assert outline_centre(np.zeros_like(mask), frame, background, 100.0, 90.0, R) is None


def test_colour_centroids_no_outline_moved_take_the_outlines_offset():
    uv = np.array([[10.0, 10.0], [20.5, 19.0], [30.5, 29.0], [40.5, 39.0], [50.0, 50.0],
                   [np.nan, np.nan], [70.0, 70.0]])
    colour = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0], [50.0, 50.0],
                       [np.nan, np.nan], [np.nan, np.nan]])
    outlined = np.array([False, True, True, True, False, False, False])
    out = aligned(uv, colour, outlined)
    np.testing.assert_allclose(out[[0, 4]], [[10.5, 9.0], [50.5, 49.0]])
    np.testing.assert_array_equal(out[1:4], uv[1:4])  # outlined: as they are
    np.testing.assert_array_equal(out[6], uv[6])  # a moving blob's: no colour centroid
    assert np.isnan(out[5]).all()
    few = outlined.copy()
    few[3] = False  # two outlined rows are too few to say the colour model's bias
    np.testing.assert_array_equal(aligned(uv, colour, few), uv)


def test_the_background_is_drawn_once_the_first_frames_ghost_is_gone():
    detector = MotionDetector(MotionSettings(background_every=5))
    frame = np.full((48, 64, 3), 120, np.uint8)
    drawn = []
    for k in range(20):
        detector.mask(frame)
        drawn.append(detector.background())
    first = next(k for k, b in enumerate(drawn) if b is not None)
    assert first == 10  # MOG2's background ratio 0.9: the first frame's weight below 0.1
    assert drawn[first].shape == frame.shape
    assert drawn[first + 4] is drawn[first] and drawn[first + 5] is not drawn[first]


@pytest.mark.parametrize("name", ["a", "b"])
def test_on_a_rendered_clip_the_outlines_are_nearer_the_truth(rendered, name, monkeypatch):
    seq = rendered(name, frames=60)
    scene = load_scene(seq.scene)
    truth = {int(r["frame"]): (float(r["u"]), float(r["v"])) for r in csv.DictReader(open(seq.labels))}

    def errors():
        found = detect_video(seq.video, scene.track.first_bbox, scene.track.bbox_frame)
        out = []
        for k, uv in truth.items():
            rows = found.uv_px[found.frame == k]
            if np.isfinite(rows[0, 0]):
                out.append(np.min(np.linalg.norm(rows - uv, axis=1)))
        return np.median(out)

    outlined = errors()
    monkeypatch.setattr("fgphys.video.detect.outline_centre", lambda *args, **kw: None)
    colour = errors()
    # the render's shading and glare lean the colour centroid: 0.5 px (median) on these
    # clips, the outlines 0.2-0.3 px
    assert outlined < 0.7 * colour, (outlined, colour)

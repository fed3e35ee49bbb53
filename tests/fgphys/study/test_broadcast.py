"""The broadcast-like clips (fgphys.study.broadcast) as `track` meets them: issue 22's goal,
the physics models under 3 px RMS against the rendered truth over every frame where `none`
is over 50 px, and without a box within 1 px of with one; one seed here, ten in the slow
suite (scripts/evaluate_broadcast.py prints the table)."""

from pathlib import Path

import pytest

from tests.fgphys.helpers import load_script

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "evaluate_broadcast.py"
GOAL_PX, NONE_PX, BOXLESS_PX = 3.0, 50.0, 1.0
MODELS = ["none", "bounce-local", "bounce-global"]


def _check(row):
    assert row[("none", "box")][0] > NONE_PX, row
    for model in ("bounce-local", "bounce-global"):
        with_box, without = row[(model, "box")][0], row[(model, "no box")][0]
        assert with_box < GOAL_PX and without < GOAL_PX, row
        assert abs(without - with_box) < BOXLESS_PX, row


def test_one_clip_meets_the_goal(tmp_path, monkeypatch):
    _check(load_script(SCRIPT, monkeypatch).evaluate(1, 50, MODELS, tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(2, 11))
def test_every_clip_meets_the_goal(tmp_path, monkeypatch, seed):
    _check(load_script(SCRIPT, monkeypatch).evaluate(seed, 50, MODELS, tmp_path))


def test_the_clips_are_what_the_issue_asks_for():
    import math

    import numpy as np

    from fgphys.study.broadcast import broadcast_frames, broadcast_spec

    for seed in range(1, 11):
        spec = broadcast_spec(seed)
        ball = spec.ball
        assert (ball.width, ball.height) == (1280, 720) and 5.0 <= ball.radius_px <= 10.0
        (logo,) = ball.distractors
        ratio = math.pi * logo.half_axes_px[0] * logo.half_axes_px[1] / (math.pi * ball.radius_px ** 2)
        assert 5.0 <= ratio <= 20.0 and logo.color_bgr == ball.ball_bgr
        assert 2 <= len(spec.players) <= 3 and len(spec.hidden) == round(0.1 * ball.frames)
    frames = list(broadcast_frames(broadcast_spec(1, frames=12)))
    hidden = set(broadcast_spec(1, frames=12).hidden)
    assert all((label[3] == 0.0) == (k in hidden) for k, (_, label) in enumerate(frames))
    assert frames[0][0].shape == (720, 1280, 3)
    # motion blur, noise and compression: the frames differ from one another everywhere a
    # little, not only where things move
    assert np.median(np.abs(frames[1][0].astype(int) - frames[0][0].astype(int))) > 0

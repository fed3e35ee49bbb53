"""`fgphys track --candidates-png`: the frames a sheet shows (the rejected ones first, then a
spread), and the sheet itself: a PNG of whole tiles, written only with a successful run."""

from pathlib import Path

import cv2
import numpy as np

from fgphys.video.contact_sheet import COLUMNS, TILE_PX, TILES, shown_frames
from tests.fgphys.helpers import run

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
VIDEO, SCENE = EXAMPLES / "bounce2d.mp4", EXAMPLES / "bounce2d.toml"


def test_the_rejected_frames_first_then_a_spread_in_frame_order():
    inlier = np.ones(60)
    inlier[[5, 40, 41]] = 0.0
    inlier[[20, 21]] = np.nan  # nothing seen
    shown = shown_frames(inlier)
    assert len(shown) == TILES and shown == sorted(shown) and len(set(shown)) == TILES
    assert {5, 40, 41} <= set(shown) and shown[0] == 0 and shown[-1] == 59
    many = np.zeros(60)  # more rejected frames than tiles: the first of them
    assert shown_frames(many) == list(range(TILES))
    assert shown_frames(np.ones(3)) == [0, 1, 2]


def test_the_sheet_is_written_with_the_estimate(tmp_path):
    out, sheet = tmp_path / "est.csv", tmp_path / "sheet.png"
    done = run("track", VIDEO, "--config", SCENE, "--model",
               "bounce-local", "--out", out, "--candidates-png", sheet)
    assert done.returncode == 0, done.stderr
    assert f"what the detector saw: {sheet}" in done.stderr
    image = cv2.imread(str(sheet))
    assert image.shape == (TILES // COLUMNS * TILE_PX, COLUMNS * TILE_PX, 3)
    assert image.std() > 10.0  # frames, not blank tiles
    bad = run("track", VIDEO, "--config", SCENE, "--model",
              "bounce-local", "--out", tmp_path / "e2.csv", "--candidates-png",
              tmp_path / "missing" / "sheet.png")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "e2.csv").exists()

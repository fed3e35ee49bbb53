"""Labels for `shared/data/real/thrown-green-ball.mp4`, frames 20-35 (its flight), made from
the pixels by two methods that share nothing with `fgphys track`'s detector (no colour
model, no MOG2, no physics), written as two files `fgphys score` reads:

- `examples/green-ball.labels.csv`, the outline: each frame's difference from the video's
  median frame (the wall without the ball: the ball is in any pixel in a few of the 60
  frames), summed over the colour channels; the pixels differing by more than a quarter
  of the ball's own difference (its 90th percentile), the region holding the ball, its
  convex hull (which fills the ball's lit side, nearly the wall's colour); the label is
  the hull's centroid: the centre of a sharp ball, the middle of a blur streak.
- `examples/green-ball.labels-blurfit.csv`, a motion-blur model: a disc of radius r swept
  at constant speed along a segment over the exposure, blurred by 1 px, scaled and offset,
  fitted to the same difference image by robust least squares (scipy); the label is the
  segment's middle, the ball at mid-exposure.

The two differ by about 1 px RMS, mostly across the flight (u): the ball is lit from one
side, and its lit side is nearly the wall's colour, so where its outline runs there is a
matter of method. `--sheet FILE.png` draws each frame's hull and both labels (2x) to check
by eye.

    PYTHONPATH=. python scripts/label_green_ball.py [--sheet labels.png]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from fgphys.video.reading import frames

ROOT = Path(__file__).resolve().parents[1]
VIDEO = ROOT.parent / "shared" / "data" / "real" / "thrown-green-ball.mp4"
FRAMES = range(20, 36)
APEX = 26  # a sharp frame: the ball is the biggest region that differs from the wall
DIFFERS = 40.0  # summed over three channels: well above the video's noise (about 10)
QUARTER = 0.25
SWEEP_SAMPLES = 24  # disc positions along the blur model's segment


def difference_images(video: Path) -> tuple[list[np.ndarray], float]:
    shots = [frame.astype(np.float32) for frame in frames(video)]
    median = np.median(np.asarray(shots), axis=0)
    capture = cv2.VideoCapture(str(video))
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    capture.release()
    return [np.abs(shot - median).sum(axis=2) for shot in shots], fps


def _regions(binary: np.ndarray):
    _, labels, stats, centroids = cv2.connectedComponentsWithStats(binary.astype(np.uint8))
    return labels, stats[1:], centroids[1:]


def _roundness(region: np.ndarray) -> float:
    """4 pi area / perimeter^2: 1 for a disc, less for a hand or a streak."""
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    return 4.0 * np.pi * cv2.contourArea(contour) / max(cv2.arcLength(contour, True) ** 2, 1.0)


def rough_centres(diffs: list[np.ndarray]) -> dict[int, tuple[float, float]]:
    """The apex's roundest region (the ball; the hand moves too), then each labelled
    frame's region nearest the one before it, from the apex outwards."""
    labels, stats, centroids = _regions(diffs[APEX] > DIFFERS)
    sizable = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] > 300)
    ball = max(sizable, key=lambda i: _roundness(labels == i + 1))
    rough = {APEX: tuple(centroids[ball])}
    for order in (range(APEX + 1, FRAMES.stop), range(APEX - 1, FRAMES.start - 1, -1)):
        previous = rough[APEX]
        for k in order:
            _, stats, centroids = _regions(diffs[k] > DIFFERS)
            big = stats[:, cv2.CC_STAT_AREA] > 300
            near = np.argmin(np.where(big, np.linalg.norm(centroids - previous, axis=1), np.inf))
            rough[k] = previous = tuple(centroids[near])
    return rough


def outline_label(diff: np.ndarray, rough) -> tuple[tuple[float, float], np.ndarray]:
    labels, _, _ = _regions(diff > DIFFERS)
    u, v = int(round(rough[0])), int(round(rough[1]))
    ball = labels == labels[v, u]
    level = QUARTER * np.percentile(diff[ball], 90)
    labels, _, _ = _regions(diff > level)
    ys, xs = np.nonzero(labels == labels[v, u])
    hull = cv2.convexHull(np.column_stack([xs, ys]).astype(np.int32))
    m = cv2.moments(hull)
    return (m["m10"] / m["m00"], m["m01"] / m["m00"]), hull


def _swept_disc(p, shape, x0, y0):
    u0, v0, u1, v1, r, scale, offset = p
    ys, xs = np.mgrid[y0:y0 + shape[0], x0:x0 + shape[1]].astype(np.float64)
    cover = np.zeros(shape)
    for s in (np.arange(SWEEP_SAMPLES) + 0.5) / SWEEP_SAMPLES:
        cover += np.clip(r - np.hypot(xs - (u0 + s * (u1 - u0)), ys - (v0 + s * (v1 - v0)))
                         + 0.5, 0.0, 1.0)
    return offset + scale * cv2.GaussianBlur(cover / SWEEP_SAMPLES, (0, 0), 1.0)


def blur_fit_label(diff: np.ndarray, start) -> tuple[float, float]:
    u, v = start
    x0, y0 = int(u) - 45, max(int(v) - 100, 0)
    crop = diff[y0:int(v) + 100, x0:int(u) + 46].astype(np.float64)
    column = crop[:, int(u) - x0 - 5:int(u) - x0 + 6].mean(axis=1)
    extent = np.flatnonzero(column > 0.3 * column.max())
    half = max((extent[-1] - extent[0]) / 2.0 - 19.0, 1.0)
    p0 = [u, v - half, u, v + half, 19.0, np.percentile(crop, 99), np.median(crop)]
    fit = least_squares(lambda p: (_swept_disc(p, crop.shape, x0, y0) - crop).ravel(), p0,
                        loss="soft_l1", f_scale=20.0, x_scale=[1, 1, 1, 1, 1, 50, 5])
    u0, v0, u1, v1 = fit.x[:4]
    return 0.5 * (u0 + u1), 0.5 * (v0 + v1)


def _write(path: Path, labels: dict, fps: float) -> None:
    with open(path, "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(["frame", "t", "u", "v"])
        for k, (u, v) in sorted(labels.items()):
            writer.writerow([k, repr(k / fps), f"{u:.2f}", f"{v:.2f}"])


def _sheet(path: Path, video: Path, outline: dict, hulls: dict, fitted: dict) -> None:
    shots = {k: frame for k, frame in enumerate(frames(video)) if k in outline}
    tiles = []
    for k in FRAMES:
        u, v = outline[k]
        x0, y0 = int(u) - 50, max(int(v) - 100, 0)
        tile = shots[k][y0:y0 + 200, x0:x0 + 100].copy()
        tile = cv2.resize(tile, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
        cv2.polylines(tile, [2 * (hulls[k] - [x0, y0])], True, (255, 0, 0), 1)
        for (lu, lv), colour in ((outline[k], (255, 0, 0)), (fitted[k], (0, 0, 255))):
            cv2.drawMarker(tile, (int(2 * (lu - x0)), int(2 * (lv - y0))), colour,
                           cv2.MARKER_CROSS, 12, 1)
        cv2.putText(tile, str(k), (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
        tiles.append(cv2.copyMakeBorder(tile, 0, 400 - tile.shape[0], 0, 0, cv2.BORDER_CONSTANT))
    rows = [np.hstack(tiles[i:i + 8]) for i in range(0, len(tiles), 8)]
    cv2.imwrite(str(path), np.vstack(rows))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sheet", type=Path, help="FILE.png: the hulls and labels, to check")
    args = parser.parse_args(argv)
    diffs, fps = difference_images(VIDEO)
    rough = rough_centres(diffs)
    outline, hulls, fitted = {}, {}, {}
    for k in FRAMES:
        outline[k], hulls[k] = outline_label(diffs[k], rough[k])
        fitted[k] = blur_fit_label(diffs[k], outline[k])
    _write(ROOT / "examples" / "green-ball.labels.csv", outline, fps)
    _write(ROOT / "examples" / "green-ball.labels-blurfit.csv", fitted, fps)
    gap = np.array([np.subtract(outline[k], fitted[k]) for k in FRAMES])
    print(f"frames {FRAMES.start}-{FRAMES.stop - 1}: outline - blur fit, mean "
          f"({gap[:, 0].mean():+.2f}, {gap[:, 1].mean():+.2f}) px, RMS "
          f"{np.sqrt(np.mean(np.sum(gap ** 2, axis=1))):.2f} px")
    if args.sheet:
        _sheet(args.sheet, VIDEO, outline, hulls, fitted)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What the detector saw, as one PNG (`fgphys track --candidates-png FILE.png`): a contact
sheet of frames, each a window around the estimate, enlarged, with every candidate of that
frame drawn (the chosen one green where it is an inlier, red where the smoother rejected it;
the others orange) and the estimate as a blue circle of the ball's size. The frames shown
are those with a rejected candidate first, then an even spread of the rest, in order; each
tile says its frame and what happened there, so a user sees why a frame was rejected."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from fgphys.io.atomic import commit, discard, temporary_beside
from fgphys.video.reading import frames

TILES = 16
COLUMNS = 4
TILE_PX = 240
WINDOW_RADII = 8.0  # the window around the estimate, in ball radii each side
MIN_WINDOW_PX = 48
CHOSEN_BGR, REJECTED_BGR, OTHER_BGR, ESTIMATE_BGR = (60, 200, 60), (40, 40, 230), (0, 160, 255), \
    (230, 120, 30)


def shown_frames(inlier: np.ndarray, count: int = TILES) -> list[int]:
    """The frames on the sheet: every one with a rejected candidate first (up to `count`),
    then an even spread of the others; in frame order."""
    rejected = list(np.flatnonzero(inlier == 0.0)[:count])
    rest = [k for k in range(len(inlier)) if k not in set(rejected)]
    room = count - len(rejected)
    if room > 0 and rest:
        pick = np.unique(np.linspace(0, len(rest) - 1, min(room, len(rest))).round().astype(int))
        rejected += [rest[i] for i in pick]
    return sorted(int(k) for k in rejected)


def write_contact_sheet(path: str | Path, video: str | Path, result) -> None:
    """The sheet of a fgphys.video.track.TrackResult, written atomically as PNG."""
    wanted = shown_frames(result.estimate.inlier)
    tiles = {}
    for k, frame in enumerate(frames(video)):
        if k in wanted:
            tiles[k] = _tile(frame, k, result)
        if len(tiles) == len(wanted):
            break
    blank = np.zeros((TILE_PX, TILE_PX, 3), np.uint8)
    cells = [tiles[k] for k in wanted] + [blank] * (-len(wanted) % COLUMNS)
    rows = [np.hstack(cells[i:i + COLUMNS]) for i in range(0, len(cells), COLUMNS)]
    ok, png = cv2.imencode(".png", np.vstack(rows))
    tmp = temporary_beside(path)
    try:
        Path(tmp).write_bytes(png.tobytes())
        commit(tmp, path)
    except BaseException:
        discard(tmp)
        raise


def _tile(frame: np.ndarray, k: int, result) -> np.ndarray:
    """Frame k's window around its estimate, enlarged to TILE_PX, with its marks."""
    radius = result.detections.radius_px
    half = max(WINDOW_RADII * radius, MIN_WINDOW_PX / 2)
    height, width = frame.shape[:2]
    u, v = result.uv_px[k]
    # the window stays inside the frame where the estimate is near an edge or beyond it
    cu = float(np.clip(u, half, max(width - half, half)))
    cv_ = float(np.clip(v, half, max(height - half, half)))
    x0, y0 = int(round(cu - half)), int(round(cv_ - half))
    side = int(round(2 * half))
    window = np.zeros((side, side, 3), np.uint8)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + side, width), min(y0 + side, height)
    window[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = frame[sy0:sy1, sx0:sx1]
    scale = TILE_PX / side
    tile = cv2.resize(window, (TILE_PX, TILE_PX), interpolation=cv2.INTER_LINEAR)
    to_tile = lambda p: (int(round((p[0] - x0 + 0.5) * scale - 0.5)),
                         int(round((p[1] - y0 + 0.5) * scale - 0.5)))
    status = _mark_candidates(tile, k, result, to_tile, max(int(radius * scale), 3))
    cv2.circle(tile, to_tile((u, v)), max(int(radius * scale), 3), ESTIMATE_BGR, 1, cv2.LINE_AA)
    cv2.putText(tile, f"{k}: {status}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255),
                1, cv2.LINE_AA)
    return tile


def _mark_candidates(tile, k: int, result, to_tile, size: int) -> str:
    """Frame k's candidates drawn on its tile; what happened there, in a word or two."""
    detections, estimate = result.detections, result.estimate
    rows = np.flatnonzero((detections.frame == k) & np.isfinite(detections.uv_px[:, 0]))
    chosen = estimate.chosen_row[k]
    for row in rows:
        if row == chosen:
            continue
        cv2.drawMarker(tile, to_tile(detections.uv_px[row]), OTHER_BGR, cv2.MARKER_TILTED_CROSS,
                       size, 1, cv2.LINE_AA)
    if chosen < 0:
        return "no candidate"
    flag = estimate.inlier[k]
    cv2.drawMarker(tile, to_tile(detections.uv_px[chosen]),
                   CHOSEN_BGR if flag == 1.0 else REJECTED_BGR, cv2.MARKER_CROSS, size, 2,
                   cv2.LINE_AA)
    what = "inlier" if flag == 1.0 else "rejected"
    return f"{what}, {len(rows)} candidate{'s' if len(rows) != 1 else ''}"

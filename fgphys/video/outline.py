"""Where a moving ball is, from its outline rather than its colours. A colour centroid
leans toward the ball's best-matching pixels: its lit side in a sharp frame, the saturated
end of a blur streak (a streak's colours fade where the ball spent less of the exposure, and
blend with the background). The silhouette holds the whole ball over the whole exposure:
`outline_centre` places a candidate at the centre of the moving silhouette under it. Where
there is none (the ball at rest or hidden, touching something else that moves, MOG2's first
frames), the colour centroid stays, moved by the offset the outlines showed in the other
frames (`aligned`), so that one track does not mix two biases."""

from __future__ import annotations

import math

import cv2
import numpy as np

from fgphys.video.motion import MotionSettings, principal_radii

OUTLINE_REACH_RADII = 6.0  # a streak up to five diameters long is outlined whole
# a codec's ringing beside an edge reaches about 9% of its step (the Gibbs overshoot), more
# at low bitrates: what moves but differs from the background by less than this fraction
# of the ball's own contrast is not taken as the ball's outline
RINGING_FRACTION = 0.2
MIN_ALIGNING_ROWS = 3  # outlined colour candidates the offset is the median of


def outline_centre(mask: np.ndarray, frame_bgr: np.ndarray, background_bgr: np.ndarray,
                   u: float, v: float, radius_px: float,
                   settings: MotionSettings = MotionSettings()) -> tuple[float, float] | None:
    """The centre of the moving silhouette under (u, v): the centroid of its convex hull,
    or None where there is no ball-shaped one. The silhouette: what moves (`mask`, MOG2's)
    and differs from the background by more than RINGING_FRACTION of the ball's contrast
    (the median over its disc at (u, v)). A symmetric streak's middle is the ball
    at mid-exposure; the hull fills what the mask missed inside the outline (a highlight
    the colour of the wall). None (keep the colour's) where the ball is not in the mask (at
    rest, or hidden), or its silhouette runs into something else that moves or off the
    frame (touches the window's edge), or is no ball's shape."""
    r = radius_px
    reach = int(math.ceil(OUTLINE_REACH_RADII * r))
    height, width = mask.shape
    cu, cv_ = int(round(u)), int(round(v))
    x0, y0 = max(cu - reach, 0), max(cv_ - reach, 0)
    x1, y1 = min(cu + reach + 1, width), min(cv_ + reach + 1, height)
    if not (x0 <= cu < x1 and y0 <= cv_ < y1):
        return None
    reach_disc = int(math.ceil(r))  # most proposals (a logo, the wall) do not move: cheaply
    if not mask[max(cv_ - reach_disc, 0):cv_ + reach_disc + 1,
                max(cu - reach_disc, 0):cu + reach_disc + 1].any():
        return None
    contrast = np.abs(frame_bgr[y0:y1, x0:x1].astype(np.int16)
                      - background_bgr[y0:y1, x0:x1].astype(np.int16)).sum(axis=2)
    disc = _disc_mask(contrast.shape, u - x0, v - y0, r)
    ball = float(np.median(contrast[disc]))
    silhouette = ((mask[y0:y1, x0:x1] > 0) & (contrast > RINGING_FRACTION * ball)).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(silhouette, connectivity=8)
    # the pieces under the ball's disc: a ball the mask holds in pieces (a slow one, partly
    # learnt into the background) is all of them
    on_disc = np.unique(labels[disc])
    on_disc = on_disc[on_disc > 0]
    if not len(on_disc):
        return None
    left, top = stats[on_disc, 0].min(), stats[on_disc, 1].min()
    right = (stats[on_disc, 0] + stats[on_disc, 2]).max()
    bottom = (stats[on_disc, 1] + stats[on_disc, 3]).max()
    if left == 0 or top == 0 or right == x1 - x0 or bottom == y1 - y0:
        return None  # the window's edge, or the frame's: part of the outline is not seen
    ys, xs = np.nonzero(np.isin(labels, on_disc))
    moments = cv2.moments(cv2.convexHull(np.column_stack([xs, ys]).astype(np.int32)))
    if moments["m00"] <= 0:
        return None
    r_small, r_large = principal_radii(moments)
    if not r / settings.radius_factor <= r_small <= r * settings.radius_factor \
            or r_large > 5.0 * r_small:
        return None
    return x0 + moments["m10"] / moments["m00"], y0 + moments["m01"] / moments["m00"]


def _disc_mask(shape, u: float, v: float, radius_px: float) -> np.ndarray:
    """Boolean (h, w): the pixels within radius_px of (u, v)."""
    ys, xs = np.ogrid[:shape[0], :shape[1]]
    return (xs - u) ** 2 + (ys - v) ** 2 <= radius_px ** 2


def aligned(uv_px: np.ndarray, colour_uv_px: np.ndarray, outlined: np.ndarray) -> np.ndarray:
    """(N, 2) candidates with the colour centroids that kept their place (finite
    `colour_uv_px`, not `outlined`) moved by the median offset of the outlined ones from
    their colour centroids: the colour model's bias for this ball and light. Unchanged
    where fewer than MIN_ALIGNING_ROWS were outlined."""
    colour = np.isfinite(colour_uv_px[:, 0])
    both = colour & outlined
    if np.count_nonzero(both) < MIN_ALIGNING_ROWS:
        return uv_px
    offset = np.median(uv_px[both] - colour_uv_px[both], axis=0)
    out = uv_px.copy()
    out[colour & ~outlined] += offset
    return out

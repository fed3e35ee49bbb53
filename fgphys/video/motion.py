"""What moves in a video: OpenCV's MOG2 background subtractor gives each frame a foreground
mask, and its ball-sized blobs are candidate balls (`blobs`), found without any model of the
ball's colour. Where a colour model exists (fgphys.video.detect), the mask also weighs its
candidates by how much of each moves: a static ball-coloured shape (a logo, a painted
ball) is background within a few frames and loses to the ball that moves. A ball at rest
joins the background too, after MOG2's history; its colour match then carries it alone.
The mask and MOG2's background image also outline a moving ball (fgphys.video.outline)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class MotionSettings:
    history: int = 120  # frames MOG2 averages its background over (4 s at 30 fps)
    var_threshold: float = 25.0  # squared Mahalanobis distance to the background: 5 sigmas
    # a blob's radius (half its smaller axis, blur stretching the other): bounds in pixels
    # where the ball's size is not known, and the factor around it where it is
    min_radius_px: float = 2.5
    max_radius_px: float = 40.0
    radius_factor: float = 2.0
    max_candidates: int = 8  # per frame, the most ball-like blobs
    # a blob this size is sure to be more than sensor noise or a flicker (see `blobs`)
    sure_radius_px: float = 4.0
    # a candidate's colour score is scaled by floor + (1 - floor) * its moving fraction
    static_floor: float = 0.5
    # MOG2's background image, for the outline's contrast, is redrawn this often (frames):
    # it changes over `history` frames, and drawing it costs as much as a frame's apply
    background_every: int = 10


@dataclass(frozen=True)
class Blobs:
    """One frame's moving blobs, most ball-like first."""

    uv_px: np.ndarray  # (k, 2) centroids
    radius_px: np.ndarray  # (k,) half the smaller principal axis
    score: np.ndarray  # (k,) in (0, 1]: how much of the blob's ellipse it fills

    def __len__(self) -> int:
        return len(self.score)


class MotionDetector:
    """The foreground mask of each frame in turn (a frame's mask depends on those before)."""

    def __init__(self, settings: MotionSettings = MotionSettings()):
        self.settings = settings
        self._subtractor = cv2.createBackgroundSubtractorMOG2(
            history=settings.history, varThreshold=settings.var_threshold, detectShadows=False)
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        self._seen = 0
        # MOG2 starts from the first frame, ball and all: until the wall's weight where the
        # ball first was passes backgroundRatio, the mask holds a ghost of the ball there,
        # joined to the ball while it is near (5-6 frames on the rendered clips). The
        # masks are trusted after 1 / (1 - backgroundRatio) frames, 10 by default
        self._learning_frames = math.ceil(1.0 / (1.0 - self._subtractor.getBackgroundRatio()))
        self._background, self._drawn_at = None, -1

    @property
    def learnt(self) -> bool:
        """Whether the masks now show what moves, free of the first frame's ghosts."""
        return self._seen > self._learning_frames

    def background(self) -> np.ndarray | None:
        """The background learnt so far (BGR uint8), redrawn every `background_every`
        frames; None until `learnt`."""
        if not self.learnt:
            return None
        if self._background is None or self._seen - self._drawn_at >= self.settings.background_every:
            self._background, self._drawn_at = self._subtractor.getBackgroundImage(), self._seen
        return self._background

    def mask(self, frame_bgr: np.ndarray) -> np.ndarray:
        """uint8 0/255: what differs from the background learnt so far. Opened by 3 px:
        sensor noise and compression speckle are single pixels, a ball is not."""
        self._seen += 1
        raw = self._subtractor.apply(frame_bgr)
        return cv2.morphologyEx(raw, cv2.MORPH_OPEN, self._kernel)


def blobs(mask: np.ndarray, settings: MotionSettings = MotionSettings(),
          radius_px: float | None = None) -> Blobs:
    """The mask's regions whose size fits a ball (`radius_px` within
    `radius_factor` where it is known), scored by how well they fill the ellipse of their
    second moments (a disc or a blur streak fills it, a person's silhouette does not) and
    by their size (1 - exp(-(r / sure_radius_px)^2): a speck is less surely a ball)."""
    low, high = settings.min_radius_px, settings.max_radius_px
    if radius_px is not None:
        low = max(low, radius_px / settings.radius_factor)
        high = radius_px * settings.radius_factor
    # the outer contours' polygon moments: 30 times faster than labelling the frame's
    # pixels (a 1280x720 mask), holes filled, as a ball's highlight should be
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    found = []
    for contour in contours:
        moments = cv2.moments(contour)
        area = moments["m00"]
        # the ellipse's smaller axis is at least a ball's, and a streak is at most about
        # eight radii long: an area test before the moments' axes saves most of the work
        if area < math.pi * low * low * 0.5 or area > 8.0 * math.pi * high * high:
            continue
        r_small, r_large = principal_radii(moments)
        if not low <= r_small <= high or r_large > 4.0 * max(r_small, 1.0) + r_small:
            continue
        fill = min(area / (math.pi * max(r_small * r_large, 1e-9)), 1.0)
        # a speck fills its ellipse as well as a ball does: the smaller, the less sure
        sure = 1.0 - math.exp(-(r_small / settings.sure_radius_px) ** 2)
        found.append((moments["m10"] / area, moments["m01"] / area, r_small, fill * sure))
    found.sort(key=lambda b: -b[3])
    found = found[:settings.max_candidates]
    table = np.asarray(found, dtype=float).reshape(-1, 4)
    return Blobs(table[:, :2], table[:, 2], table[:, 3])


def principal_radii(moments: dict) -> tuple[float, float]:
    """Twice the square roots of a region's principal second moments (cv2.moments): a
    uniform disc of radius r has variance r^2/4 along any axis, so both are r for a disc;
    motion blur stretches the larger only."""
    mu20, mu02, mu11 = (moments[k] / moments["m00"] for k in ("mu20", "mu02", "mu11"))
    spread = math.sqrt(0.25 * (mu20 - mu02) ** 2 + mu11 ** 2)
    small, large = 0.5 * (mu20 + mu02) - spread, 0.5 * (mu20 + mu02) + spread
    return 2.0 * math.sqrt(max(small, 0.0)), 2.0 * math.sqrt(max(large, 0.0))

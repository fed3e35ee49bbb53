"""The ball's appearance and its candidate positions in a frame, by colour histograms (paper
section IV-B). The model is a normalised hue-saturation histogram of the ball, learnt from
a box around it in one frame: the box's colours are weighed against a ring of background
around it, so that background pixels inside a loose box do not enter the model. In each
frame the ball's colours are back-projected, the back-projection summed over a ball-sized
window, and the densest windows (non-maximum suppression over a ball's radius) proposed;
each proposal moves to the centroid of the back-projection under it (mean shift) and is
scored by the Bhattacharyya distance between the histogram of the ball-sized disc there
and the model, score = 1 - distance, and, given the frame's foreground mask, by how much of
it moves; the best-scored proposals are the candidates. Given MOG2's background too, a
moving proposal is first placed at the centre of its outline (fgphys.video.outline)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from fgphys.errors import InputError
from fgphys.video.motion import principal_radii
from fgphys.video.outline import outline_centre

H_RANGE = (0, 180)  # OpenCV's 8-bit hue
S_RANGE = (0, 256)
MAX_RAW_PEAKS = 500  # local maxima looked at per frame, strongest first
WEIGHT_POWER = 4.0  # weight ~ distance^-4: see match_weights
MIN_TYPICAL_DISTANCE = 0.02  # a perfect match everywhere must not make every weight tiny
MIN_WEIGHT = 1e-4  # weights stay positive (an observation's sigma finite)
BLOB_REACH_RADII = 4.0  # a blur streak up to about three diameters long is followed whole
BLOB_MAX_AREAS = 4.0  # a blob bigger than this many ball discs is not one ball
BLOB_LEVEL = 25  # back-projection (of 255) above which a pixel in the box counts as ball


@dataclass(frozen=True)
class DetectorSettings:
    hue_bins: int = 16
    saturation_bins: int = 16
    # histograms are smoothed over neighbouring bins (Gaussian, in bins): a shade of the
    # ball's colour one bin off is still ball-like, only a little less
    smoothing_bins: float = 1.0
    # below this saturation (of 255) hue is noise (greys, whites, glare): their hues merge
    grey_saturation: int = 16
    max_candidates: int = 4  # per frame, the best matches among
    proposals: int = 12  # the densest windows
    # a bin is the ball's if it is this many times denser in the box than in the ring
    foreground_ratio: float = 2.0
    ring_scale: float = 2.0  # the background ring: the box grown by this factor
    min_score: float = 0.25  # candidates matching worse than this are not reported
    # nor those matching worse than this fraction of the frame's best: a ball-coloured
    # object that matches less well than the ball is reported only while the ball is
    # hidden or poorly seen, as the paper's black bag was
    relative_score: float = 0.85
    # a window must hold at least this fraction of the ball's own back-projection mass
    min_mass: float = 0.15
    centroid_iterations: int = 3  # mean-shift steps from the peak to the centroid


@dataclass(frozen=True)
class BallModel:
    histogram: np.ndarray  # (hue_bins, saturation_bins) float32, sums to 1: the ball's colours
    backprojection: np.ndarray  # same shape, float32 0..255: how ball-like each colour is
    radius_px: float  # the ball's apparent radius in the model frame
    center_px: tuple[float, float]  # where the ball was found inside the box
    mass: float  # back-projection summed over the ball's window in the model frame
    settings: DetectorSettings


@dataclass(frozen=True)
class Candidates:
    """One frame's candidate ball positions, best score first."""

    uv_px: np.ndarray  # (k, 2) float
    score: np.ndarray  # (k,) in (0, 1]: 1 - Bhattacharyya distance to the model
    # (k, 2) where the colour model proposed each (NaN: a moving blob did), and whether
    # its outline moved it (fgphys.video.outline)
    colour_uv_px: np.ndarray | None = None
    outlined: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.score)


def check_bbox(bbox, frame_shape, source: str = "scene") -> tuple[int, int, int, int]:
    """`[track] first_bbox` as whole pixels (x, y, w, h) inside a frame of `frame_shape`."""
    if (not isinstance(bbox, (list, tuple)) or len(bbox) != 4
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in bbox)):
        raise InputError(f"track.first_bbox: expected [x, y, w, h] in pixels, got {bbox!r}", source)
    x, y, w, h = (int(round(v)) for v in bbox)
    height, width = frame_shape[:2]
    if w < 3 or h < 3:
        raise InputError(f"track.first_bbox: {w}x{h} px is too small to hold a ball", source)
    if x < 0 or y < 0 or x + w > width or y + h > height:
        raise InputError(f"track.first_bbox: [{x}, {y}, {w}, {h}] is not inside the "
                         f"{width}x{height} frame", source)
    return x, y, w, h


def _hs(frame_bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)


def _histogram(hsv: np.ndarray, settings: DetectorSettings, mask=None) -> np.ndarray:
    """Hue-saturation histogram, smoothed across bins (hue wraps round), summing to 1."""
    hist = cv2.calcHist([hsv], [0, 1], mask, [settings.hue_bins, settings.saturation_bins],
                        [*H_RANGE, *S_RANGE])
    return _smoothed(hist, settings)


def _weighted_histogram(hsv: np.ndarray, weight: np.ndarray, settings: DetectorSettings):
    """The same, each pixel counted with its weight."""
    h = (hsv[..., 0].astype(np.int64) * settings.hue_bins) // H_RANGE[1]
    s = (hsv[..., 1].astype(np.int64) * settings.saturation_bins) // S_RANGE[1]
    flat = np.bincount((h * settings.saturation_bins + s).ravel(), weights=weight.ravel(),
                       minlength=settings.hue_bins * settings.saturation_bins)
    return _smoothed(flat.reshape(settings.hue_bins, settings.saturation_bins).astype(np.float32),
                     settings)


def _smoothed(hist: np.ndarray, settings: DetectorSettings) -> np.ndarray:
    """Greys merged across hue, smoothed across bins, normalised."""
    greys = int(math.ceil(settings.grey_saturation * settings.saturation_bins / S_RANGE[1]))
    if greys:
        # a grey's hue is noise: all hues of a grey are one colour
        hist[:, :greys] = hist[:, :greys].mean(axis=0, keepdims=True)
    if settings.smoothing_bins > 0:
        pad = int(math.ceil(3 * settings.smoothing_bins))
        wrapped = np.pad(hist, ((pad, pad), (0, 0)), mode="wrap")
        wrapped = cv2.GaussianBlur(wrapped, (0, 0), settings.smoothing_bins,
                                   borderType=cv2.BORDER_REPLICATE)
        hist = np.ascontiguousarray(wrapped[pad:-pad])
    total = float(hist.sum())
    return hist / total if total > 0 else hist


def _centre_weights(h: int, w: int) -> np.ndarray:
    """Epanechnikov weights over a box: 1 at its centre, 0 at the corners. A box drawn
    around a ball has the ball in its middle and any background in its corners."""
    ys = (np.arange(h) + 0.5) / h * 2.0 - 1.0
    xs = (np.arange(w) + 0.5) / w * 2.0 - 1.0
    r2 = (xs[None, :] ** 2 + ys[:, None] ** 2) / 2.0
    return np.clip(1.0 - r2, 0.0, None)


def learn_ball(frame_bgr: np.ndarray, bbox, settings: DetectorSettings = DetectorSettings(),
               source: str = "scene") -> BallModel:
    """The ball's model from the box (x, y, w, h) around it in `frame_bgr`."""
    return learn_ball_in([frame_bgr], [bbox], settings, source)


def learn_ball_in(frames_bgr, bboxes, settings: DetectorSettings = DetectorSettings(),
                  source: str = "scene") -> BallModel:
    """The ball's model from boxes around it in several frames (the first the one its size
    and place are measured in): the colours common to the boxes and rarer in their rings
    are the ball's, so a background that is behind the ball in one frame only (a player)
    does not become the ball's colour."""
    boxes = [check_bbox(bbox, frame.shape, source) for frame, bbox in zip(frames_bgr, bboxes)]
    hsvs = [_hs(frame) for frame in frames_bgr]
    box = np.mean([_weighted_histogram(hsv[y:y + h, x:x + w], _centre_weights(h, w), settings)
                   for hsv, (x, y, w, h) in zip(hsvs, boxes)], axis=0)
    ring = np.mean([_ring_histogram(hsv, bbox, settings) for hsv, bbox in zip(hsvs, boxes)],
                   axis=0)
    # Colours as common around the box as in it are background inside the box.
    ball_bins = box > settings.foreground_ratio * ring
    if not ball_bins.any():
        raise InputError("track.first_bbox: nothing in the box stands out from its "
                         "surroundings; is the ball inside it?", source)
    likely = np.where(ball_bins, box, 0.0)
    lut = (255.0 * likely / likely.max()).astype(np.float32)
    blobs = [_ball_pixels(hsv, bbox, lut) for hsv, bbox in zip(hsvs, boxes)]
    if blobs[0] is None:
        raise InputError("track.first_bbox: no ball-coloured blob inside the box", source)
    radius, center = _blob_size(blobs[0], boxes[0])
    # The model proper: the histogram of the ball's own pixels, which every candidate's
    # window is compared with.
    histogram = np.mean([_histogram(hsv, settings, mask) for hsv, mask in zip(hsvs, blobs)
                         if mask is not None], axis=0).astype(np.float32)
    reach = _window(radius) // 2
    cu, cv_ = int(round(center[0])), int(round(center[1]))
    bp = _backproject(hsvs[0], lut)
    mass = float(bp[max(cv_ - reach, 0):cv_ + reach + 1, max(cu - reach, 0):cu + reach + 1].sum())
    return BallModel(histogram, lut, radius, center, max(mass, 1.0), settings)


def _ring_histogram(hsv: np.ndarray, bbox, settings: DetectorSettings) -> np.ndarray:
    """The colours of a ring of background around the box: the box grown by ring_scale."""
    x, y, w, h = bbox
    height, width = hsv.shape[:2]
    grow_w, grow_h = (settings.ring_scale - 1.0) * w / 2.0, (settings.ring_scale - 1.0) * h / 2.0
    ring_mask = np.zeros((height, width), np.uint8)
    ring_mask[max(int(y - grow_h), 0):min(int(y + h + grow_h), height),
              max(int(x - grow_w), 0):min(int(x + w + grow_w), width)] = 255
    ring_mask[y:y + h, x:x + w] = 0
    if not ring_mask.any():
        return np.zeros((settings.hue_bins, settings.saturation_bins), np.float32)
    return _histogram(hsv, settings, ring_mask)


def _ball_pixels(hsv: np.ndarray, bbox, lut: np.ndarray) -> np.ndarray | None:
    """A frame-sized mask of the ball's blob inside the box, or None where there is none."""
    x, y, w, h = bbox
    blob = _central_blob(_backproject(np.ascontiguousarray(hsv[y:y + h, x:x + w]), lut))
    if blob is None:
        return None
    mask = np.zeros(hsv.shape[:2], np.uint8)
    mask[y:y + h, x:x + w] = blob
    return mask


def _blob_size(mask: np.ndarray, bbox) -> tuple[float, tuple[float, float]]:
    """The ball's radius and centre from its blob. A uniform disc of radius r has variance
    r^2/4 along any axis; motion blur stretches the blob along one axis only, so the
    smaller principal variance gives the radius. (The blob's holes, such as a highlight,
    are filled.)"""
    moments = cv2.moments(mask, binaryImage=True)
    radius = max(principal_radii(moments)[0], 1.5)
    return radius, (moments["m10"] / moments["m00"], moments["m01"] / moments["m00"])


def _central_blob(bp: np.ndarray) -> np.ndarray | None:
    """Of the regions of likely-ball pixels, the one with the most centre-weighted mass
    (the ball, not a ball-coloured corner of the box), with its holes filled."""
    _, binary = cv2.threshold(bp, BLOB_LEVEL, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(binary.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    weights = _centre_weights(*bp.shape)
    best, best_mass = None, 0.0
    for contour in contours:
        mask = np.zeros(bp.shape, np.uint8)
        cv2.drawContours(mask, [contour], -1, 255, thickness=-1)
        mass = float((weights * (mask > 0)).sum())
        if mass > best_mass:
            best, best_mass = mask, mass
    return best


def _window(radius_px: float) -> int:
    """Odd side of the square window a ball of this radius fits in."""
    return 2 * int(round(radius_px)) + 1


def _backproject(hsv: np.ndarray, lut: np.ndarray) -> np.ndarray:
    return cv2.calcBackProject([hsv], [0, 1], lut, [*H_RANGE, *S_RANGE], 1)


def detect(frame_bgr: np.ndarray, model: BallModel, moving: np.ndarray | None = None,
           static_floor: float = 0.5, extra_uv_px: np.ndarray | None = None,
           background: np.ndarray | None = None) -> Candidates:
    """Candidate ball positions in one frame, best score first. With `moving`, the frame's
    foreground mask (fgphys.video.motion), each match's score is scaled by static_floor +
    (1 - static_floor) times the fraction of its disc that moves, and, with `background`
    (the background subtractor's image) too, each proposal moves to the centre of the
    moving silhouette under it (fgphys.video.outline). `extra_uv_px` (k, 2) are more
    places to propose (the moving ball-sized blobs), scored as the others."""
    s = model.settings
    hsv = _hs(frame_bgr)
    bp = _backproject(hsv, model.backprojection)
    win = _window(model.radius_px)
    density = cv2.boxFilter(bp, cv2.CV_32F, (win, win), normalize=False)
    peaks = _peaks(density, model.radius_px, s.proposals, s.min_mass * model.mass)
    r = model.radius_px
    disc = _disc(r)
    uv, scores, origins, outlined = [], [], [], []
    colour = [_blob_centroid(bp, *_centroid(bp, float(u0), float(v0), r,
                                            s.centroid_iterations), r)
              for u0, v0 in peaks]
    # a moving blob is proposed at its own centroid: a blur streak's whole extent
    blob = [(float(u), float(v)) for u, v in
            (() if extra_uv_px is None else np.asarray(extra_uv_px).reshape(-1, 2))]
    for k, (u0, v0) in enumerate(colour + blob):
        u, v = u0, v0
        if moving is not None and background is not None:  # a moving ball's outline places it
            u, v = outline_centre(moving, frame_bgr, background, u0, v0, r) or (u0, v0)
        if any((u - a) ** 2 + (v - b) ** 2 < r ** 2 for a, b in uv):
            continue  # two proposals on one blob: the colour model's stays
        score = _match(hsv, disc, u, v, model)
        if score is not None:
            uv.append((u, v))
            scores.append(score)
            origins.append((u0, v0) if k < len(colour) else (np.nan, np.nan))
            outlined.append((u, v) != (u0, v0))
    # The density proposes, the match decides: a big ball-coloured blob has the densest
    # windows of all, but a window on the ball itself matches the model best.
    scores = np.asarray(scores, dtype=float)
    if moving is not None and len(scores):
        fraction = moving_fraction(moving, np.asarray(uv, dtype=float), r)
        scores = scores * (static_floor + (1.0 - static_floor) * fraction)
    order = np.argsort(-scores, kind="stable")
    if len(order):
        floor = max(s.min_score, s.relative_score * scores[order[0]])
        order = order[scores[order] >= floor][:s.max_candidates]
    return Candidates(np.asarray(uv, dtype=float).reshape(-1, 2)[order], scores[order],
                      np.asarray(origins, dtype=float).reshape(-1, 2)[order],
                      np.asarray(outlined, dtype=bool)[order])


def _match(hsv: np.ndarray, disc: np.ndarray, u: float, v: float, model: BallModel
           ) -> float | None:
    """1 - the Bhattacharyya distance between the ball-sized disc at (u, v) and the model;
    None where the disc is wholly off the frame."""
    patch, mask = _patch(hsv, disc, u, v)
    if patch is None:
        return None
    hist = _histogram(patch, model.settings, mask)
    distance = cv2.compareHist(model.histogram, hist.astype(np.float32),
                               cv2.HISTCMP_BHATTACHARYYA)
    # Where the disc runs off the frame, its missing part is not known to be ball: as
    # pixels matching nothing, they scale the Bhattacharyya coefficient by the square
    # root of the fraction inside (else a ball half out of the frame matches fully,
    # its centroid half a radius inwards).
    inside = float(np.count_nonzero(mask)) / float(np.count_nonzero(disc))
    coefficient = (1.0 - float(distance) ** 2) * math.sqrt(inside)
    return 1.0 - math.sqrt(max(1.0 - coefficient, 0.0))


def match_weights(score: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Observation weights in (0, 1] from match scores: min(1, (d_typical / d)^4), with d
    = 1 - score the Bhattacharyya distance and d_typical the median over frames of the
    best candidate's. A detection's position error grows about as d^2 (measured on the
    development sequences: 0.5 px at the typical distance, 4 px at three times it, 11 px
    where half the ball is hidden), so its weight, an inverse variance, as d^-4; the
    typical distance, not a constant, carries it across videos of different noise, blur
    and compression."""
    score = np.asarray(score, dtype=float)
    distance = np.clip(1.0 - score, 1e-6, 1.0)
    found = np.isfinite(score)
    if not found.any():
        return np.ones_like(score)
    best = {}
    for f, d in zip(np.asarray(frame)[found], distance[found]):
        best[f] = min(d, best.get(f, np.inf))
    typical = max(float(np.median(list(best.values()))), MIN_TYPICAL_DISTANCE)
    return np.clip((typical / distance) ** WEIGHT_POWER, MIN_WEIGHT, 1.0)


def _peaks(density: np.ndarray, radius_px: float, count: int, floor: float) -> list[tuple[int, int]]:
    """Up to `count` local maxima of `density` above `floor`, strongest first, each at
    least a ball's radius from a stronger one (a plateau gives one, not a row of equals).
    The maxima are over a radius, not a diameter: a ball beside a bigger, denser blob
    still has a peak of its own."""
    side = _window(radius_px / 2.0)
    is_peak = (density >= cv2.dilate(density, np.ones((side, side), np.uint8))) & (density > floor)
    vs, us = np.nonzero(is_peak)
    order = np.lexsort((us, vs, -density[vs, us]))
    kept: list[tuple[int, int]] = []
    for i in order[:MAX_RAW_PEAKS]:
        u, v = int(us[i]), int(vs[i])
        if all((u - a) ** 2 + (v - b) ** 2 >= radius_px ** 2 for a, b in kept):
            kept.append((u, v))
            if len(kept) == count:
                break
    return kept


def _centroid(bp, u, v, r, iterations):
    """Mean-shift from (u, v): the back-projection's centroid within a ball's radius."""
    height, width = bp.shape
    reach = int(math.ceil(r))
    for _ in range(iterations):
        x0, x1 = max(int(round(u)) - reach, 0), min(int(round(u)) + reach + 1, width)
        y0, y1 = max(int(round(v)) - reach, 0), min(int(round(v)) + reach + 1, height)
        window = bp[y0:y1, x0:x1].astype(np.float32)
        total = float(window.sum())
        if total <= 0:
            break
        ys, xs = np.mgrid[y0:y1, x0:x1]
        u_new, v_new = float((window * xs).sum() / total), float((window * ys).sum() / total)
        if abs(u_new - u) < 0.05 and abs(v_new - v) < 0.05:
            u, v = u_new, v_new
            break
        u, v = u_new, v_new
    return u, v


def _blob_centroid(bp, u, v, r):
    """The centroid of the whole ball-coloured blob under (u, v), if it is ball-sized: a
    motion-blurred ball is a streak longer than the mean-shift window, and any point
    along its middle is a fixed point of the mean shift, while the streak's centroid is
    the ball at mid-exposure. A blob much bigger than a ball (the ball against a
    same-coloured object) keeps the mean-shift position."""
    height, width = bp.shape
    reach = int(math.ceil(BLOB_REACH_RADII * r))
    cu, cv_ = int(round(u)), int(round(v))
    x0, y0 = max(cu - reach, 0), max(cv_ - reach, 0)
    x1, y1 = min(cu + reach + 1, width), min(cv_ + reach + 1, height)
    if not (x0 <= cu < x1 and y0 <= cv_ < y1):
        return u, v
    roi = bp[y0:y1, x0:x1]
    count, labels, stats, _ = cv2.connectedComponentsWithStats((roi > BLOB_LEVEL).astype(np.uint8), connectivity=8)
    label = labels[cv_ - y0, cu - x0]
    if label == 0:
        return u, v
    left, top, bw, bh, area = stats[label]
    touches_edge = (left == 0 and x0 > 0) or (top == 0 and y0 > 0) or \
        (left + bw == x1 - x0 and x1 < width) or (top + bh == y1 - y0 and y1 < height)
    if touches_edge or area > BLOB_MAX_AREAS * math.pi * r * r:
        return u, v
    weight = np.where(labels == label, roi, 0).astype(np.float32)
    total = float(weight.sum())
    ys, xs = np.mgrid[y0:y1, x0:x1]
    return float((weight * xs).sum() / total), float((weight * ys).sum() / total)


def _disc(r: float) -> np.ndarray:
    reach = int(math.ceil(r))
    ys, xs = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    return ((xs * xs + ys * ys) <= r * r).astype(np.uint8) * 255


def moving_fraction(mask: np.ndarray, uv_px: np.ndarray, radius_px: float) -> np.ndarray:
    """(k,) the fraction of the disc of `radius_px` at each of `uv_px` (k, 2) that the
    foreground mask (fgphys.video.motion) marks moving; 0 off the frame."""
    disc = _disc(radius_px)
    out = np.zeros(len(uv_px))
    for i, (u, v) in enumerate(np.asarray(uv_px, dtype=float).reshape(-1, 2)):
        patch, inside = _patch(mask, disc, u, v)
        if patch is not None:
            out[i] = float((patch[inside > 0] > 0).mean())
    return out


def _patch(hsv, disc, u, v):
    """The HSV pixels of a ball-sized disc at (u, v), clipped to the frame, and its mask."""
    reach = disc.shape[0] // 2
    cu, cv_ = int(round(u)), int(round(v))
    height, width = hsv.shape[:2]
    x0, y0 = cu - reach, cv_ - reach
    x1, y1 = x0 + disc.shape[1], y0 + disc.shape[0]
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if cx1 <= cx0 or cy1 <= cy0:
        return None, None
    mask = np.ascontiguousarray(disc[cy0 - y0:cy1 - y0, cx0 - x0:cx1 - x0])
    return np.ascontiguousarray(hsv[cy0:cy1, cx0:cx1]), mask

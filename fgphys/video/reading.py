"""A video's frames and its candidate balls, frame by frame: OpenCV reads the frames (any
container and codec its FFmpeg decodes); each pass streams them one at a time and keeps
only the candidates, so a long video costs its detections' memory, not its frames'. The
colour pass (`detect_video`) learns the ball's colours from a box and weighs each frame's
matches by how much of them moves; the motion pass (`motion_video`) proposes the moving
ball-sized blobs, for finding the ball where no box is given."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from factors.native import native_stderr_silenced
from fgphys.errors import InputError
from fgphys.video.detect import BallModel, DetectorSettings, detect, learn_ball
from fgphys.video.motion import MotionDetector, MotionSettings, blobs
from fgphys.video.outline import aligned

Progress = Callable[[int, int], None]  # (frames done, frames expected; 0 if unknown)


@dataclass(frozen=True)
class Detections:
    """Every frame's candidates, as rows: frames without any have one row of NaNs."""

    frame: np.ndarray  # (N,) frame index of each row, non-decreasing
    uv_px: np.ndarray  # (N, 2) pixels; NaN where the frame has no candidate
    score: np.ndarray  # (N,) in (0, 1]; 1 on the NaN rows
    n_frames: int
    frame_size: tuple[int, int]  # (width, height)
    video_fps: float  # what the file says; 0 if it says nothing
    radius_px: float  # the ball's apparent radius (its box's blob, or the moving blobs')
    model: BallModel | None  # the colour model; None: found by motion alone
    row_radius_px: np.ndarray | None = None  # (N,) a motion pass's blob radii (NaN: none)


def open_video(path: str | Path) -> cv2.VideoCapture:
    """An OpenCV capture of `path`, at its first frame; InputError if the file is missing,
    empty or not something OpenCV can decode a frame of."""
    path = str(path)
    if not Path(path).is_file():
        raise InputError("no such file", path)
    with native_stderr_silenced():
        probe = cv2.VideoCapture(path)
        try:
            readable = probe.isOpened() and probe.read()[0]
        finally:
            probe.release()
        if not readable:
            raise InputError("cannot read a frame: not a video OpenCV can decode (or empty)", path)
        return cv2.VideoCapture(path)


def frames(path: str | Path) -> Iterator[np.ndarray]:
    """The video's frames (BGR, uint8) in order."""
    capture = open_video(path)
    try:
        while True:
            with native_stderr_silenced():
                ok, frame = capture.read()
            if not ok:
                return
            yield frame
    finally:
        capture.release()


def _header(path) -> tuple[int, float]:
    """(frames the container says it has, 0 if unknown; its frame rate, 0 if unknown)."""
    capture = open_video(path)
    expected = max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    video_fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    capture.release()
    return expected, video_fps


def _model_frame(path, bbox_frame: int, source: str) -> np.ndarray:
    for k, frame in enumerate(frames(path)):
        if k == bbox_frame:
            return frame
    raise InputError(f"track.bbox_frame: {bbox_frame} is beyond the video's {k + 1} frames",
                     source)


class _Rows:
    """Candidate rows as a pass collects them: a frame without any gets one row of NaNs."""

    def __init__(self):
        self.frame, self.uv, self.score, self.radius = [], [], [], []
        self.colour, self.outlined = [], []  # a colour pass's (fgphys.video.outline)

    def add(self, k: int, uv_px, score, radius_px=None, colour_uv_px=None,
            outlined=None) -> None:
        if len(score):
            self.frame.extend([k] * len(score))
            self.uv.extend(uv_px)
            self.score.extend(score)
            self.radius.extend(np.full(len(score), np.nan) if radius_px is None else radius_px)
            self.colour.extend(np.full((len(score), 2), np.nan) if colour_uv_px is None
                               else colour_uv_px)
            self.outlined.extend(np.zeros(len(score), bool) if outlined is None else outlined)
        else:
            self.frame.append(k)
            self.uv.append((np.nan, np.nan))
            self.score.append(1.0)
            self.radius.append(np.nan)
            self.colour.append((np.nan, np.nan))
            self.outlined.append(False)

    def align(self) -> None:
        """The colour centroids no outline moved, moved by the outlines' median offset."""
        self.uv = list(aligned(np.asarray(self.uv, dtype=float).reshape(-1, 2),
                               np.asarray(self.colour, dtype=float).reshape(-1, 2),
                               np.asarray(self.outlined, dtype=bool)))

    def detections(self, count, size, video_fps, radius_px, model, with_radii=False):
        return Detections(np.asarray(self.frame, dtype=np.int64),
                          np.asarray(self.uv, dtype=float).reshape(-1, 2),
                          np.asarray(self.score, dtype=float), count, size, video_fps,
                          float(radius_px), model,
                          np.asarray(self.radius, dtype=float) if with_radii else None)


def detect_video(path: str | Path, first_bbox, bbox_frame: int = 0,
                 settings: DetectorSettings = DetectorSettings(), progress: Progress | None = None,
                 source: str = "scene", motion: MotionSettings | None = MotionSettings(),
                 model: BallModel | None = None) -> Detections:
    """The ball's model (`model`, or from `first_bbox` in frame `bbox_frame`, read first
    where it is not frame 0), then every frame's candidates: the colour model's proposals
    and the moving ball-sized blobs, each scored by its colour match weighed by what moves
    (`motion`; None: colour alone)."""
    expected, video_fps = _header(path)
    if model is None:
        model = learn_ball(_model_frame(path, bbox_frame, source), first_bbox, settings, source)
    mover = None if motion is None else MotionDetector(motion)
    rows, count, size = _Rows(), 0, (0, 0)
    for k, frame in enumerate(frames(path)):
        count, size = k + 1, (frame.shape[1], frame.shape[0])
        if mover is None:
            found = detect(frame, model)
        else:
            mask = mover.mask(frame)
            found = detect(frame, model, mask, motion.static_floor,
                           blobs(mask, motion, model.radius_px).uv_px, mover.background())
        rows.add(k, found.uv_px, found.score, colour_uv_px=found.colour_uv_px,
                 outlined=found.outlined)
        if progress is not None:
            progress(count, expected)
    rows.align()
    return rows.detections(count, size, video_fps, model.radius_px, model)


def motion_video(path: str | Path, motion: MotionSettings = MotionSettings(),
                 progress: Progress | None = None) -> Detections:
    """Every frame's moving ball-sized blobs, with no model of the ball: the radius is the
    median over frames of the most ball-like blob's (fgphys.video.motion.blobs' score)."""
    expected, video_fps = _header(path)
    mover = MotionDetector(motion)
    rows, count, size = _Rows(), 0, (0, 0)
    for k, frame in enumerate(frames(path)):
        count, size = k + 1, (frame.shape[1], frame.shape[0])
        found = blobs(mover.mask(frame), motion)
        rows.add(k, found.uv_px, found.score, found.radius_px)
        if progress is not None:
            progress(count, expected)
    radii = np.asarray(rows.radius, dtype=float)
    # each frame's most ball-like blob (its first row) stands for the ball's size
    first = np.flatnonzero(np.r_[True, np.diff(rows.frame) != 0] & np.isfinite(radii))
    radius = float(np.median(radii[first])) if len(first) else float("nan")
    return rows.detections(count, size, video_fps, radius, None, with_radii=True)

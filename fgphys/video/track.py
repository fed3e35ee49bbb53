"""The video front end: a video file in, a trajectory out. Frames are read with OpenCV
(any container and codec its FFmpeg decodes), the ball's colour model is learnt from the
scene's `[track] first_bbox`, every frame's candidates are found (`fgphys.video.detect`), mapped
to metres by the planar camera and smoothed by the chosen model; every frame, detected or
not, gets an estimate. Frames stream through one at a time and are not kept (only those
before the model's frame, when the box is not on the first), so a long video costs its
detections' memory, not its frames'."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from factors.native import native_stderr_silenced
from factors.projection import PinholeCamera
from fgphys.errors import InputError
from fgphys.estimate.measurement import pinhole_camera
from fgphys.estimate.models import MODELS
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import CameraSettings, Scene
from fgphys.video.camera import PlanarCamera, scale_from_ball
from fgphys.video.detect import BallModel, DetectorSettings, detect, learn_ball, match_weights

# The paper's Table I(g) threshold was 40 px; in ball radii it holds at any resolution.
RANSAC_THRESHOLD_RADII = 2.0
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
    model: BallModel


@dataclass(frozen=True)
class TrackResult:
    camera: PlanarCamera | None  # a planar camera's (None for a pinhole camera's)
    detections: Detections
    observations: Observations  # the detections in metres (planar) or pixels, t = frame / fps
    estimate: SmootherResult  # one state per frame
    uv_px: np.ndarray  # (n_frames, 2): the estimate in pixels
    notes: tuple[str, ...] = ()  # what was derived rather than given (e.g. the scale)
    pinhole: PinholeCamera | None = None  # a calibrated perspective camera's

    def pixel_covariance(self, k: int) -> np.ndarray:
        """Frame k's position covariance in pixels (2, 2): through the planar camera's scale
        (v down), or the pinhole camera's projection Jacobian; NaN without covariances."""
        covariance = self.estimate.covariance
        if covariance is None:
            return np.full((2, 2), np.nan)
        if self.pinhole is not None:
            J = self.pinhole.project_with_jacobian(np.asarray(self.estimate.p_world[k],
                                                              dtype=float))[1]
            return J @ covariance[k, :3, :3] @ J.T
        scale = np.diag([self.camera.px_per_m, -self.camera.px_per_m])
        return scale @ covariance[k, :2, :2] @ scale.T

    @property
    def sd_uv_px(self) -> np.ndarray:
        """(n_frames, 2) the estimate's standard deviations in pixels, NaN without covariances."""
        return np.array([np.sqrt(np.clip(np.diagonal(self.pixel_covariance(k)), 0.0, None))
                         for k in range(len(self.uv_px))]).reshape(-1, 2)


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


def detect_video(path: str | Path, first_bbox, bbox_frame: int = 0,
                 settings: DetectorSettings = DetectorSettings(), progress: Progress | None = None,
                 source: str = "scene") -> Detections:
    """The ball's model from `first_bbox` in frame `bbox_frame`, then every frame's
    candidates. Frames before the model's frame are kept aside until it is learnt (only
    those: a box on frame 0, the usual case, keeps nothing)."""
    capture = open_video(path)
    expected = max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    video_fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    capture.release()
    model = None
    early: list[np.ndarray] = []
    rows_frame, rows_uv, rows_score = [], [], []
    size = (0, 0)

    def add(k: int, frame: np.ndarray) -> None:
        found = detect(frame, model)
        if len(found):
            rows_frame.extend([k] * len(found))
            rows_uv.extend(found.uv_px)
            rows_score.extend(found.score)
        else:
            rows_frame.append(k)
            rows_uv.append((np.nan, np.nan))
            rows_score.append(1.0)

    count = 0
    for k, frame in enumerate(frames(path)):
        count = k + 1
        size = (frame.shape[1], frame.shape[0])
        if model is None:
            if k < bbox_frame:
                early.append(frame)
                continue
            model = learn_ball(frame, first_bbox, settings, source)
            for j, kept in enumerate(early):
                add(j, kept)
            early = []
        add(k, frame)
        if progress is not None:
            progress(count, expected)
    if model is None:
        raise InputError(f"track.bbox_frame: {bbox_frame} is beyond the video's {count} frames",
                         source)
    return Detections(np.asarray(rows_frame, dtype=np.int64),
                      np.asarray(rows_uv, dtype=float).reshape(-1, 2),
                      np.asarray(rows_score, dtype=float), count, size, video_fps, model)


def scale_estimated(scene: Scene, model_name: str) -> bool:
    """Whether `track` estimates a planar camera's scale: where the scene gives no
    `px_per_m` and the model has gravity, whose known size in m/s^2 fixes pixels per metre."""
    table = scene.camera
    if table is None or table.pinhole or table.px_per_m is not None:
        return False
    spec = MODELS.get(model_name)  # the physical models are those with gravity
    return spec is not None and spec.physical and bool(np.any(np.asarray(scene.gravity) != 0.0))


def planar_camera(scene: Scene, detections: Detections, estimated: bool = False,
                  source: str = "scene") -> tuple[PlanarCamera, tuple[str, ...]]:
    """The scene's camera, with the video's frame rate and, where `px_per_m` is missing, the
    scale from the ball's apparent radius (the start of its estimate from gravity where
    `estimated`); and notes saying what was derived."""
    table = scene.camera
    notes = []
    fps = table.fps or detections.video_fps
    if not fps or not np.isfinite(fps) or fps <= 0:
        raise InputError("camera.fps: the video does not say its frame rate; set it", source)
    px_per_m = table.px_per_m
    if px_per_m is None:
        px_per_m = scale_from_ball(detections.model.radius_px, scene.radius, source)
        size = (f"{px_per_m:.4g} px/m from the ball's apparent radius "
                f"({detections.model.radius_px:.3g} px) and ball.radius ({scene.radius:g} m)")
        notes.append(f"camera.px_per_m not given: estimated from gravity, starting at {size}"
                     if estimated else f"camera.px_per_m not given: {size}")
    return PlanarCamera(px_per_m, table.origin_px, fps), tuple(notes)


def to_observations(detections: Detections, camera: PlanarCamera) -> Observations:
    """The candidates in metres at t = frame / fps, weighted by their match (rows sharing a
    frame are alternatives; frames without a candidate have one unobserved row)."""
    t_s = detections.frame / camera.fps
    found = ~np.isnan(detections.uv_px[:, 0])
    weight = np.ones(len(t_s))
    weight[found] = match_weights(detections.score[found], detections.frame[found])
    return Observations(t_s, camera.to_world(detections.uv_px), weight, detections.frame.copy())


def video_scene(scene: Scene, camera: PlanarCamera, radius_px: float,
                estimate_scale: bool = False) -> Scene:
    """The scene as the smoother should see a video: where the scene gives no RANSAC
    threshold, RANSAC_THRESHOLD_RADII ball radii (a detection off by more is not on the
    ball); with `dynamics_noise = "paper"`, the paper's weights from the camera wherever
    the scene gives no k1 or k2; `px_per_m` among the estimated parameters where
    `estimate_scale`."""
    settings = scene.estimator
    if estimate_scale and "px_per_m" not in settings.estimate:
        settings = replace(settings, estimate=(*settings.estimate, "px_per_m"))
    if settings.ransac_threshold is None:
        settings = replace(settings, ransac_threshold=RANSAC_THRESHOLD_RADII * radius_px
                           / camera.px_per_m)
    if settings.dynamics_noise == "paper":
        k1, k2 = camera.paper_weights()
        settings = replace(settings, k1=settings.k1 or k1, k2=settings.k2 or k2)
    # the scale the observations were made with: px_per_m's prior, if it is estimated
    return replace(scene, estimator=settings,
                   camera=replace(scene.camera or CameraSettings(), px_per_m=camera.px_per_m))


def check_track_scene(scene: Scene, source: str = "scene") -> tuple[tuple, int]:
    """What `track` needs of a scene beyond what every scene has: a planar camera with its
    origin in a 2D world, or a pinhole camera in a 3D one; a box. Returns the box and the
    frame it is drawn on."""
    if scene.camera is None:
        raise InputError("a video needs a [camera] table (kind = \"planar\", origin_px, "
                         "and px_per_m or a ball radius; or kind = \"pinhole\")", source)
    if not scene.camera.pinhole:  # a pinhole camera's 3D world the scene's parser holds
        if scene.dim != 2:
            raise InputError("fgphys track with a planar camera estimates in the image plane: "
                             "world.gravity needs 2 numbers (gravity along -y)", source)
        if scene.camera.origin_px is None:
            raise InputError("camera.origin_px: missing (the pixel of the world origin)", source)
    if scene.track.first_bbox is None:
        raise InputError("track.first_bbox: missing (the ball's box [x, y, w, h] in pixels)",
                         source)
    return scene.track.first_bbox, scene.track.bbox_frame


def track(video: str | Path, scene: Scene, model_name: str, progress: Progress | None = None,
          seed_model: str | None = None, covariances: bool = False,
          settings: DetectorSettings = DetectorSettings(), source: str = "scene") -> TrackResult:
    """The whole pipeline: detections, camera, observations, smoothing, pixels back."""
    bbox, bbox_frame = check_track_scene(scene, source)
    detections = detect_video(video, bbox, bbox_frame, settings, progress, source)
    if scene.camera.pinhole:
        return _track_in_3d(video, scene, detections, model_name, covariances, seed_model,
                            source)
    estimate_scale = scale_estimated(scene, model_name)
    camera, notes = planar_camera(scene, detections, estimate_scale, source)
    obs = to_observations(detections, camera)
    if not obs.observed.any():
        raise InputError("the ball was not found in any frame", str(video))
    estimate = smooth(obs, video_scene(scene, camera, detections.model.radius_px,
                                       estimate_scale), model_name, covariances, seed_model)
    scale = {p.name: p.value[0] for p in estimate.parameters}.get("px_per_m")
    if scale is not None:  # the estimate is in metres of the estimated scale
        camera = replace(camera, px_per_m=scale)
    return TrackResult(camera, detections, obs, estimate, camera.to_px(estimate.p_world), notes)


def _track_in_3d(video, scene: Scene, detections: Detections, model_name: str, covariances: bool,
                 seed_model: str | None, source: str) -> TrackResult:
    """A calibrated perspective camera: the detections are pixel observations of the 3D
    trajectory, which physics places in depth; the estimate reprojected into the video."""
    fps = scene.camera.fps or detections.video_fps
    if not fps or not np.isfinite(fps) or fps <= 0:
        raise InputError("camera.fps: the video does not say its frame rate; set it", source)
    t_s = detections.frame / fps
    found = ~np.isnan(detections.uv_px[:, 0])
    weight = np.ones(len(t_s))
    weight[found] = match_weights(detections.score[found], detections.frame[found])
    obs = Observations(t_s, None, weight, detections.frame.copy(), uv_px=detections.uv_px,
                       camera=np.zeros(len(t_s), dtype=np.int64))
    if not obs.observed.any():
        raise InputError("the ball was not found in any frame", str(video))
    settings = scene.estimator
    if settings.ransac_threshold is None:  # in pixels, as the observations are
        settings = replace(settings, ransac_threshold=RANSAC_THRESHOLD_RADII
                           * detections.model.radius_px)
    estimate = smooth(obs, replace(scene, estimator=settings), model_name, covariances,
                      seed_model)
    (_, uv_px), = estimate.uv_px
    # the pixels go first in track's output, not after the flags
    return TrackResult(None, detections, obs, replace(estimate, uv_px=()), uv_px,
                       pinhole=pinhole_camera(scene.camera))

"""The video front end: a video file in, a trajectory out. The ball's colour model is learnt
from the scene's `[track] first_bbox`, or, where there is none, from the frame where the
physics finds it among the moving blobs; every frame's candidates are found
(fgphys.video.reading), mapped to metres by the planar camera (or kept as a pinhole camera's
pixels) and smoothed by the chosen model; every frame, detected or not, gets an estimate."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from factors.projection import PinholeCamera
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.gate import CHI_GATE
from fgphys.estimate.measurement import pinhole_camera
from fgphys.estimate.models import MODELS
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import CameraSettings, Scene
from fgphys.video.camera import PlanarCamera, scale_from_ball
from fgphys.video.detect import BallModel, DetectorSettings, learn_ball_in, match_weights
from fgphys.video.motion import MotionSettings
from fgphys.video.reading import Detections, Progress, detect_video, frames, motion_video
from fgphys.video.rolling_shutter import Readout, corrected, estimate_readout

# The paper's Table I(g) threshold was 40 px; in ball radii it holds at any resolution.
RANSAC_THRESHOLD_RADII = 2.0
MIN_FOUND_FRAMES = 5  # a ball found by motion is seen moving along one trajectory this often
SEARCH_MODEL = "bounce-global"  # what finds it (free flight where the scene has no floor)
LEARN_FRAMES = 12  # the frames its colours are learnt in, spread over those it was found in
BOX_MARGIN_RADII = 1.4  # a found ball's box reaches this far from its centre


@dataclass(frozen=True)
class TrackResult:
    camera: PlanarCamera | None  # a planar camera's (None for a pinhole camera's)
    detections: Detections
    observations: Observations  # the detections in metres (planar) or pixels, t = frame / fps
    estimate: SmootherResult  # one state per frame
    uv_px: np.ndarray  # (n_frames, 2): the estimate in pixels
    notes: tuple[str, ...] = ()  # what was derived rather than given (e.g. the scale)
    pinhole: PinholeCamera | None = None  # a calibrated perspective camera's
    # a rolling shutter's readout, where the scene has one: `uv_px` is then where each
    # frame shows the ball, the estimate where it is at the frame's (middle row's) time
    readout: Readout | None = None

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
        px_per_m = scale_from_ball(detections.radius_px, scene.radius, source)
        size = (f"{px_per_m:.4g} px/m from the ball's apparent radius "
                f"({detections.radius_px:.3g} px) and ball.radius ({scene.radius:g} m)")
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


def check_track_scene(scene: Scene, source: str = "scene") -> None:
    """What `track` needs of a scene beyond what every scene has: a planar camera with its
    origin in a 2D world, or a pinhole camera in a 3D one."""
    if scene.camera is None:
        raise InputError("a video needs a [camera] table (kind = \"planar\", origin_px, "
                         "and px_per_m or a ball radius; or kind = \"pinhole\")", source)
    if not scene.camera.pinhole:  # a pinhole camera's 3D world the scene's parser holds
        if scene.dim != 2:
            raise InputError("fgphys track with a planar camera estimates in the image plane: "
                             "world.gravity needs 2 numbers (gravity along -y)", source)
        if scene.camera.origin_px is None:
            raise InputError("camera.origin_px: missing (the pixel of the world origin)", source)


def track(video: str | Path, scene: Scene, model_name: str, progress: Progress | None = None,
          seed_model: str | None = None, covariances: bool = False,
          settings: DetectorSettings = DetectorSettings(), source: str = "scene",
          motion: MotionSettings | None = MotionSettings()) -> TrackResult:
    """The whole pipeline: the ball found (from the scene's box, or where there is none
    by motion and physics), its candidates in every frame, camera, observations,
    smoothing, pixels back."""
    check_track_scene(scene, source)
    shutter = scene.camera
    scene = replace(scene, camera=replace(shutter, readout_s=0.0, readout_estimated=False))
    model, found = None, ()
    if scene.track.first_bbox is None:
        model, found = find_ball(video, scene, progress, source, motion or MotionSettings(),
                                 settings)
    detections = detect_video(video, scene.track.first_bbox, scene.track.bbox_frame, settings,
                              progress, source, motion, model)

    def run(moved: Detections, asked: bool = covariances) -> TrackResult:
        return tracked(video, scene, moved, model_name, asked, seed_model, source)

    shuttered = shutter.rolling_shutter
    result = run(detections, covariances and not shuttered)  # a start only, if shuttered
    if shuttered:
        gate_sigmas = scene.estimator.gate_sigmas or CHI_GATE[2]
        result = _rolling_shutter_undone(run, detections, result, shutter, scene.gravity,
                                         covariances, gate_sigmas)
    return replace(result, notes=found + result.notes)


def _rolling_shutter_undone(run, detections: Detections, first: TrackResult,
                            shutter: CameraSettings, gravity, covariances: bool,
                            gate_sigmas: float) -> TrackResult:
    """The track again with each candidate moved to its frame's time (its readout searched
    for first, on runs without covariances, where the scene asks; the search's result kept
    where no covariances are asked for)."""
    readout, result = Readout(shutter.readout_s), None
    if shutter.readout_estimated:
        frame_s = float(np.median(np.diff(first.estimate.t_s)))
        readout, result = estimate_readout(lambda moved: run(moved, False), detections, first,
                                           frame_s, gravity, gate_sigmas)
    if result is None or covariances:
        result = corrected(run, detections, first, readout.s, gravity)
    if readout.estimated:  # with the scene's parameters: printed, and in --params-out
        estimate = result.estimate
        result = replace(result, estimate=replace(
            estimate, parameters=estimate.parameters + (readout.parameter(),)))
    return replace(result, readout=readout, notes=result.notes + (readout.note(),))


def find_ball(video, scene: Scene, progress: Progress | None, source: str,
              motion: MotionSettings = MotionSettings(),
              settings: DetectorSettings = DetectorSettings()) -> tuple[BallModel, tuple[str]]:
    """The ball's colour model and a note saying where it was found, for a scene without a
    box: the moving ball-sized blobs of every frame (fgphys.video.motion) smoothed by
    `bounce-global` (RANSAC picks the blobs one physical trajectory explains: a global
    model, since a local one's process noise follows a ball on a path no physics makes),
    the colours learnt in boxes around its inlier blobs (the roundest first, where its size
    is measured)."""
    moving = motion_video(video, motion, progress)
    if not np.isfinite(moving.uv_px[:, 0]).any():
        raise InputError("track.first_bbox not given, and nothing ball-sized moves in the "
                         "video: draw the box", str(video))
    if not scene.camera.pinhole and scene.camera.px_per_m is None:
        scale_from_ball(moving.radius_px, scene.radius, source)  # the scene's error, as is
    # the ball may be in view for a few frames of many in which other things move
    wide = replace(scene, estimator=replace(scene.estimator, ransac_min_inliers=MIN_FOUND_FRAMES))
    try:
        result = tracked(video, wide, moving, SEARCH_MODEL, False, None, source)
    except (EstimationError, InputError) as error:
        raise InputError(f"track.first_bbox not given, and no moving blob follows a "
                         f"physical trajectory ({error}): draw the box", str(video)) from None
    chosen = result.estimate.chosen_row[result.estimate.inlier == 1.0]
    if len(chosen) < MIN_FOUND_FRAMES:
        raise InputError(f"track.first_bbox not given, and only {len(chosen)} frames' moving "
                         "blobs follow one physical trajectory: draw the box", str(video))
    radius = float(np.median(moving.row_radius_px[chosen]))
    best = chosen[np.argmax(moving.score[chosen])]  # the roundest: least blurred, least hidden
    rows = [best] + [r for r in chosen[np.unique(np.linspace(0, len(chosen) - 1, LEARN_FRAMES)
                                                  .round().astype(int))] if r != best]
    boxes = {int(moving.frame[r]): _box(moving.uv_px[r], radius, moving.frame_size) for r in rows}
    seen = {k: frame for k, frame in enumerate(frames(video)) if k in boxes}
    order = [int(moving.frame[r]) for r in rows]
    model = learn_ball_in([seen[k] for k in order], [boxes[k] for k in order], settings, source)
    return model, (f"track.first_bbox not given: the ball found moving in {len(chosen)} "
                   f"frames, its colours learnt in {len(order)} of them ({radius:.3g} px "
                   f"radius; first box [{', '.join(map(str, boxes[order[0]]))}] on frame "
                   f"{order[0]})",)


def _box(uv_px, radius_px: float, frame_size) -> tuple[int, int, int, int]:
    """A box BOX_MARGIN_RADII ball radii each side of a centre, inside the frame."""
    (u, v), reach = uv_px, BOX_MARGIN_RADII * radius_px
    width, height = frame_size
    x0, y0 = max(int(u - reach), 0), max(int(v - reach), 0)
    return x0, y0, min(int(u + reach) + 1, width) - x0, min(int(v + reach) + 1, height) - y0


def tracked(video, scene: Scene, detections: Detections, model_name: str, covariances: bool,
            seed_model: str | None, source: str) -> TrackResult:
    """The detections smoothed: through the planar camera, or as a pinhole camera's pixels."""
    if scene.camera.pinhole:
        return _track_in_3d(video, scene, detections, model_name, covariances, seed_model,
                            source)
    estimate_scale = scale_estimated(scene, model_name)
    camera, notes = planar_camera(scene, detections, estimate_scale, source)
    obs = to_observations(detections, camera)
    if not obs.observed.any():
        raise InputError("the ball was not found in any frame", str(video))
    estimate = smooth(obs, video_scene(scene, camera, detections.radius_px, estimate_scale),
                      model_name, covariances, seed_model)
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
                           * detections.radius_px)
    estimate = smooth(obs, replace(scene, estimator=settings), model_name, covariances,
                      seed_model)
    (_, uv_px), = estimate.uv_px
    # the pixels go first in track's output, not after the flags
    return TrackResult(None, detections, obs, replace(estimate, uv_px=()), uv_px,
                       pinhole=pinhole_camera(scene.camera))

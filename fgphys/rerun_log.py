"""Rerun logging of a run, to a `.rrd` file written to a temporary name and renamed into
place when closed (a failed run leaves no half-written log). A blueprint opens the viewer
on the world (2D or 3D) beside the plots.

Entity layout (timelines: `frame`, the index of each distinct time, and `time`, seconds;
`iteration` for the optimiser):
  world/observations/all              every observed point (static)
  world/truth                         the true trajectory, when known (static line strip)
  world/<model>/estimate              the estimated trajectory (static line strip; for a
                                      stream, the causal estimates as they were)
  world/<model>/position              the estimate at each time (frame, time)
  world/<model>/uncertainty           2-sigma ellipsoid (3D) or ellipse (2D) of the position,
                                      from GTSAM's marginal covariances (frame, time)
  world/<model>/inliers, /outliers    the observations the model used and rejected (static)
  world/<model>/ransac/sample         RANSAC's best minimal sample (static)
  world/<model>/ransac/hypothesis     the trajectory RANSAC solved through it (static)
  world/<model>/candidates/inlier     stream: the candidate taken at each time (frame, time)
  world/<model>/candidates/rejected   stream: the candidates left at each time (frame, time)
  plots/<model>/cost                  graph error per Levenberg-Marquardt iteration
  plots/<model>/cost_by_iteration     the same as a bar chart (static: shown on any timeline)
  plots/<model>/step_ms               stream: wall time of each fixed-lag step (frame, time)
  video/frame                         track: the video's frames, JPEG, a subsample of at most
                                      MAX_VIDEO_FRAMES (frame, time)
  video/detections/chosen, /others    track: the candidate the model used at each frame, and
                                      the rest (pixels; frame, time)
  video/<model>/estimate              track: the estimate in pixels (static line strip)
  video/<model>/position              track: the estimate at each frame, a ball-sized circle
  video/<model>/uncertainty           track: its 2-sigma ellipse in pixels
  cameras/<name>/observations/all     pixel observations: what each camera saw (static)
  cameras/<name>/<model>/inliers, /outliers, /estimate
                                      the pixels the model used and rejected, and the
                                      estimate reprojected into the camera (static)
Pixel coordinates are OpenCV's (pixel centres at whole numbers) shifted by half a pixel to
rerun's (pixel centres at halves), so points sit on the image where OpenCV found them.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from fgphys.io.atomic import commit, discard, temporary_beside

TRUTH_COLOR = (40, 200, 80)
# half sizes (m) of the box that shows an estimated orientation: unequal, so a turn shows
ORIENTATION_BOX_M = (0.3, 0.15, 0.05)
OBS_COLOR = (160, 160, 160)
INLIER_COLOR = (230, 60, 60)
OUTLIER_COLOR = (90, 90, 90)
# several objects: one colour each, by id (cycled past the last)
OBJECT_COLORS = ((230, 60, 60), (60, 140, 230), (60, 190, 90), (240, 170, 30), (170, 80, 220),
                 (30, 200, 200), (240, 110, 180), (140, 140, 40))
MODEL_COLORS = {
    "none": (200, 200, 200), "cd": (255, 170, 0), "cv": (180, 80, 255),
    "ballistic": (0, 200, 255), "bounce-local": (60, 120, 255), "bounce-global": (20, 40, 200),
}
ELLIPSE_POINTS = 33
MAX_VIDEO_FRAMES = 30  # logged frames of a tracked video: enough to see it, a small file
JPEG_QUALITY = 75
CHOSEN_COLOR = (255, 60, 60)
# OpenCV's pixel centres are at whole numbers, rerun's at halves
PIXEL_CENTRE = np.array([0.5, 0.5])


def blueprint(dim: int, models: list[str], focus: list[str], costs: list[str],
              stream: bool, video: bool = False, cameras: tuple = ()) -> rrb.Blueprint:
    """The world view opens on the observations, the truth and the `focus` models (the
    viewer frames everything it shows, and a failing model's estimate can be metres off);
    a second tab shows every model; a tracked video comes first, in pixels. Beside it:
    each model's cost per iteration (a bar chart, visible on any timeline) and, for
    streams, the step times."""
    view = rrb.Spatial2DView if dim == 2 else rrb.Spatial3DView
    shown = ["/world/observations/**", "/world/truth"] + [f"/world/{m}/**" for m in focus]
    hidden = [f"- /world/{m}/ransac/hypothesis" for m in focus]  # no mid-path wildcards
    world = view(origin="/world", contents=shown + hidden, name="world: " + ", ".join(focus))
    everything = view(origin="/world", name="world: every model")
    tabs = [world, everything]
    if video:
        tabs.insert(0, rrb.Spatial2DView(origin="/video", name="video (pixels)"))
    for name in cameras:  # pixel observations: each camera's image, its pixels and the estimate
        tabs.append(rrb.Spatial2DView(origin=f"/cameras/{name}", name=f"camera {name} (pixels)"))
    plots = [rrb.BarChartView(origin=f"/plots/{m}/cost_by_iteration", name=f"{m}: cost")
             for m in costs]
    if stream:
        plots.append(rrb.TimeSeriesView(origin="/plots", name="stream step (ms)",
                                        contents=[f"/plots/{m}/step_ms" for m in models]))
    return rrb.Blueprint(rrb.Horizontal(rrb.Tabs(*tabs), rrb.Vertical(*plots),
                                        column_shares=[3, 1]), collapse_panels=True)


class RunLog:
    """The run's rerun recording: to an .rrd file at `path` (written whole when the run
    succeeds), and/or live to a running viewer or server at `connect` (a gRPC URL such as
    rerun+http://127.0.0.1:9876/proxy)."""

    def __init__(self, path: str | Path | None, dim: int, focus: tuple[str, ...] = (),
                 application_id: str = "fgphys", connect: str | None = None):
        self.path = None if path is None else Path(path)
        self.dim = dim
        self.focus = list(focus)
        self.models: list[str] = []
        self.costs: list[str] = []  # models with an optimiser cost
        self.stream = False
        self.video = False
        self.cameras: tuple[str, ...] = ()  # entity names of the cameras pixels were seen by
        self._causal: dict[str, list] = {}  # stream: the estimates as they were
        self._tmp = None if self.path is None else temporary_beside(self.path)
        self.rec = rr.RecordingStream(application_id, recording_id="fgphys-run")
        sinks = ([rr.GrpcSink(connect)] if connect else []) + \
            ([rr.FileSink(self._tmp)] if self._tmp else [])
        self.rec.set_sinks(*sinks)
        self._live = bool(connect)  # a viewer watches as it goes: its layout up front

    # -- archetypes in the run's dimension --------------------------------------------
    def _points(self, p_world, **kwargs):
        p_world = np.asarray(p_world, dtype=float).reshape(-1, self.dim)
        return (rr.Points2D if self.dim == 2 else rr.Points3D)(p_world, **kwargs)

    def _strips(self, strips, **kwargs):
        strips = [np.asarray(s, dtype=float).reshape(-1, self.dim) for s in strips]
        return (rr.LineStrips2D if self.dim == 2 else rr.LineStrips3D)(strips, **kwargs)

    def _at(self, k: int, t_s: float) -> None:
        self.rec.set_time("frame", sequence=int(k))
        self.rec.set_time("time", duration=float(t_s))

    # -- what a run has -----------------------------------------------------------------
    def log_observations(self, obs, cameras: tuple = ()) -> None:
        """Every observed point; pixels under each camera (`cameras`: their names)."""
        if not obs.pixels:
            self.rec.log("world/observations/all",
                         self._points(obs.p_world[obs.observed], colors=OBS_COLOR), static=True)
            return
        self.cameras = tuple(_camera_entity(name) for name in cameras)
        for c, name in enumerate(self.cameras):
            mine = obs.observed & (obs.camera == c)
            self.rec.log(f"cameras/{name}/observations/all",
                         rr.Points2D(obs.uv_px[mine] + PIXEL_CENTRE, colors=OBS_COLOR), static=True)

    def log_truth(self, p_world) -> None:
        self.rec.log("world/truth", self._strips([p_world], colors=TRUTH_COLOR), static=True)

    def log_estimate(self, obs, result) -> None:
        name = result.model
        self._seen(name)
        color = MODEL_COLORS.get(name, (255, 255, 255))
        base = f"world/{name}"
        self.rec.log(f"{base}/estimate", self._strips([result.p_world], colors=color), static=True)
        self._log_observations_used(base, obs, result)
        self._log_states(base, result, color)
        self._log_costs(name, result, color)
        self._log_notes(name, result)

    def log_objects(self, obs, result) -> None:
        """Several objects (fgphys.estimate.objects): each in its own colour, labelled with
        its id (its estimate, the detections it took, its position over time); the
        detections no object took, as clutter."""
        times = np.unique(obs.t_s)
        self._seen(result.model)
        for obj in result.objects:
            color = OBJECT_COLORS[obj.id % len(OBJECT_COLORS)]
            base, label = f"world/objects/{obj.id}", f"id {obj.id}"
            est = obj.estimate
            self.rec.log(f"{base}/estimate", self._strips([est.p_world], colors=color,
                                                          labels=[label]), static=True)
            self.rec.log(f"{base}/detections", self._points(obs.p_world[obj.rows], colors=color,
                                                            radii=0.004), static=True)
            # on the run's frame timeline: an object's k-th time is the run's k-th only if
            # it was there from the start
            for k, t, p in zip(np.searchsorted(times, est.t_s), est.t_s, est.p_world):
                self._at(int(k), float(t))
                self.rec.log(f"{base}/position", self._points(p, colors=color, radii=0.02,
                                                              labels=[label]))
            self.rec.reset_time()
        self.rec.log("world/objects/clutter", self._points(obs.p_world[result.clutter_rows],
                                                           colors=OUTLIER_COLOR), static=True)

    def _log_observations_used(self, base: str, obs, result) -> None:
        """The inliers and outliers, and RANSAC's sample and hypothesis."""
        used = np.zeros(len(obs.t_s), dtype=bool)
        used[result.chosen_row[result.inlier == 1.0]] = True
        rejected = obs.observed & ~used
        if obs.pixels:
            self._log_pixels_used(result, obs, used, rejected)
            return
        self.rec.log(f"{base}/inliers", self._points(obs.p_world[used], colors=INLIER_COLOR),
                     static=True)
        self.rec.log(f"{base}/outliers", self._points(obs.p_world[rejected], colors=OUTLIER_COLOR),
                     static=True)
        if result.ransac is not None:
            sample = list(result.ransac.sample_rows)
            self.rec.log(f"{base}/ransac/sample", self._points(obs.p_world[sample], radii=0.08,
                                                               colors=(255, 220, 0)), static=True)
            self.rec.log(f"{base}/ransac/hypothesis",
                         self._strips([result.ransac.states[:, :self.dim]], colors=(255, 220, 0)),
                         static=True)

    def _log_pixels_used(self, result, obs, used, rejected) -> None:
        """Per camera: the pixels the model used and rejected, and the estimate seen by it."""
        color = MODEL_COLORS.get(result.model, (255, 255, 255))
        for c, ((_, uv), name) in enumerate(zip(result.uv_px, self.cameras)):
            mine = obs.camera == c
            base = f"cameras/{name}/{result.model}"
            self.rec.log(f"{base}/inliers", rr.Points2D(obs.uv_px[used & mine] + PIXEL_CENTRE,
                                                        colors=INLIER_COLOR), static=True)
            self.rec.log(f"{base}/outliers", rr.Points2D(obs.uv_px[rejected & mine] + PIXEL_CENTRE,
                                                         colors=OUTLIER_COLOR), static=True)
            self.rec.log(f"{base}/estimate", rr.LineStrips2D([uv + PIXEL_CENTRE], colors=color),
                         static=True)

    def _log_states(self, base: str, result, color) -> None:
        """The estimate at each time, with its orientation and uncertainty where known."""
        q_world = result.q_world
        for k, t in enumerate(result.t_s):
            self._at(k, t)
            self.rec.log(f"{base}/position",
                         self._points(result.p_world[k], colors=color, radii=0.05))
            if q_world is not None:  # poses: a flat box turned with the estimated orientation
                w, x, y, z = q_world[k]
                self.rec.log(f"{base}/orientation", rr.Boxes3D(
                    centers=[result.p_world[k]], half_sizes=[ORIENTATION_BOX_M],
                    quaternions=[rr.Quaternion(xyzw=[x, y, z, w])], colors=[color]))
            if result.covariance is not None:
                self._log_uncertainty(f"{base}/uncertainty", result.p_world[k],
                                      result.covariance[k], color)
        self.rec.reset_time()

    def _log_costs(self, name: str, result, color) -> None:
        for i, cost in enumerate(result.costs):
            self.rec.set_time("iteration", sequence=i)
            self.rec.log(f"plots/{name}/cost", rr.Scalars(float(cost)))
        self.rec.reset_time()
        if result.costs:
            self.costs.append(name)
            self.rec.log(f"plots/{name}/cost_by_iteration",
                         rr.BarChart(np.asarray(result.costs, dtype=float), color=color), static=True)

    def _log_notes(self, name: str, result) -> None:
        """What the run found beside the trajectory: a simulator's rollouts, the dynamics
        breaks, a recording's segments, the estimated physical parameters."""
        sims = result.simulations_per_linearization
        if sims is not None and sims > 1:  # a simulator's rollouts, shared by every factor
            self.rec.log(f"plots/{name}/simulations_per_linearization",
                         rr.TextDocument(f"{sims:g} simulations per linearisation "
                                         f"({result.rollouts} rollouts over the last solve)"),
                         static=True)
        if result.breaks:  # where the dynamics break (fgphys.estimate.impulses)
            self.rec.log(f"plots/{name}/dynamics_breaks", rr.TextDocument("\n".join(
                f"between t = {a:.6g} s and {b:.6g} s" for a, b in result.breaks)), static=True)
        if result.segments:  # a recording cut into segments (fgphys.estimate.recording)
            self.rec.log(f"plots/{name}/segments", rr.TextDocument("\n".join(
                segment.describe() for segment in result.segments)), static=True)
        if result.parameters:  # the estimated physical parameters, as --params-out writes them
            lines = ["| parameter | value | sigma | unit |", "|---|---|---|---|"]
            for p in result.parameters:
                sigma = "n/a" if p.sigma is None else ", ".join(f"{x:.4g}" for x in p.sigma)
                lines.append(f"| {p.name} | {', '.join(f'{x:.4g}' for x in p.value)} | {sigma} "
                             f"| {p.unit} |")
            self.rec.log(f"plots/{name}/parameters",
                         rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN),
                         static=True)

    def log_stream_step(self, model: str, k: int, estimate, candidates, step_ms: float) -> None:
        if self._live and not self.stream:
            self.rec.send_blueprint(blueprint(self.dim, [model], [model], [], True, False, ()))
        self._seen(model)
        self.stream = True
        if np.all(np.isfinite(estimate.p_world)):
            self._causal.setdefault(model, []).append(np.asarray(estimate.p_world, dtype=float))
        color = MODEL_COLORS.get(model, (255, 255, 255))
        base = f"world/{model}"
        self._at(k, estimate.t_s)
        self.rec.log(f"{base}/position", self._points(estimate.p_world, colors=color, radii=0.05))
        if estimate.covariance is not None:
            self._log_uncertainty(f"{base}/uncertainty", estimate.p_world, estimate.covariance,
                                  color)
        taken = np.zeros(len(candidates), dtype=bool)
        if estimate.inlier and estimate.chosen is not None:
            taken[estimate.chosen] = True
        # before a seed nothing was tested: those candidates are neither used nor rejected
        untested = candidates if not estimate.seeded else candidates[:0]
        rejected = candidates[~taken] if estimate.seeded else candidates[:0]
        self.rec.log(f"{base}/candidates/inlier", self._points(candidates[taken], colors=INLIER_COLOR))
        self.rec.log(f"{base}/candidates/rejected", self._points(rejected, colors=OUTLIER_COLOR))
        self.rec.log(f"{base}/candidates/untested", self._points(untested, colors=OBS_COLOR))
        self.rec.log(f"plots/{model}/step_ms", rr.Scalars(float(step_ms)))

    def log_track(self, video_path, result) -> None:
        """A tracked video: the world view of its observations and estimate, and in pixels
        a subsample of its frames with every frame's candidates and the estimate drawn."""
        from fgphys.video.reading import frames

        obs, estimate = result.observations, result.estimate
        self.video = True
        self.log_observations(obs)
        self.log_estimate(obs, estimate)
        name = estimate.model
        color = MODEL_COLORS.get(name, (255, 255, 255))
        half = np.array([0.5, 0.5])  # OpenCV pixel centres to rerun's
        self.rec.log(f"video/{name}/estimate",
                     rr.LineStrips2D([result.uv_px + half], colors=color), static=True)
        n_frames = result.detections.n_frames
        step = max(1, -(-n_frames // MAX_VIDEO_FRAMES))
        for k, frame in enumerate(frames(video_path)):
            if k % step == 0:
                self._at(k, estimate.t_s[k])
                ok, jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                self.rec.log("video/frame", rr.EncodedImage(contents=jpeg.tobytes(),
                                                            media_type="image/jpeg"))
        uv_obs = result.detections.uv_px + half  # as seen (a rolling shutter undone in obs)
        _, row_time = obs.times()
        radius = result.detections.radius_px
        for k in range(n_frames):
            self._at(k, estimate.t_s[k])
            rows = np.flatnonzero((row_time == k) & obs.observed)
            chosen = rows == estimate.chosen_row[k] if estimate.inlier[k] == 1.0 else rows < 0
            self.rec.log("video/detections/chosen",
                         rr.Points2D(uv_obs[rows[chosen]], colors=CHOSEN_COLOR, radii=3.0))
            self.rec.log("video/detections/others",
                         rr.Points2D(uv_obs[rows[~chosen]], colors=OUTLIER_COLOR, radii=3.0))
            self.rec.log(f"video/{name}/position", rr.Ellipses2D(
                centers=[result.uv_px[k] + half], half_sizes=[[radius, radius]], colors=color))
            if estimate.covariance is not None:
                self._log_uncertainty(f"video/{name}/uncertainty", result.uv_px[k] + half,
                                      result.pixel_covariance(k), color, 2)
        self.rec.reset_time()

    def _log_uncertainty(self, entity: str, center, covariance, color, dim: int | None = None):
        """The two-sigma ellipsoid (3D) or ellipse (2D) of the position part of a covariance;
        nothing where it is not known (a recording's segment left as observed)."""
        d = dim or self.dim
        block = np.asarray(covariance, dtype=float)[:d, :d]
        if np.all(np.isfinite(block)):
            self.rec.log(entity, self._uncertainty(center, block, color, d))

    def _uncertainty(self, center, covariance, color, dim: int):
        d = dim
        values, vectors = np.linalg.eigh(covariance)
        half = 2.0 * np.sqrt(np.maximum(values, 0.0))
        if d == 3:
            if np.linalg.det(vectors) < 0:
                vectors[:, 0] = -vectors[:, 0]
            return rr.Ellipsoids3D(centers=[center], half_sizes=[half],
                                   quaternions=[rr.Quaternion(xyzw=_quaternion_xyzw(vectors))],
                                   colors=color)
        angle = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_POINTS)
        ring = np.asarray(center, dtype=float)[:, None] + (vectors * half) @ np.vstack(
            [np.cos(angle), np.sin(angle)])
        return rr.LineStrips2D([ring.T], colors=color)

    def _seen(self, model: str) -> None:
        if model not in self.models:
            self.models.append(model)

    def close(self) -> None:
        for model, path in self._causal.items():
            self.rec.log(f"world/{model}/estimate", self._strips(
                [np.array(path)], colors=MODEL_COLORS.get(model, (255, 255, 255))), static=True)
        self.rec.send_blueprint(blueprint(self.dim, self.models, self.focus or self.models,
                                          self.costs, self.stream, self.video, self.cameras))
        self.rec.flush()
        self.rec.disconnect()
        if self._tmp:
            commit(self._tmp, self.path)

    def abandon(self) -> None:
        self.rec.disconnect()
        if self._tmp:
            discard(self._tmp)

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abandon()  # a failed run leaves no log
        return False


@contextlib.contextmanager
def optional_log(path, dim: int, focus: tuple[str, ...] = (), connect: str | None = None):
    """A RunLog for `path` and/or `connect` (closed on success, abandoned on failure), or
    None for neither."""
    if not path and not connect:
        yield None
        return
    with RunLog(path or None, dim, focus, connect=connect) as log:
        yield log


def _camera_entity(name) -> str:
    return "camera" if name is None else str(name)


def _quaternion_xyzw(rotation: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a proper rotation matrix (Shepperd's method)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return list(q / np.linalg.norm(q))

"""Synthetic test videos like the paper's Fig. 3: a shaded ball thrown, bouncing or rolling
in front of a textured wall and floor, drawn with OpenCV and numpy, with motion blur (the
shutter open over part of the frame interval), glare (a specular highlight), stationary
occluders, same-coloured distractors standing in front of the ball's path, a floor that may
be tilted, and sensor noise; written as real video files with per-frame ground-truth labels
and the scene file `fgphys track` needs.

The truth comes from this module's own integrator (exact free flight under gravity, the
contact time with the possibly tilted floor plane solved within each substep, rolling
without slipping at 5/7 of the slope's acceleration), not from the estimator's models, so
a tilted floor is a real mismatch for them. Labels are the ball centre at each frame's time
(the middle of its exposure) and the fraction of the ball that is visible."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from fgphys.video.camera import PlanarCamera

GRAVITY_M_S2 = 9.81
SUBSTEP_S = 1e-3  # integrator step; flight and rolling are exact within it, contacts solved
REST_SPEED_M_S = 0.05  # normal speed below which a bounce ends in rolling
ROLLING_FACTOR = 5.0 / 7.0  # a solid sphere rolling without slipping on a slope
BLUR_SAMPLES = 9  # sub-frame renders averaged over the exposure
LABEL_HEADER = ["frame", "t", "u", "v", "x", "y", "visible"]


@dataclass(frozen=True)
class Occluder:
    """A stationary box in front of the ball (pixels: x, y, w, h)."""

    box_px: tuple[int, int, int, int]
    color_bgr: tuple[int, int, int] = (120, 110, 100)


@dataclass(frozen=True)
class Distractor:
    """A stationary ellipse in front of the ball, coloured like it (pixels)."""

    center_px: tuple[float, float]
    half_axes_px: tuple[float, float]
    color_bgr: tuple[int, int, int]


@dataclass(frozen=True)
class SequenceSpec:
    name: str
    p0_m: tuple[float, float]  # ball centre at frame 0 (world, y up)
    v0_m_s: tuple[float, float]
    frames: int = 90
    width: int = 640
    height: int = 480
    fps: float = 30.0
    px_per_m: float = 200.0
    origin_px: tuple[float, float] = (0.0, 480.0)
    radius_m: float = 0.1
    restitution: float = 0.8
    floor_height_m: float = 0.4  # the floor surface at world x = floor_pivot_m
    floor_pivot_m: float = 1.6
    floor_tilt_deg: float = 0.0  # positive: the floor rises to the right
    rolling: bool = False  # the ball starts on the floor (p0 then sets only x)
    ball_bgr: tuple[int, int, int] = (50, 190, 70)
    glare: bool = False
    exposure: float = 0.0  # fraction of the frame interval the shutter is open
    noise_sigma: float = 3.0  # sensor noise, grey levels
    occluders: tuple[Occluder, ...] = ()
    distractors: tuple[Distractor, ...] = ()
    seed: int = 0

    @property
    def camera(self) -> PlanarCamera:
        return PlanarCamera(self.px_per_m, self.origin_px, self.fps)

    @property
    def radius_px(self) -> float:
        return self.radius_m * self.px_per_m


@dataclass(frozen=True)
class Truth:
    """The ball at frame times: positions (world and pixels) and visible fraction."""

    t_s: np.ndarray  # (F,)
    p_world: np.ndarray  # (F, 2)
    uv_px: np.ndarray  # (F, 2)
    visible: np.ndarray  # (F,) in [0, 1]


@dataclass(frozen=True)
class RenderedSequence:
    video: Path
    scene: Path
    labels: Path
    truth: Truth


# -- the truth ------------------------------------------------------------------------
class _Floor:
    def __init__(self, spec: SequenceSpec):
        angle = math.radians(spec.floor_tilt_deg)
        self.tangent = np.array([math.cos(angle), math.sin(angle)])
        self.normal = np.array([-math.sin(angle), math.cos(angle)])
        self.point = np.array([spec.floor_pivot_m, spec.floor_height_m])

    def height_at(self, x_m: np.ndarray) -> np.ndarray:
        return self.point[1] + (np.asarray(x_m) - self.point[0]) * self.tangent[1] / self.tangent[0]


def simulate_truth(spec: SequenceSpec, t_s: np.ndarray) -> np.ndarray:
    """Ball centres (len(t_s), 2) at sorted times t_s >= 0, from the spec's start state."""
    floor = _Floor(spec)
    g = np.array([0.0, -GRAVITY_M_S2])
    r, e = spec.radius_m, spec.restitution
    p = np.array(spec.p0_m, dtype=float)
    v = np.array(spec.v0_m_s, dtype=float)
    rolling = spec.rolling
    if rolling:  # on the floor, moving along it
        p = p - (floor.normal @ (p - floor.point) - r) * floor.normal
        v = (v @ floor.tangent) * floor.tangent
    slope_accel = ROLLING_FACTOR * (g @ floor.tangent) * floor.tangent
    out = np.empty((len(t_s), 2))
    t = 0.0
    for i, target in enumerate(np.asarray(t_s, dtype=float)):
        while t < target - 1e-12:
            h = min(SUBSTEP_S, target - t)
            if rolling:
                p, v = p + v * h + 0.5 * slope_accel * h * h, v + slope_accel * h
            else:
                p, v, rolling = _flight_step(p, v, h, g, floor, r, e)
            t += h
        out[i] = p
    return out


def _flight_step(p, v, h, g, floor, r, e):
    """Exact flight over h, or to the contact inside h, a bounce, and on to the end of h."""
    gap = floor.normal @ (p - floor.point) - r
    vn, gn = floor.normal @ v, floor.normal @ g
    # gap + vn s + gn s^2 / 2 = 0, its first root in (0, h] with the ball moving in
    hit = _first_root(0.5 * gn, vn, gap, h) if gap >= 0.0 else None
    if hit is None:
        return p + v * h + 0.5 * g * h * h, v + g * h, False
    p = p + v * hit + 0.5 * g * hit * hit
    v = v + g * hit
    vn = floor.normal @ v
    v = v - (1.0 + e) * vn * floor.normal
    if -e * vn < REST_SPEED_M_S:
        v = v - (floor.normal @ v) * floor.normal
        return p, v, True
    p, v, rolling = _flight_step(p, v, h - hit, g, floor, r, e)
    return p, v, rolling


def _first_root(a, b, c, h):
    """Smallest s in (0, h] with a s^2 + b s + c = 0 and the gap closing (c >= 0)."""
    roots = []
    if abs(a) < 1e-15:
        if b < 0:
            roots = [-c / b]
    else:
        disc = b * b - 4 * a * c
        if disc >= 0:
            sq = math.sqrt(disc)
            roots = [(-b - sq) / (2 * a), (-b + sq) / (2 * a)]
    roots = [s for s in roots if 1e-12 < s <= h and b + 2 * a * s < 0]
    return min(roots) if roots else None


# -- drawing --------------------------------------------------------------------------
def background_image(spec: SequenceSpec, rng: np.random.Generator) -> np.ndarray:
    """A wall with a soft vertical gradient, blotchy texture and a few coloured panels,
    over a floor along the (tilted) floor line."""
    h, w = spec.height, spec.width
    rows = np.linspace(0.0, 1.0, h)[:, None, None]
    wall = np.array([200.0, 205.0, 210.0]) - 30.0 * rows + np.zeros((1, w, 1))
    texture = cv2.GaussianBlur(rng.normal(0.0, 1.0, (h, w)).astype(np.float32), (0, 0), 6)
    wall = wall + 60.0 * texture[..., None]
    image = wall
    for _ in range(3):  # posters: colours far from the ball's
        x, y = int(rng.uniform(0, w - 120)), int(rng.uniform(0, h * 0.5))
        color = rng.choice([(170, 80, 60), (60, 60, 170), (150, 150, 150)])
        cv2.rectangle(image, (x, y), (x + int(rng.uniform(60, 120)), y + int(rng.uniform(40, 90))),
                      tuple(float(c) for c in color), -1)
    floor = _Floor(spec)
    camera = spec.camera
    xs = np.array([camera.to_world(np.array([0.0, 0.0]))[0],
                   camera.to_world(np.array([float(w), 0.0]))[0]])
    line = camera.to_px(np.column_stack([xs, floor.height_at(xs)]))
    polygon = np.array([line[0], line[1], [w, h], [0, h]], dtype=np.float64)
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(polygon * 16).astype(np.int32)], 255, cv2.LINE_AA, shift=4)
    planks = 90.0 + 25.0 * np.sin(np.arange(w) / 9.0)[None, :] + 20.0 * texture
    floor_bgr = np.stack([planks * 0.55, planks * 0.75, planks], axis=-1)
    alpha = (mask.astype(np.float32) / 255.0)[..., None]
    return image * (1.0 - alpha) + floor_bgr * alpha


def ball_layer(spec: SequenceSpec, center_px: np.ndarray, x0: int, y0: int, pw: int, ph: int):
    """Colour and coverage of the ball over the patch [x0, x0+pw) x [y0, y0+ph): a sphere
    lit from the upper left, with a specular highlight when the spec has glare."""
    r = spec.radius_px
    xs = np.arange(x0, x0 + pw) - center_px[0]
    ys = np.arange(y0, y0 + ph) - center_px[1]
    dx, dy = np.meshgrid(xs, ys)
    dist = np.sqrt(dx * dx + dy * dy)
    alpha = np.clip(r + 0.5 - dist, 0.0, 1.0)
    nx, ny = np.clip(dx / r, -1, 1), np.clip(dy / r, -1, 1)
    nz = np.sqrt(np.clip(1.0 - nx * nx - ny * ny, 0.0, 1.0))
    light = np.array([-0.45, -0.55, 0.70])
    light /= np.linalg.norm(light)
    lambert = np.clip(nx * light[0] + ny * light[1] + nz * light[2], 0.0, 1.0)
    color = np.array(spec.ball_bgr, dtype=float) * (0.45 + 0.55 * lambert)[..., None]
    if spec.glare:
        half = light + np.array([0.0, 0.0, 1.0])
        half /= np.linalg.norm(half)
        spec_term = np.clip(nx * half[0] + ny * half[1] + nz * half[2], 0.0, 1.0) ** 60
        color = color + 255.0 * spec_term[..., None]
    return np.clip(color, 0, 255), alpha


def front_layer(spec: SequenceSpec, rng: np.random.Generator):
    """What stands in front of the ball: its colour image and coverage (occluders and
    distractors, the latter with a little texture so they are not flat)."""
    h, w = spec.height, spec.width
    layer = np.zeros((h, w, 3), np.float32)
    mask = np.zeros((h, w), np.uint8)
    for occ in spec.occluders:
        x, y, bw, bh = occ.box_px
        cv2.rectangle(layer, (x, y), (x + bw - 1, y + bh - 1), tuple(float(c) for c in occ.color_bgr), -1)
        cv2.rectangle(mask, (x, y), (x + bw - 1, y + bh - 1), 255, -1)
    for dis in spec.distractors:
        center = tuple(int(round(c * 16)) for c in dis.center_px)
        axes = tuple(int(round(a * 16)) for a in dis.half_axes_px)
        one = np.zeros((h, w), np.uint8)
        cv2.ellipse(one, center, axes, 0, 0, 360, 255, -1, cv2.LINE_AA, shift=4)
        shade = 0.85 + 0.15 * cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3)
        color = np.array(dis.color_bgr, np.float32)[None, None, :] * shade[..., None]
        a = (one.astype(np.float32) / 255.0)[..., None]
        layer = layer * (1 - a) + color * a
        mask = np.maximum(mask, one)
    return layer, mask.astype(np.float32) / 255.0


def exposures(spec: SequenceSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame times, the sub-frame offsets the shutter is open over (BLUR_SAMPLES of
    them, or one where there is no exposure) and the ball's centres then,
    (frames, offsets, 2) in the world."""
    offsets = (np.linspace(-0.5, 0.5, BLUR_SAMPLES) * spec.exposure / spec.fps
               if spec.exposure > 0 else np.zeros(1))
    t_frames = np.arange(spec.frames) / spec.fps
    times = (t_frames[:, None] + offsets[None, :]).ravel()
    order = np.argsort(times, kind="stable")
    positions = np.empty((len(times), 2))
    positions[order] = simulate_truth(spec, np.maximum(times[order], 0.0))
    return t_frames, offsets, positions.reshape(spec.frames, len(offsets), 2)


def draw_ball(frame: np.ndarray, spec: SequenceSpec, centers: np.ndarray):
    """The ball averaged over its sub-frame positions `centers` (motion blur) into `frame`
    (float); the patch it was drawn in (x0, y0, x1, y1), or None where it is off the frame."""
    pad = int(math.ceil(spec.radius_px)) + 2
    x0 = max(int(np.floor(centers[:, 0].min())) - pad, 0)
    y0 = max(int(np.floor(centers[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(centers[:, 0].max())) + pad, spec.width)
    y1 = min(int(np.ceil(centers[:, 1].max())) + pad, spec.height)
    if x1 <= x0 or y1 <= y0:
        return None
    patch = frame[y0:y1, x0:x1]
    mixed = np.zeros_like(patch)
    for c in centers:
        color, alpha = ball_layer(spec, c, x0, y0, x1 - x0, y1 - y0)
        mixed += patch * (1 - alpha[..., None]) + color * alpha[..., None]
    frame[y0:y1, x0:x1] = mixed / len(centers)
    return x0, y0, x1, y1


def render_frames(spec: SequenceSpec):
    """Yield (frame BGR uint8, label) for each frame; label = (t_s, p_world, uv_px, visible)."""
    rng = np.random.default_rng(spec.seed)
    background = background_image(spec, rng).astype(np.float32)
    front, front_alpha = front_layer(spec, rng)
    camera = spec.camera
    r = spec.radius_px
    t_frames, offsets, positions = exposures(spec)
    mid = len(offsets) // 2
    for k in range(spec.frames):
        centers = camera.to_px(positions[k])
        frame = background.copy()
        box = draw_ball(frame, spec, centers)
        visible = 0.0
        if box is not None:
            x0, y0, x1, y1 = box
            _, alpha = ball_layer(spec, centers[mid], x0, y0, x1 - x0, y1 - y0)
            seen = alpha * (1.0 - front_alpha[y0:y1, x0:x1])
            visible = float(seen.sum() / (math.pi * r * r))
        a = front_alpha[..., None]
        frame = frame * (1 - a) + front * a
        frame += np.float32(spec.noise_sigma) * rng.standard_normal(frame.shape, dtype=np.float32)
        label = (float(t_frames[k]), positions[k, mid], centers[mid], min(visible, 1.0))
        yield np.clip(np.round(frame), 0, 255).astype(np.uint8), label


def first_bbox(spec: SequenceSpec, margin: float = 1.4) -> tuple[int, int, int, int]:
    """A loose box (x, y, w, h) around the ball in frame 0: `margin` radii each side, so
    background pixels are inside it, as a user's hand-drawn box would have."""
    u, v = spec.camera.to_px(simulate_truth(spec, np.zeros(1))[0])
    half = margin * spec.radius_px
    x, y = int(math.floor(u - half)), int(math.floor(v - half))
    return x, y, int(math.ceil(2 * half)), int(math.ceil(2 * half))


def scene_toml(spec: SequenceSpec) -> str:
    """What the estimator is told: a level floor through the true floor's height at the
    image centre (the model has no tilt), the ball, the camera and the first box."""
    floor = _Floor(spec)
    centre_x = spec.camera.to_world(np.array([spec.width / 2.0, 0.0]))[0]
    box = first_bbox(spec)
    return (
        "[world]\ngravity = [0.0, -9.81]\n"
        f"floor_height = {float(floor.height_at(centre_x))!r}\n\n"
        f"[ball]\nradius = {spec.radius_m!r}\nrestitution = {spec.restitution!r}\n\n"
        f"[camera]\nkind = \"planar\"\npx_per_m = {spec.px_per_m!r}\n"
        f"origin_px = [{spec.origin_px[0]!r}, {spec.origin_px[1]!r}]\nfps = {spec.fps!r}\n\n"
        f"[track]\nfirst_bbox = [{box[0]}, {box[1]}, {box[2]}, {box[3]}]\n")


def render_sequence(spec: SequenceSpec, out_dir: str | Path) -> RenderedSequence:
    """Write `<name>.mp4` (MPEG-4 part 2), `<name>.toml` and `<name>.labels.csv` to out_dir."""
    out_dir = Path(out_dir)
    video = out_dir / f"{spec.name}.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), spec.fps,
                             (spec.width, spec.height))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {video}")
    t_s, p_world, uv_px, visible = [], [], [], []
    try:
        for frame, (t, p, uv, seen) in render_frames(spec):
            writer.write(frame)
            t_s.append(t)
            p_world.append(p)
            uv_px.append(uv)
            visible.append(seen)
    finally:
        writer.release()
    truth = Truth(np.array(t_s), np.array(p_world), np.array(uv_px), np.array(visible))
    labels = write_labels(out_dir / f"{spec.name}.labels.csv", truth)
    scene = out_dir / f"{spec.name}.toml"
    scene.write_text(scene_toml(spec))
    return RenderedSequence(video, scene, labels, truth)


def write_labels(path: Path, truth: Truth) -> Path:
    """The labels CSV (LABEL_HEADER), a row per frame."""
    lines = [",".join(LABEL_HEADER)]
    for k in range(len(truth.t_s)):
        lines.append(",".join([str(k)] + [repr(float(x)) for x in (
            truth.t_s[k], *truth.uv_px[k], *truth.p_world[k], round(truth.visible[k], 4))]))
    path.write_text("\n".join(lines) + "\n")
    return path


def read_labels(path: str | Path) -> Truth:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return Truth(data["t"], np.column_stack([data["x"], data["y"]]),
                 np.column_stack([data["u"], data["v"]]), data["visible"])


# -- the paper's four sequences ---------------------------------------------------------
PAPER_SEQUENCES = ("a", "b", "c", "d")
OCCLUDER_BGR = (95, 85, 140)  # a dull brown-red box: nothing like the ball
POLE_BGR = (70, 70, 75)


def paper_sequence(name: str, seed: int, frames: int | None = None) -> SequenceSpec:
    """One of Fig. 3's sequences, its throw, texture and noise drawn from `seed`:
    (a) a bounce with glare and motion blur; (b) a bounce hidden behind a stationary box;
    (c) a roll behind a box on a floor tilted by 1-2 degrees; (d) a bounce with blur and
    glare, partly and fully hidden by a pole, then fully behind a same-coloured distractor
    that stays in view."""
    if name not in PAPER_SEQUENCES:
        raise ValueError(f"unknown sequence {name!r} (one of {PAPER_SEQUENCES})")
    rng = np.random.default_rng([seed, PAPER_SEQUENCES.index(name)])
    frames = frames or {"a": 75, "b": 75, "c": 75, "d": 90}[name]
    duration = frames / 30.0
    speed_x = rng.uniform(2.2, 2.6) / duration  # crosses most of the 3.2 m wide view
    base = dict(name=name, frames=frames, seed=int(rng.integers(1 << 31)),
                noise_sigma=float(rng.uniform(2.0, 4.0)))
    if name == "c":
        tilt = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 2.0))
        spec = SequenceSpec(p0_m=(0.35, 0.5), v0_m_s=(speed_x, 0.0), rolling=True,
                            floor_tilt_deg=tilt, exposure=0.3, **base)
        return _with_box_over(spec, frames // 2, width_px=int(rng.uniform(80, 110)),
                              height_px=90)
    p0 = (float(rng.uniform(0.3, 0.45)), float(rng.uniform(1.4, 1.8)))
    v0 = (speed_x, float(rng.uniform(-0.3, 1.0)))
    glare = name in ("a", "d")
    exposure = {"a": 0.7, "b": 0.3, "d": 0.6}[name]
    spec = SequenceSpec(p0_m=p0, v0_m_s=v0, glare=glare, exposure=exposure, **base)
    if name == "a":
        return spec
    if name == "b":
        return _with_box_over(spec, _bounce_frame(spec, 0.55), width_px=int(rng.uniform(90, 120)),
                              height_px=int(rng.uniform(140, 180)))
    return _with_pole_and_distractor(spec, rng)


def _truth_px(spec: SequenceSpec) -> np.ndarray:
    return spec.camera.to_px(simulate_truth(spec, np.arange(spec.frames) / spec.fps))


def _bounce_frame(spec: SequenceSpec, near: float) -> int:
    """The frame of the bounce nearest `near` x the sequence (a local maximum of v)."""
    v = _truth_px(spec)[:, 1]
    lows = [k for k in range(1, spec.frames - 1) if v[k] >= v[k - 1] and v[k] >= v[k + 1]]
    return min(lows, key=lambda k: abs(k - near * spec.frames)) if lows else spec.frames // 2


def _floor_v_px(spec: SequenceSpec, u_px: float) -> float:
    x = spec.camera.to_world(np.array([u_px, 0.0]))[0]
    return float(spec.camera.to_px(np.array([x, float(_Floor(spec).height_at(x))]))[1])


def _with_box_over(spec: SequenceSpec, frame: int, width_px: int, height_px: int) -> SequenceSpec:
    """A box standing on the floor, centred on the ball's position at `frame`."""
    u = float(_truth_px(spec)[frame, 0])
    bottom = _floor_v_px(spec, u) + 6
    box = (int(u - width_px / 2), int(bottom - height_px), width_px, height_px)
    return replace(spec, occluders=(Occluder(box, OCCLUDER_BGR),))


def _with_pole_and_distractor(spec: SequenceSpec, rng) -> SequenceSpec:
    """A thin pole at about a third of the way (the ball partly, then all but fully hidden
    as it passes) and a same-coloured blob on the floor over a later bounce, in front of it,
    a slightly different shade of the ball's colour."""
    uv = _truth_px(spec)
    r = spec.radius_px
    pole_u = float(uv[int(0.3 * spec.frames), 0])
    pole = Occluder((int(pole_u - 0.6 * r), 0, int(1.9 * r), spec.height), POLE_BGR)
    k = _bounce_frame(spec, 0.7)
    u = float(uv[k, 0])
    half = (float(rng.uniform(2.0, 2.4) * r), float(rng.uniform(2.6, 3.0) * r))
    center = (u, _floor_v_px(spec, u) - half[1] + 4)
    shade = np.array(spec.ball_bgr) + rng.integers(-12, 13, size=3)
    distractor = Distractor(center, half, tuple(int(c) for c in np.clip(shade, 0, 255)))
    return replace(spec, occluders=(pole,), distractors=(distractor,))

"""Synthetic clips made to look like broadcast footage (issue 22's test bed): 1280x720 at
25 fps, a small ball (radius 5-10 px) thrown over a court and bouncing, with motion blur,
sensor noise and JPEG compression on top of the video codec's; a static shape of the
ball's colour 5-20 times its area (a logo); two or three large players moving about behind
the ball; a second ball of the same colour on a path no physics makes (a circle at constant
speed); and 10% of frames with the ball hidden (not drawn: as if behind a player). The
truth comes from fgphys.study.render's own integrator, as for the paper-like clips."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from fgphys.study.render import (Distractor, RenderedSequence, SequenceSpec, Truth,
                                 background_image, draw_ball, exposures, front_layer,
                                 scene_toml, write_labels)

WIDTH, HEIGHT, FPS = 1280, 720, 25.0
JPEG_QUALITY = 70
HIDDEN_FRACTION = 0.10


@dataclass(frozen=True)
class Player:
    """A large moving distractor: a torso ellipse and a head, sliding and bobbing (pixels)."""

    start_px: tuple[float, float]
    velocity_px_s: tuple[float, float]
    half_axes_px: tuple[float, float]
    color_bgr: tuple[int, int, int]

    def center(self, t_s: float) -> np.ndarray:
        bob = 6.0 * math.sin(2.0 * math.pi * 1.5 * t_s)
        return np.array(self.start_px) + np.array(self.velocity_px_s) * t_s + [0.0, bob]


@dataclass(frozen=True)
class BroadcastSpec:
    ball: SequenceSpec  # the ball's flight, camera and look; its distractors the static logo
    players: tuple[Player, ...]
    second_ball: tuple[tuple[float, float], float, float]  # circle centre px, radius px, rad/s
    hidden: tuple[int, ...]  # frames without the ball
    jpeg_quality: int = JPEG_QUALITY


def broadcast_spec(seed: int, frames: int = 50) -> BroadcastSpec:
    """One clip's draw: the ball's radius, throw and colour, the logo, players, second
    ball and hidden frames all from `seed`."""
    rng = np.random.default_rng(seed)
    radius_px = rng.uniform(5.0, 10.0)
    px_per_m = 60.0
    colour = tuple(int(c) for c in rng.choice([(40, 200, 230), (50, 190, 70), (200, 80, 40)]))
    x0 = rng.uniform(2.0, 5.0)
    ball = SequenceSpec(
        name=f"broadcast-{seed}", p0_m=(x0, rng.uniform(3.0, 5.0)),
        v0_m_s=(rng.uniform(4.0, 7.0), rng.uniform(2.0, 5.0)), frames=frames, width=WIDTH,
        height=HEIGHT, fps=FPS, px_per_m=px_per_m, origin_px=(0.0, float(HEIGHT)),
        radius_m=radius_px / px_per_m, restitution=0.7, floor_height_m=1.0, floor_pivot_m=10.0,
        ball_bgr=colour, glare=True, exposure=0.6, noise_sigma=5.0, seed=seed)
    area = math.pi * radius_px ** 2 * rng.uniform(5.0, 20.0)
    aspect = rng.uniform(1.5, 3.0)
    half = (math.sqrt(area * aspect / math.pi), math.sqrt(area / (aspect * math.pi)))
    logo = Distractor((rng.uniform(200, 1080), rng.uniform(80, 250)), half, colour)
    players = tuple(Player((rng.uniform(100, 1180), rng.uniform(380, 520)),
                           (rng.uniform(-150, 150), rng.uniform(-20, 20)),
                           (rng.uniform(35, 50), rng.uniform(90, 120)),
                           tuple(int(c) for c in rng.integers(30, 120, 3)))
                    for _ in range(int(rng.integers(2, 4))))
    second = ((rng.uniform(300, 980), rng.uniform(200, 400)), rng.uniform(60, 120),
              rng.uniform(2.0, 4.0))
    hidden = tuple(sorted(int(k) for k in rng.choice(np.arange(1, frames), int(
        round(HIDDEN_FRACTION * frames)), replace=False)))
    return BroadcastSpec(replace(ball, distractors=(logo,)), players, second, hidden)


def _draw_players(frame: np.ndarray, players, t_s: float) -> None:
    for player in players:
        u, v = player.center(t_s)
        a, b = player.half_axes_px
        color = tuple(float(c) for c in player.color_bgr)
        cv2.ellipse(frame, (int(u), int(v)), (int(a), int(b)), 0, 0, 360, color, -1, cv2.LINE_AA)
        cv2.circle(frame, (int(u), int(v - b - 0.35 * a)), int(0.45 * a), (120, 150, 190), -1,
                   cv2.LINE_AA)


def broadcast_frames(spec: BroadcastSpec):
    """Yield (frame BGR uint8, (t_s, p_world, uv_px, visible)) for each frame."""
    ball = spec.ball
    rng = np.random.default_rng(ball.seed)
    background = background_image(ball, rng).astype(np.float32)
    logo, logo_alpha = front_layer(ball, rng)
    t_frames, offsets, positions = exposures(ball)
    (cu, cv_), circle, omega = spec.second_ball
    mid = len(offsets) // 2
    for k, t in enumerate(t_frames):
        frame = background.copy()
        a = logo_alpha[..., None]
        frame = frame * (1 - a) + logo * a  # the logo is painted on the court: behind all
        _draw_players(frame, spec.players, float(t))
        angles = omega * (t + offsets)
        draw_ball(frame, ball, np.column_stack([cu + circle * np.cos(angles),
                                                 cv_ + circle * np.sin(angles)]))
        centers = ball.camera.to_px(positions[k])
        seen = k not in spec.hidden and 0 <= centers[mid, 0] < ball.width \
            and 0 <= centers[mid, 1] < ball.height
        if k not in spec.hidden:
            draw_ball(frame, ball, centers)
        frame += np.float32(ball.noise_sigma) * rng.standard_normal(frame.shape, dtype=np.float32)
        image = np.clip(np.round(frame), 0, 255).astype(np.uint8)
        _, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, spec.jpeg_quality])
        yield cv2.imdecode(jpeg, cv2.IMREAD_COLOR), (float(t), positions[k, mid], centers[mid],
                                                     1.0 if seen else 0.0)


def render_broadcast(spec: BroadcastSpec, out_dir: str | Path) -> RenderedSequence:
    """Write `<name>.mp4`, `<name>.toml` (the scene with a box on frame 0) and
    `<name>.labels.csv` to out_dir."""
    out_dir = Path(out_dir)
    ball = spec.ball
    video = out_dir / f"{ball.name}.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), ball.fps,
                             (ball.width, ball.height))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {video}")
    rows = []
    try:
        for frame, label in broadcast_frames(spec):
            writer.write(frame)
            rows.append(label)
    finally:
        writer.release()
    truth = Truth(*(np.array([row[i] for row in rows]) for i in range(4)))
    labels = write_labels(out_dir / f"{ball.name}.labels.csv", truth)
    scene = out_dir / f"{ball.name}.toml"
    scene.write_text(scene_toml(ball))
    return RenderedSequence(video, scene, labels, truth)

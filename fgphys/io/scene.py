"""The scene file (TOML): world, ball, camera, track and estimator settings, read into
frozen dataclasses and checked once, here. Unknown keys, wrong types and impossible values
are InputErrors that name the file and the key."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgphys.errors import InputError, read_input_file
from fgphys.io.cameras import CameraSettings, read_camera, read_cameras
from fgphys.io.toml_values import is_number, names, no_unknown, number, table, vector
from fgphys.io.settings import (DETECTABLE, DYNAMICS_NOISE, HELD_MODELS, KERNELS, PARAMETERS, POSE_COSTS, EstimatorSettings,
                             settings_keys)


@dataclass(frozen=True)
class Box:
    center: tuple[float, ...]
    half_extents: tuple[float, ...]
    restitution: float | None = None


@dataclass(frozen=True)
class TrackSettings:
    """`[track]`: where the ball is in one frame of a video, if the user says; how many
    objects the observations hold."""

    first_bbox: tuple[float, float, float, float] | None = None  # x, y, w, h in pixels
    bbox_frame: int = 0  # the frame the box is drawn on
    # rows sharing a time are this many objects' detections (or clutter); None: found
    # ("auto"); 1: they are alternatives for one ball
    objects: int | None = 1


@dataclass(frozen=True)
class Scene:
    gravity: tuple[float, ...] = (0.0, 0.0, -9.81)
    floor_height: float | None = None  # None: no floor
    # radians: the floor's normal turned from -gravity (2D: one angle in the plane; 3D:
    # about the world x axis, then y); () for a level floor
    floor_tilt: tuple[float, ...] = ()
    radius: float | None = None  # None: not given (see ball_radius)
    mass: float = 1.0
    restitution: float = 1.0
    tangential_restitution: float = 1.0  # the velocity along the floor kept at a bounce
    # I / (m r^2): on a tilted floor a resting ball rolls down with g sin(tilt) / (1 + it);
    # 0.4 (the default) a solid ball rolling without slipping, as pybullet's sphere does,
    # 2/3 a hollow one, 0 a frictionless slide
    inertia: float = 0.4
    linear_damping: float = 0.0
    friction: float = 0.0
    drag: float = 0.0
    # Magnus lift: acceleration magnus * spin x v, spin in rad/s (1 number in 2D: about the
    # plane's normal; 3 in 3D) held constant over the flight
    magnus: float = 0.0
    spin: tuple[float, ...] = ()
    boxes: tuple[Box, ...] = ()
    camera: CameraSettings | None = None  # None: no [camera] table
    cameras: tuple[CameraSettings, ...] = ()  # [[cameras]]: several, each named
    track: TrackSettings = TrackSettings()
    estimator: EstimatorSettings = EstimatorSettings()

    @property
    def dim(self) -> int:
        return len(self.gravity)

    @property
    def pinhole_cameras(self) -> tuple[CameraSettings, ...]:
        """The calibrated perspective cameras pixel observations are seen through: the
        `[[cameras]]`, or a pinhole `[camera]`; () where there are none."""
        if self.cameras:
            return self.cameras
        return (self.camera,) if self.camera is not None and self.camera.pinhole else ()


def ball_radius(scene: Scene, needed_by: str) -> float:
    """The ball's radius, which `needed_by` (a phrase: "model 'bounce-global'") needs; an
    InputError naming the key where the scene leaves it out."""
    if scene.radius is None:
        raise InputError(f"ball.radius: missing; {needed_by} needs the ball's radius (m)")
    return scene.radius


_WORLD_KEYS = {"gravity", "floor_height", "floor_tilt", "box"}
_BALL_KEYS = {"radius", "mass", "restitution", "tangential_restitution", "linear_damping",
              "friction", "drag", "magnus", "spin", "inertia"}
_BOX_KEYS = {"center", "half_extents", "restitution"}
_TRACK_KEYS = {"first_bbox", "bbox_frame", "objects"}
_TOP_KEYS = {"world", "ball", "camera", "cameras", "track", "estimator"}


def load_scene(path: str | Path) -> Scene:
    return decode_scene(read_input_file(path, "a scene file"), str(path))


def decode_scene(raw: bytes, source: str = "scene") -> Scene:
    """Check and parse the bytes of a SCENE.toml; `source` names it in errors."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("not a text file (not UTF-8)", source) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"malformed TOML: {exc}", source) from None
    return parse_scene(data, source)


def parse_scene(data: dict, source: str = "scene") -> Scene:
    no_unknown(data, _TOP_KEYS, "", source)
    world = table(data, "world", source)
    no_unknown(world, _WORLD_KEYS, "world.", source)
    gravity, floor, tilt = _world(world, source)
    return Scene(gravity=gravity, floor_height=floor, floor_tilt=tilt,
                 boxes=_boxes(world, len(gravity), source),
                 **_ball(table(data, "ball", source), len(gravity), source),
                 camera=read_camera(data, len(gravity), source),
                 cameras=read_cameras(data, len(gravity), source),
                 track=_track(table(data, "track", source), source),
                 estimator=_estimator(table(data, "estimator", source), source))


def _world(world: dict, source: str):
    """(gravity, floor_height, floor_tilt) of `[world]`."""
    gravity = vector(world.get("gravity", list(Scene.gravity)), "world.gravity", source)
    if len(gravity) not in (2, 3):
        raise InputError(f"world.gravity: {len(gravity)} numbers; give 2 (2D) or 3 (3D)", source)
    floor = world.get("floor_height")
    floor = None if floor is None else number(floor, "world.floor_height", source)
    tilt = world.get("floor_tilt")
    if tilt is None:
        return gravity, floor, ()
    tilt = vector(tilt, "world.floor_tilt", source)
    if len(tilt) != len(gravity) - 1:
        raise InputError(f"world.floor_tilt: {len(tilt)} numbers; give {len(gravity) - 1} "
                         f"angle{'s' if len(gravity) == 3 else ''} (radians) in "
                         f"{len(gravity)}D", source)
    if floor is None:
        raise InputError("world.floor_tilt: there is no floor to tilt (set world.floor_height)",
                         source)
    if max(abs(a) for a in tilt) >= math.pi / 2:
        raise InputError("world.floor_tilt: an angle of 90 degrees or more is a wall, not a "
                         "floor", source)
    return gravity, floor, tilt


def _ball(ball: dict, dim: int, source: str) -> dict:
    """`[ball]` as Scene's keyword arguments."""
    no_unknown(ball, _BALL_KEYS, "ball.", source)
    defaults = Scene()
    key_value = lambda key, default: number(ball.get(key, default), f"ball.{key}", source)
    radius = None if "radius" not in ball else key_value("radius", None)
    if radius is not None and radius < 0:
        raise InputError(f"ball.radius: {radius} is negative", source)
    mass = key_value("mass", defaults.mass)
    if mass <= 0:
        raise InputError(f"ball.mass: {mass} must be positive", source)
    values = {"radius": radius, "mass": mass}
    for key, default in (("restitution", defaults.restitution), ("tangential_restitution", 1.0)):
        values[key] = key_value(key, default)
        if not 0.0 <= values[key] <= 1.0:
            raise InputError(f"ball.{key}: {values[key]} is outside [0, 1]", source)
    values["inertia"] = key_value("inertia", defaults.inertia)
    if not 0.0 <= values["inertia"] <= 1.0:
        raise InputError(f"ball.inertia: {values['inertia']} is outside [0, 1] (I / (m r^2): "
                         "0.4 a solid ball, 2/3 a hollow one)", source)
    for key in ("linear_damping", "friction", "drag", "magnus"):
        values[key] = key_value(key, 0.0)
        if values[key] < 0:
            raise InputError(f"ball.{key}: {values[key]} is negative", source)
    spin = ball.get("spin")
    spin_size = 1 if dim == 2 else 3
    if spin is not None:
        spin = vector(spin, "ball.spin", source)
        if len(spin) != spin_size:
            raise InputError(f"ball.spin: {len(spin)} numbers; give {spin_size} (rad/s) in "
                             f"{dim}D", source)
    values["spin"] = tuple(spin or ())
    return values


def _boxes(world: dict, dim: int, source: str) -> tuple[Box, ...]:
    raw_boxes = world.get("box", [])
    if not isinstance(raw_boxes, list):
        raise InputError("world.box: expected [[world.box]] tables", source)
    boxes = []
    for i, raw in enumerate(raw_boxes):
        key = f"world.box[{i}]"
        if not isinstance(raw, dict):
            raise InputError(f"{key}: expected a table", source)
        no_unknown(raw, _BOX_KEYS, key + ".", source)
        for needed in ("center", "half_extents"):
            if needed not in raw:
                raise InputError(f"{key}: missing '{needed}'", source)
        center = vector(raw["center"], key + ".center", source)
        half = vector(raw["half_extents"], key + ".half_extents", source)
        if len(center) != dim or len(half) != dim:
            raise InputError(f"{key}: center and half_extents need {dim} numbers", source)
        if min(half) <= 0:
            raise InputError(f"{key}.half_extents: must be positive", source)
        box_e = raw.get("restitution")
        box_e = None if box_e is None else number(box_e, key + ".restitution", source)
        if box_e is not None and not 0.0 <= box_e <= 1.0:
            raise InputError(f"{key}.restitution: {box_e} is outside [0, 1]", source)
        boxes.append(Box(center, half, box_e))
    return tuple(boxes)


def _track(table: dict, source: str) -> TrackSettings:
    no_unknown(table, _TRACK_KEYS, "track.", source)
    bbox = table.get("first_bbox")
    if bbox is not None:
        if (not isinstance(bbox, list) or len(bbox) != 4
                or not all(is_number(v) and math.isfinite(v) for v in bbox)):
            raise InputError(f"track.first_bbox: expected [x, y, w, h] in pixels, got {bbox!r}",
                             source)
        bbox = tuple(float(v) for v in bbox)
    frame = table.get("bbox_frame", 0)
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise InputError(f"track.bbox_frame: expected a frame index (0 or more), got "
                         f"{frame!r}", source)
    return TrackSettings(bbox, frame, parse_objects(table.get("objects", 1), "track.objects",
                                                    source))


def parse_objects(value, what: str = "--objects", source: str = "scene") -> int | None:
    """How many objects: a positive whole number, or "auto" (None: found from the data)."""
    if isinstance(value, str) and value.strip() == "auto":
        return None
    if isinstance(value, str) and value.strip().isdigit():
        value = int(value.strip())
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{what}: expected a positive whole number or \"auto\", got "
                         f"{value!r}", source)
    return value


_INT_SETTINGS = {"ransac_iterations", "ransac_min_inliers", "seed", "max_iterations"}
_POSITIVE_SETTINGS = {"obs_sigma", "k1", "k2", "process_noise", "kernel_scale", "ransac_threshold",
                      "gate_sigmas", "relative_tolerance", "fd_step", "ransac_iterations",
                      "ransac_min_inliers", "max_iterations"}


def _estimator(table: dict, source: str) -> EstimatorSettings:
    no_unknown(table, settings_keys(), "estimator.", source)
    values = {}
    for key, raw in table.items():
        name = f"estimator.{key}"
        if key == "kernel":
            if raw not in KERNELS:
                raise InputError(f"{name}: '{raw}' is not one of {', '.join(KERNELS)}", source)
            values[key] = raw
        elif key == "dynamics_noise":
            if raw not in DYNAMICS_NOISE:
                raise InputError(f"{name}: '{raw}' is not one of {', '.join(DYNAMICS_NOISE)}", source)
            values[key] = raw
        elif key == "held_model":
            if raw not in HELD_MODELS:
                raise InputError(f"{name}: {raw!r} is not one of {', '.join(HELD_MODELS)}", source)
            values[key] = raw
        elif key == "pose_cost":
            if raw not in POSE_COSTS:
                raise InputError(f"{name}: {raw!r} is not one of {', '.join(POSE_COSTS)}", source)
            values[key] = raw
        elif key == "estimate":
            names(raw, PARAMETERS, "unknown parameter", name, source)
            if len(set(raw)) != len(raw):
                raise InputError(f"{name}: a parameter is named twice", source)
            values[key] = tuple(raw)
        elif key == "prior_sigma":
            if not isinstance(raw, dict):
                raise InputError(f"{name}: expected a table, e.g. {{drag = 0.1}}", source)
            names(list(raw), PARAMETERS, "unknown parameter", name, source)
            for param, sigma in raw.items():
                if number(sigma, f"{name}.{param}", source) <= 0:
                    raise InputError(f"{name}.{param}: {sigma} must be positive", source)
            values[key] = tuple((param, float(sigma)) for param, sigma in raw.items())
        elif key == "detect":
            names(raw, DETECTABLE, "cannot detect", name, source)
            values[key] = tuple(dict.fromkeys(raw))
        elif key in ("detect_impulses", "contact_noise"):
            if not isinstance(raw, bool):
                raise InputError(f"{name}: expected true or false, got {raw!r}", source)
            values[key] = raw
        elif key in _INT_SETTINGS:
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise InputError(f"{name}: expected a whole number, got {raw!r}", source)
            values[key] = raw
        else:
            values[key] = number(raw, name, source)
        if key in _POSITIVE_SETTINGS and values[key] <= 0:
            raise InputError(f"{name}: {values[key]} must be positive", source)
    paper_only = [k for k in ("k1", "k2") if k in values]
    if paper_only and values.get("dynamics_noise", "adaptive") != "paper":
        raise InputError(f"estimator.{paper_only[0]}: the paper's weights go with "
                         "dynamics_noise = \"paper\"", source)
    if "process_noise" in values and values.get("dynamics_noise", "adaptive") != "adaptive":
        raise InputError("estimator.process_noise: goes with dynamics_noise = \"adaptive\"", source)
    return EstimatorSettings(**values)


def rotated(vector, angles) -> np.ndarray:
    """`vector` turned by `angles` (radians): in 2D one angle, anticlockwise in the plane;
    in 3D about the world x axis, then about y. () leaves it as it is."""
    v = np.asarray(vector, dtype=float)
    if not len(angles):
        return v
    if v.size == 2:
        c, s = math.cos(angles[0]), math.sin(angles[0])
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
    a, b = angles
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0.0, math.sin(b)], [0.0, 1.0, 0.0], [-math.sin(b), 0.0, math.cos(b)]])
    return ry @ (rx @ v)


def floor_normal(scene: Scene) -> np.ndarray | None:
    """The floor's unit normal: -gravity's direction turned by world.floor_tilt (None
    without gravity, where the models need no floor direction)."""
    g = np.asarray(scene.gravity, dtype=float)
    norm = float(np.linalg.norm(g))
    if norm == 0.0:
        return None
    return rotated(-g / norm, scene.floor_tilt)

"""Observation and estimate CSV files: reading `OBS.csv` into an `Observations` value,
checked row by row (errors name file, line and column), and writing CSV files atomically
(a temporary file renamed into place, so a failure never leaves half a file).

Orientation (`qw,qx,qy,qz`, 3D only) comes as all four columns or none; an observed row
then needs all four, finite and not all zero. A quaternion is normalised: only its
direction is a rotation, and pose estimators write unit quaternions rounded to a few
digits. q and -q are the same rotation."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgphys.io.atomic import write_text_atomic
from fgphys.errors import InputError, read_input_file
from fgphys.io.scene import Scene

AXES = ("x", "y", "z")
PIXEL_AXES = ("u", "v")
# Beyond these no scene is physical, and squares of them would no longer be finite.
MAX_COORDINATE_M = 1e9
MAX_TIME_S = 1e12
QUAT = ("qw", "qx", "qy", "qz")
OPTIONAL = set(QUAT) | {"score", "frame"}
MIN_QUAT_NORM = 1e-9  # below it a quaternion has no direction to normalise


@dataclass(frozen=True)
class Observations:
    """Rows of one track: world positions (`p_world`) or pixels in calibrated cameras
    (`uv_px`, with the camera of each row). Rows sharing a time are alternative candidates;
    a row with NaN coordinates marks a time with no observation, where an estimate is still
    wanted."""

    t_s: np.ndarray  # (N,) seconds, non-decreasing
    p_world: np.ndarray | None  # (N, dim) metres; NaN rows are unobserved times
    score: np.ndarray  # (N,) weight in (0, 1]
    frame: np.ndarray | None = None  # (N,) ints, when the file has a frame column
    # (N, 4) unit quaternions (w, x, y, z), body to world, when orientation was observed;
    # NaN on the rows of unobserved times
    q_world: np.ndarray | None = None
    uv_px: np.ndarray | None = None  # (N, 2) pixels, where the rows are pixels (p_world None)
    camera: np.ndarray | None = None  # (N,) the index of each pixel row's camera

    @property
    def pixels(self) -> bool:
        return self.p_world is None

    @property
    def z(self) -> np.ndarray:
        """What was measured, in its own units: positions (m) or pixels (px)."""
        return self.uv_px if self.p_world is None else self.p_world

    @property
    def dim(self) -> int:
        """The world's dimension (pixels are seen in a 3D world)."""
        return 3 if self.p_world is None else self.p_world.shape[1]

    @property
    def observed(self) -> np.ndarray:
        return ~np.isnan(self.z[:, 0])

    def times(self) -> tuple[np.ndarray, np.ndarray]:
        """The distinct times, and for each row the index of its time."""
        times, row_time = np.unique(self.t_s, return_inverse=True)
        return times, row_time

    def subset(self, rows) -> "Observations":
        """The rows `rows` (indices or a mask), every column kept."""
        pick = lambda a: None if a is None else a[rows]
        return Observations(self.t_s[rows], pick(self.p_world), self.score[rows], pick(self.frame),
                            pick(self.q_world), pick(self.uv_px), pick(self.camera))


def cheapest_per_time(cost: np.ndarray, row_time: np.ndarray) -> np.ndarray:
    """Indices into `cost` of the cheapest entry of each distinct `row_time` (the first of
    equals), in order of time: how one candidate per time is chosen everywhere."""
    order = np.lexsort((np.arange(len(cost)), cost, row_time))
    first = np.ones(len(order), dtype=bool)
    first[1:] = row_time[order][1:] != row_time[order][:-1]
    return order[first]


def read_observations(path: str | Path, scene: Scene | int, cameras: tuple = ()) -> Observations:
    """Read and check OBS.csv for `scene` (or a world of dimension `scene`): positions, or
    pixels where the scene has pinhole cameras (`cameras`: their names, None for a single
    unnamed one, where a dimension is given)."""
    return decode_observations(read_input_file(path, "a CSV file"), scene, str(path), cameras)


def decode_observations(raw: bytes, scene: Scene | int, source: str = "observations",
                        cameras: tuple = ()) -> Observations:
    """Check and parse the bytes of an OBS.csv; `source` names it in errors."""
    dim = scene.dim if isinstance(scene, Scene) else scene
    if isinstance(scene, Scene):
        cameras = tuple(c.name for c in scene.pinhole_cameras)
    if b"\x00" in raw:
        raise InputError("not a text CSV file (binary data)", source)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not a text CSV file (not UTF-8)", source) from None
    return parse_observations(text, dim, source, cameras)


def parse_observations(text: str, dim: int, source: str = "observations",
                       cameras: tuple = ()) -> Observations:
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise InputError("empty file: expected a header line", source) from None
    except csv.Error as exc:
        raise InputError(f"malformed CSV: {exc}", source, 1) from None
    col = header_columns([h.strip() for h in header], dim, source, bool(cameras))
    axes = PIXEL_AXES if cameras else AXES[:dim]
    has_quat = QUAT[0] in col
    t_rows, p_rows, s_rows, f_rows, q_rows, c_rows = [], [], [], [], [], []
    last_t = -math.inf
    line = 1
    try:
        for fields in reader:
            line += 1
            if not fields or all(not f.strip() for f in fields):
                continue  # blank line
            t = last_t = row_time(fields, col, last_t, source, line)
            p = row_coordinates(fields, col, axes, source, line)
            if cameras:
                c_rows.append(_camera(fields, col, cameras, not math.isnan(p[0]), source, line))
            if has_quat:
                q_rows.append(_quaternion([fields[col[q]].strip() for q in QUAT],
                                          not math.isnan(p[0]), source, line))
            s_rows.append(row_score(fields, col, source, line))
            if "frame" in col:
                f_rows.append(_integer(fields[col["frame"]], source, line))
            t_rows.append(t)
            p_rows.append(p)
    except csv.Error as exc:
        raise InputError(f"malformed CSV: {exc}", source, line) from None
    if not t_rows:
        raise InputError("no data rows after the header", source)
    z = np.array(p_rows, dtype=float).reshape(len(p_rows), len(axes))
    if np.all(np.isnan(z[:, 0])):
        raise InputError("no row has coordinates: nothing was observed", source)
    frame = np.array(f_rows, dtype=np.int64) if "frame" in col else None
    if cameras:
        return Observations(np.array(t_rows), None, np.array(s_rows), frame, None, z,
                            np.array(c_rows, dtype=np.int64))
    q_world = np.array(q_rows, dtype=float).reshape(-1, 4) if has_quat else None
    return Observations(np.array(t_rows), z, np.array(s_rows), frame, q_world)


def header_columns(header: list[str], dim: int, source: str, pixels: bool = False) -> dict[str, int]:
    """The header checked: each column's index by name."""
    if pixels:
        return _pixel_columns(header, source)
    needed = ("t",) + AXES[:dim]
    known = set(needed) | OPTIONAL
    if any(name in header for name in PIXEL_AXES) and not any(a in header for a in AXES):
        raise InputError("columns u,v are pixels: the scene needs a pinhole [camera] (or "
                         "[[cameras]]) to see them through", source, 1)
    for name in header:
        if name not in known:
            if name == "z" and dim == 2:
                raise InputError("column 'z' in a 2D scene (gravity has 2 numbers)", source, 1)
            raise InputError(f"unknown column '{name}' (known: {', '.join(sorted(known))})", source, 1)
    if len(set(header)) != len(header):
        raise InputError("a column name appears twice in the header", source, 1)
    missing = [n for n in needed if n not in header]
    if missing:
        raise InputError(f"missing column{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(repr(m) for m in missing)} for a {dim}D scene", source, 1)
    has_quat = any(q in header for q in QUAT)
    if has_quat and not all(q in header for q in QUAT):
        absent = [q for q in QUAT if q not in header]
        raise InputError(f"orientation needs all of qw,qx,qy,qz; missing {', '.join(absent)}",
                         source, 1)
    if has_quat and dim != 3:
        raise InputError("orientation columns qw,qx,qy,qz need a 3D scene", source, 1)
    return {name: i for i, name in enumerate(header)}


def _pixel_columns(header: list[str], source: str) -> dict[str, int]:
    known = {"t", *PIXEL_AXES, "score", "frame", "camera"}
    # the columns missing first: positions given to a scene with a pinhole camera are the
    # likelier mistake than a stray column
    missing = [n for n in ("t", *PIXEL_AXES) if n not in header]
    if missing:
        raise InputError(f"missing column{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(repr(m) for m in missing)}: the scene's camera is a "
                         "pinhole camera, so rows are pixels t,u,v", source, 1)
    for name in header:
        if name not in known:
            raise InputError(f"unknown column '{name}' for pixel observations (known: "
                             f"{', '.join(sorted(known))})", source, 1)
    if len(set(header)) != len(header):
        raise InputError("a column name appears twice in the header", source, 1)
    return {name: i for i, name in enumerate(header)}


def _camera(fields, col, cameras: tuple, observed: bool, source: str, line: int) -> int:
    """The index of the row's camera: the `camera` column names one of `cameras` (which a
    single camera may leave out)."""
    name = fields[col["camera"]].strip() if "camera" in col else ""
    if not name:
        if len(cameras) == 1 or not observed:
            return 0
        raise InputError(f"column 'camera' is empty: name one of {', '.join(cameras)}",
                         source, line)
    if name not in cameras:
        known = ", ".join(c for c in cameras if c is not None) or "(an unnamed [camera])"
        raise InputError(f"column 'camera': {name!r} is not one of the scene's cameras "
                         f"({known})", source, line)
    return cameras.index(name)


def row_time(fields, col, last_t: float, source: str, line: int) -> float:
    """A data row's time, the row checked for its field count and its time for not going
    back before `last_t`."""
    if len(fields) != len(col):
        raise InputError(f"{len(fields)} fields, the header has {len(col)}", source, line)
    t = finite_field(fields[col["t"]], "t", source, line, MAX_TIME_S)
    if t < last_t:
        raise InputError(f"column 't': {t!r} is before the previous time {last_t!r} "
                         "(time must not go backwards)", source, line)
    return t


def row_coordinates(fields, col, axes, source: str, line: int) -> list[float]:
    """A row's coordinates: all empty (NaN: a time with no observation) or all numbers."""
    coords = [fields[col[a]].strip() for a in axes]
    if all(not c for c in coords):
        return [math.nan] * len(axes)
    if any(not c for c in coords):
        empty = [a for a, c in zip(axes, coords) if not c]
        raise InputError(f"column '{empty[0]}' is empty but other coordinates are not",
                         source, line)
    return [finite_field(c, a, source, line, MAX_COORDINATE_M) for a, c in zip(axes, coords)]


def row_score(fields, col, source: str, line: int) -> float:
    if "score" not in col or not fields[col["score"]].strip():
        return 1.0
    score = finite_field(fields[col["score"]], "score", source, line)
    if not 0.0 < score <= 1.0:
        raise InputError(f"column 'score': {score!r} is outside (0, 1]", source, line)
    return score


def _quaternion(texts: list[str], observed: bool, source: str, line: int) -> list[float]:
    """A row's orientation: NaN where the row observes nothing, else normalised."""
    empty = [q for q, text in zip(QUAT, texts) if not text]
    if not observed:
        if len(empty) != len(QUAT):
            raise InputError("orientation given but the position is empty", source, line)
        return [math.nan] * 4
    if empty:
        raise InputError(f"column '{empty[0]}' is empty: an observed pose needs all of "
                         "qw,qx,qy,qz", source, line)
    q = [finite_field(text, name, source, line) for name, text in zip(QUAT, texts)]
    norm = math.hypot(*q)  # no overflow for huge components
    if norm < MIN_QUAT_NORM:
        raise InputError("quaternion qw,qx,qy,qz has zero norm: no rotation", source, line)
    return [c / norm for c in q]


def finite_field(text: str, name: str, source: str, line: int, limit: float = math.inf) -> float:
    text = text.strip()
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"column '{name}': {text!r} is not a number", source, line) from None
    if not math.isfinite(value):
        raise InputError(f"column '{name}': {text!r} is not a finite number", source, line)
    if abs(value) > limit:
        raise InputError(f"column '{name}': {text!r} is beyond +-{limit:g}, outside any scene",
                         source, line)
    return value


def _integer(text: str, source: str, line: int) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise InputError(f"column 'frame': {text.strip()!r} is not a whole number", source, line) from None


def format_number(value: float) -> str:
    """Shortest text that reads back to the same float: output is bit-for-bit reproducible."""
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else repr(float(value))


def csv_text(header: list[str], rows: list[list[str]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue()


def write_csv_atomic(path: str | Path, header: list[str], rows: list[list[str]]) -> None:
    """Write a CSV to a temporary file beside `path`, then rename it into place."""
    write_text_atomic(path, csv_text(header, rows))


def write_observations(path: str | Path, obs: Observations) -> None:
    """OBS.csv for `obs`: orientation if observed, `score` only where some row is not
    weight 1, `frame` if known."""
    header = ["t", *AXES[:obs.dim]]
    columns = [obs.t_s, *obs.p_world.T]
    if obs.q_world is not None:
        header.extend(QUAT)
        columns.extend(obs.q_world.T)
    if np.any(obs.score != 1.0):
        header.append("score")
        columns.append(obs.score)
    rows = [[format_number(v) for v in values] for values in zip(*columns)]
    if obs.frame is not None:
        header.append("frame")
        rows = [row + [str(int(f))] for row, f in zip(rows, obs.frame)]
    write_csv_atomic(path, header, rows)

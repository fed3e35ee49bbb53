"""The scene's cameras: `[camera]` (planar, for 2D video, or a calibrated pinhole camera)
and `[[cameras]]` (several pinhole cameras, each named), read into frozen CameraSettings and
checked here."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from fgphys.errors import InputError
from fgphys.io.toml_values import is_number, no_unknown, pair, positive, table, vector


@dataclass(frozen=True)
class CameraSettings:
    """`[camera]` (or one of `[[cameras]]`), checked. A planar camera maps the world's x-y
    plane to pixels (`px_per_m`, `origin_px`; `px_per_m` found from the ball's size or
    gravity where missing); a pinhole camera is a calibrated perspective camera in OpenCV's
    conventions (world-to-camera `rvec`, `tvec`; focal lengths and principal point in
    pixels; OpenCV's distortion coefficients)."""

    kind: str = "planar"
    px_per_m: float | None = None
    origin_px: tuple[float, float] | None = None  # (u, v) pixel of the world origin
    fps: float | None = None
    name: str | None = None  # required with several cameras: the `camera` column's values
    image_size: tuple[int, int] | None = None  # pinhole: (width, height) px
    fx_px: float | None = None
    fy_px: float | None = None
    principal_px: tuple[float, float] | None = None  # the image centre where not given
    rvec: tuple[float, float, float] | None = None
    tvec: tuple[float, float, float] | None = None
    distortion: tuple[float, ...] = ()  # OpenCV's k1, k2, p1, p2[, k3]
    # a rolling shutter's time from its top row to its bottom one, s (0: a global shutter);
    # `track` estimates it where readout_estimated (fgphys.video.rolling_shutter)
    readout_s: float = 0.0
    readout_estimated: bool = False

    @property
    def pinhole(self) -> bool:
        return self.kind == "pinhole"

    @property
    def rolling_shutter(self) -> bool:
        """Whether its rows are read one after another: a readout given, or to estimate."""
        return bool(self.readout_s or self.readout_estimated)


_CAMERA_KEYS = {"planar": {"kind", "px_per_m", "origin_px", "fps", "name", "readout_s"},
                "pinhole": {"kind", "image_size", "f_px", "fx_px", "fy_px", "principal_px",
                            "rvec", "tvec", "distortion", "fps", "name", "readout_s"}}
_CAMERA_KINDS = tuple(_CAMERA_KEYS)


def read_camera(data: dict, dim: int, source: str) -> CameraSettings | None:
    if "camera" not in data:
        return None
    camera = _camera_table(table(data, "camera", source), dim, "camera", source)
    if camera.pinhole and "cameras" in data:
        raise InputError("camera: give one pinhole [camera] or several [[cameras]], not both",
                         source)
    return camera


def read_cameras(data: dict, dim: int, source: str) -> tuple[CameraSettings, ...]:
    raw = data.get("cameras", [])
    if not isinstance(raw, list) or not all(isinstance(c, dict) for c in raw):
        raise InputError("cameras: expected [[cameras]] tables", source)
    cameras = tuple(_camera_table(table, dim, f"cameras[{i}]", source)
                    for i, table in enumerate(raw))
    for i, camera in enumerate(cameras):
        if not camera.pinhole:
            raise InputError(f"cameras[{i}].kind: [[cameras]] are pinhole cameras", source)
        if camera.name is None:
            raise InputError(f"cameras[{i}]: missing 'name' (the camera column's value)", source)
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise InputError("cameras: two cameras share a name", source)
    return cameras


def _camera_table(table: dict, dim: int, key: str, source: str) -> CameraSettings:
    kind = table.get("kind", "planar")
    if kind not in _CAMERA_KINDS:
        raise InputError(f"{key}.kind: {kind!r} is not supported (one of: "
                         f"{', '.join(_CAMERA_KINDS)})", source)
    no_unknown(table, _CAMERA_KEYS[kind], f"{key}.", source)
    name = table.get("name")
    if name is not None and (not isinstance(name, str) or not name.strip()):
        raise InputError(f"{key}.name: expected a name, got {name!r}", source)
    fps = positive(table, "fps", key, source)
    if kind == "planar":
        origin = table.get("origin_px")
        origin = None if origin is None else pair(origin, f"{key}.origin_px", source)
        camera = CameraSettings(kind, positive(table, "px_per_m", key, source), origin, fps,
                                name)
    else:
        camera = _pinhole(table, dim, key, name, fps, source)
    return replace(camera, **_readout(table, key, source))


def _readout(table: dict, key: str, source: str) -> dict:
    """`readout_s`: a number of seconds (0 or more), or "estimate"."""
    value = table.get("readout_s", 0.0)
    if value == "estimate":
        return {"readout_s": 0.0, "readout_estimated": True}
    if not is_number(value) or not math.isfinite(value) or value < 0:
        raise InputError(f"{key}.readout_s: expected the rolling shutter's readout time in "
                         f"seconds (0 or more) or \"estimate\", got {value!r}", source)
    return {"readout_s": float(value)}


def _pinhole(table: dict, dim: int, key: str, name, fps, source: str) -> CameraSettings:
    if dim != 3:
        raise InputError(f"{key}.kind: a pinhole camera sees a 3D world; world.gravity needs "
                         "3 numbers", source)
    for needed in ("image_size", "rvec", "tvec"):
        if needed not in table:
            raise InputError(f"{key}: missing '{needed}'", source)
    size = table["image_size"]
    if (not isinstance(size, list) or len(size) != 2
            or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in size)):
        raise InputError(f"{key}.image_size: expected [width, height] in whole pixels, got "
                         f"{size!r}", source)
    if "f_px" in table and ("fx_px" in table or "fy_px" in table):
        raise InputError(f"{key}: give f_px or fx_px and fy_px, not both", source)
    if "f_px" in table:
        fx = fy = positive(table, "f_px", key, source)
    elif "fx_px" in table and "fy_px" in table:
        fx, fy = positive(table, "fx_px", key, source), positive(table, "fy_px", key, source)
    else:
        raise InputError(f"{key}: missing 'f_px' (or 'fx_px' and 'fy_px'), the focal length "
                         "in pixels", source)
    principal = table.get("principal_px")
    principal = ((size[0] / 2.0, size[1] / 2.0) if principal is None
                 else pair(principal, f"{key}.principal_px", source))
    rvec = vector(table["rvec"], f"{key}.rvec", source)
    tvec = vector(table["tvec"], f"{key}.tvec", source)
    for field_name, values in (("rvec", rvec), ("tvec", tvec)):
        if len(values) != 3:
            raise InputError(f"{key}.{field_name}: {len(values)} numbers; give 3 (OpenCV's "
                             "world-to-camera " + ("Rodrigues rotation)" if field_name == "rvec"
                                                   else "translation, m)"), source)
    distortion = vector(table.get("distortion", []), f"{key}.distortion", source)
    if len(distortion) not in (0, 4, 5):
        raise InputError(f"{key}.distortion: {len(distortion)} numbers; give none, or OpenCV's "
                         "k1, k2, p1, p2[, k3]", source)
    return CameraSettings("pinhole", fps=fps, name=name, image_size=(size[0], size[1]),
                          fx_px=fx, fy_px=fy, principal_px=principal, rvec=rvec, tvec=tvec,
                          distortion=distortion)

"""The estimate CSV (`EST.csv`): one row per distinct input time, `t`, position, velocity,
orientation `qw,qx,qy,qz` and spin `wx,wy,wz` (world frame, rad/s) when orientation was
observed, and `inlier` (1 used, 0 rejected, empty where nothing was observed), written
atomically: whole from a batch result, or row by row (EstimateRowWriter) from a stream; from
live input, each row flushed as it is made (LiveRowWriter). The positions' marginal standard
deviations `sd_x,sd_y[,sd_z]` follow them on every row (empty where there are none: model
`none`, or GTSAM could not invert the system)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TextIO

import numpy as np

from fgphys.io.atomic import commit, discard, temporary_beside, write_text_atomic
from fgphys.io.observations import AXES, QUAT, csv_text, format_number

SPIN = ("wx", "wy", "wz")


def estimate_header(dim: int, orientation: bool = False, spin: bool = False) -> list[str]:
    """The columns: the positions' standard deviations `sd_x,sd_y[,sd_z]` after them,
    `qw,qx,qy,qz` where orientation was observed, the spin `wx,wy,wz` with it or where the
    model tracks the spin (a bounce with friction)."""
    pose = [*QUAT, *SPIN] if orientation else [*SPIN] if spin else []
    return ["t", *AXES[:dim], *(f"sd_{a}" for a in AXES[:dim]), *("v" + a for a in AXES[:dim]),
            *pose, "inlier"]


def estimate_row(t_s, p_world, sd_world, v_world, inlier: bool | None, q_world=None,
                 w_world=None) -> list[str]:
    pose = [format_number(c) for c in (*(() if q_world is None else q_world),
                                        *(() if w_world is None else w_world))]
    return [format_number(t_s), *(format_number(x) for x in p_world),
            *(format_number(s) for s in sd_world), *(format_number(v) for v in v_world), *pose,
            "" if inlier is None else str(int(inlier))]


def estimate_rows(result) -> tuple[list[str], list[list[str]]]:
    flags = [None if math.isnan(f) else bool(f) for f in result.inlier]
    q_world, w_world = result.q_world, result.w_world
    rows = [estimate_row(t, p, sd, v, f, None if q_world is None else q_world[k],
                         None if w_world is None else w_world[k])
            for k, (t, p, sd, v, f) in enumerate(zip(result.t_s, result.p_world, result.sd_world,
                                                      result.v_world, flags))]
    header = estimate_header(result.p_world.shape[1], q_world is not None, w_world is not None)
    if result.uv_px:  # from pixels: the estimate seen by each camera, after the flags
        header += pixel_columns([name for name, _ in result.uv_px])
        pixels = np.hstack([uv for _, uv in result.uv_px])
        rows = [row + [format_number(c) for c in uv] for row, uv in zip(rows, pixels)]
    return header, rows


def write_objects_estimate(path: str | Path, result) -> None:
    """Several objects' EST.csv (fgphys.estimate.objects): the columns of one object's with
    the object's `id` after `t`, one row per time per object alive then, by time and id."""
    rows = []
    for obj in result.objects:
        header, own = estimate_rows(obj.estimate)
        rows += [(float(obj.estimate.t_s[k]), obj.id, [row[0], str(obj.id), *row[1:]])
                 for k, row in enumerate(own)]
    rows.sort(key=lambda r: (r[0], r[1]))
    write_text_atomic(path, csv_text([header[0], "id", *header[1:]], [r[2] for r in rows]))


def pixel_columns(names) -> list[str]:
    """`u,v` for one camera; `u_NAME,v_NAME` for each of several."""
    if len(names) == 1:
        return ["u", "v"]
    return [f"{axis}_{name}" for name in names for axis in ("u", "v")]


def estimate_csv(result) -> str:
    """The whole EST.csv of a batch result, as text."""
    return csv_text(*estimate_rows(result))


def write_estimate(path: str | Path, result) -> None:
    write_text_atomic(path, estimate_csv(result))


def write_track_estimate(path: str | Path, frame: np.ndarray, uv_px: np.ndarray,
                         sd_uv_px: np.ndarray, result) -> None:
    """`track`'s EST.csv: `frame,t,u,v,sd_u,sd_v` (the estimate in pixels), then the world
    columns."""
    header, rows = estimate_rows(result)
    pixels = [[str(int(k)), *(format_number(c) for c in (*uv, *sd))]
              for k, uv, sd in zip(frame, uv_px, sd_uv_px)]
    write_text_atomic(path, csv_text(["frame", header[0], "u", "v", "sd_u", "sd_v", *header[1:]],
                                     [[p[0], row[0], *p[1:], *row[1:]]
                                      for p, row in zip(pixels, rows)]))


class _StreamRows:
    """The stream's rows into an open text handle: the header, then a row per write."""

    def _start(self, handle: TextIO, dim: int) -> None:
        self._handle = handle
        self._writer = csv.writer(handle, lineterminator="\n")
        self._writer.writerow(estimate_header(dim))

    def write(self, t_s, p_world, sd_world, v_world, inlier: bool | None) -> None:
        self._writer.writerow(estimate_row(t_s, p_world, sd_world, v_world, inlier))


class EstimateRowWriter(_StreamRows):
    """`stream`'s EST.csv written a row at a time into a temporary file beside `path`,
    renamed into place by `commit()` (so memory stays constant, and a failed run leaves no
    file): a context manager that discards the file unless committed."""

    def __init__(self, path: str | Path, dim: int):
        self.path = path
        self._tmp = temporary_beside(path)
        self._start(open(self._tmp, "w", newline=""), dim)

    def commit(self) -> None:
        self._handle.close()
        commit(self._tmp, self.path)

    def __enter__(self) -> "EstimateRowWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if not self._handle.closed:
            self._handle.close()
        discard(self._tmp)  # nothing left once committed
        return False


class LiveRowWriter(_StreamRows):
    """`stream`'s EST.csv for live input: each row written and flushed as it is made, to an
    open text stream (standard output) or a file opened in place; what was written stays,
    also when a later input row is bad (a live consumer has read it already)."""

    def __init__(self, target: str | Path | TextIO, dim: int):
        self._owned = not hasattr(target, "write")
        self._start(open(target, "w", newline="") if self._owned else target, dim)
        self._handle.flush()

    def write(self, t_s, p_world, sd_world, v_world, inlier: bool | None) -> None:
        super().write(t_s, p_world, sd_world, v_world, inlier)
        self._handle.flush()

    def commit(self) -> None:
        self._handle.flush()

    def __enter__(self) -> "LiveRowWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._owned:
            self._handle.close()
        return False

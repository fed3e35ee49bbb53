"""The estimate CSV (`EST.csv`): one row per distinct input time, `t`, position, velocity
and `inlier` (1 used, 0 rejected, empty where nothing was observed), written atomically."""

from __future__ import annotations

import math
from pathlib import Path

from fgphys.observations import AXES, format_number, write_csv_atomic


def estimate_rows(result) -> tuple[list[str], list[list[str]]]:
    dim = result.p_world.shape[1]
    header = ["t", *AXES[:dim], *("v" + a for a in AXES[:dim]), "inlier"]
    rows = []
    for k, t in enumerate(result.t_s):
        flag = result.inlier[k]
        rows.append([format_number(t), *(format_number(x) for x in result.p_world[k]),
                     *(format_number(v) for v in result.v_world[k]),
                     "" if math.isnan(flag) else str(int(flag))])
    return header, rows


def write_estimate(path: str | Path, result) -> None:
    header, rows = estimate_rows(result)
    write_csv_atomic(path, header, rows)

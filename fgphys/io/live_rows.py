"""Observations read as they arrive (`fgphys stream -`): the observations CSV's header and
then one row at a time from a text stream (a detector's pipe), each checked as
`read_observations` checks a file's rows and yielded at once, so that its estimate can be
written before the next row is read. A time takes one row here: a row is estimated when it
arrives, and a later row at the same time could not join it."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from typing import TextIO

import numpy as np

from fgphys.errors import InputError
from fgphys.io.observations import (AXES, QUAT, header_columns, row_coordinates, row_score,
                                    row_time)


def live_rows(stream: TextIO, dim: int,
              source: str = "<stdin>") -> Iterator[tuple[float, np.ndarray, np.ndarray]]:
    """(t_s, candidates (0 or 1, dim), scores) per data row of `stream`, as each line is
    read; InputError (with the line number) at the first bad one."""
    header_line = stream.readline()
    if not header_line.strip():
        raise InputError("empty input: expected a header line", source)
    header = [h.strip() for h in _fields(header_line, source, 1)]
    col = header_columns(header, dim, source)
    if QUAT[0] in col:
        raise InputError("orientation columns qw,qx,qy,qz: the fixed-lag smoother estimates "
                         "positions only; use `fgphys smooth` for poses", source, 1)
    axes = AXES[:dim]
    last_t = -math.inf
    line = 1
    while True:
        text = stream.readline()
        if not text:
            return
        line += 1
        fields = _fields(text, source, line)
        if not fields or all(not f.strip() for f in fields):
            continue  # blank line
        t = row_time(fields, col, last_t, source, line)
        if t == last_t:
            raise InputError(f"column 't': {t!r} repeats the previous time: live input takes "
                             "one row per time (each is estimated as it arrives); give "
                             "several candidates at a time in a file", source, line)
        last_t = t
        p = row_coordinates(fields, col, axes, source, line)
        score = row_score(fields, col, source, line)
        if math.isnan(p[0]):
            yield t, np.empty((0, dim)), np.empty(0)
        else:
            yield t, np.array([p]), np.array([score])


def _fields(text: str, source: str, line: int) -> list[str]:
    try:
        return next(csv.reader([text]), [])
    except csv.Error as exc:
        raise InputError(f"malformed CSV: {exc}", source, line) from None

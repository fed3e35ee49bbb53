"""Jacobian helpers shared by the dynamics models and factors: the central-difference step
where a model has no analytic form, and the shape check that keeps a wrong Jacobian from
reaching GTSAM (a wrong row count crashes the process; wrong columns silently break LM)."""

from __future__ import annotations

import numpy as np

DEFAULT_STEP = 1e-6


class FactorError(RuntimeError):
    """A factor met something it cannot hand to GTSAM: a non-finite value or a bad shape."""


def checked(matrix: np.ndarray, rows: int, cols: int | None, what: str) -> np.ndarray:
    """`matrix` as a float array of shape (rows, cols) (a vector of `rows` if cols is None)
    with finite entries, or FactorError."""
    matrix = np.asarray(matrix, dtype=float)
    shape = (rows,) if cols is None else (rows, cols)
    if matrix.shape != shape:
        raise FactorError(f"{what}: shape {matrix.shape}, expected {shape}")
    if not np.isfinite(matrix).all():  # the method, not np.all: this runs at every evaluation
        raise FactorError(f"{what}: non-finite values")
    return matrix

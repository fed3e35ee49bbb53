"""Seeded synthetic cases shared by the estimator tests."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from fgphys.synthetic import observe, paper_3d_scene, paper_3d_start, simulate

# The paper's 3D scene as a SCENE.toml
SCENE = """[world]
gravity = [0.0, 0.0, -9.81]
floor_height = 0.0

[ball]
radius = 0.5
restitution = 1.0
"""


def paper_case(seed: int, sigma=0.1, outlier_rate=0.1, steps=30, dt=0.1, restitution=1.0, **kw):
    rng = np.random.default_rng(seed)
    scene = paper_3d_scene(restitution)
    p0, v0 = paper_3d_start(rng)
    truth = simulate(scene, p0, v0, np.arange(steps) * dt)
    obs, outlier = observe(truth, rng, sigma, outlier_rate, **kw)
    return scene, truth, obs, outlier, np.r_[p0, v0]


REAL_DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"


def real_recording(name: str) -> Path:
    """A file of shared/data/real: a failure in CI if it is missing, a skip elsewhere."""
    path = REAL_DATA / name
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"the real recordings are missing: {path}")
        pytest.skip("shared/data/real is not beside this checkout")
    return path

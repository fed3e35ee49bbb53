"""Seeded synthetic cases shared by the estimator tests."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fgphys.study.synthetic import observe, paper_3d_scene, paper_3d_start, simulate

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


def run(*args, cwd=None) -> subprocess.CompletedProcess:
    """`python -m fgphys ARGS` as a user runs it, from this checkout."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    return subprocess.run([sys.executable, "-m", "fgphys", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def real_recording(name: str) -> Path:
    """A file of shared/data/real: a failure in CI if it is missing, a skip elsewhere."""
    path = REAL_DATA / name
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"the real recordings are missing: {path}")
        pytest.skip("shared/data/real is not beside this checkout")
    return path


def pose_case(seed: int, turns_per_s: float, fps=30.0, seconds=2.5, sigma=0.05, sigma_r=0.1,
              outlier_rate=0.12, orientation_outlier_rate=0.0, jitter=0.0, floor=True):
    """The paper's ball thrown with a random spin axis at `turns_per_s`, seen as poses:
    Gaussian position and rotation noise, outliers random in position and orientation, and
    optionally outliers in orientation alone. Returns (scene, truth, q_true, w_true, obs,
    outlier) with `outlier` true for a pose wrong in either part."""
    from dataclasses import replace

    from fgphys.study.synthetic import jittered_times, observe_poses, spin_trajectory

    rng = np.random.default_rng(seed)
    scene = paper_3d_scene()
    if not floor:
        scene = replace(scene, floor_height=None)
    p0, v0 = paper_3d_start(rng)
    n = int(round(seconds * fps))
    t = np.arange(n) / fps if not jitter else np.sort(jittered_times(n, 1.0 / fps, jitter, rng))
    truth = simulate(scene, p0, v0, t)
    obs, outlier = observe(truth, rng, sigma, outlier_rate)
    axis = rng.normal(size=3)
    w_true = axis / np.linalg.norm(axis) * turns_per_s * 2.0 * np.pi
    q_true = spin_trajectory(t, rng.normal(size=4), w_true)
    obs, outlier = observe_poses(obs, outlier, q_true, rng, sigma_r, orientation_outlier_rate)
    return scene, truth, q_true, w_true, obs, outlier


# Pinhole cameras for pixel cases, TT3D's views of a table: from the side (4.5 m away,
# f = 1283 px), obliquely, and from behind (25 m away with a long lens, f = 5610 px:
# depth, along the table, is weakly seen).
SIDE_CAMERA = dict(image_size=(1280, 720), f_px=1283.447, rvec=(1.3574336, -1.3784685, 1.1363020),
                   tvec=(-0.0296657, 0.3765063, 4.4970121))
OBLIQUE_CAMERA = dict(image_size=(1280, 720), f_px=1093.892, rvec=(0.9568342, -1.7774465, 1.5190552),
                      tvec=(0.0883119, 0.0523384, 4.1321740))
BACK_CAMERA = dict(image_size=(1280, 720), f_px=5609.812, rvec=(1.7584853, 0.0022200, 0.0021328),
                   tvec=(-0.0049903, -0.1901881, 25.1776514))


def camera_settings(name=None, **camera):
    from fgphys.io.scene import CameraSettings

    w, h = camera["image_size"]
    return CameraSettings("pinhole", name=name, image_size=(w, h), fx_px=camera["f_px"],
                          fy_px=camera["f_px"], principal_px=(w / 2.0, h / 2.0),
                          rvec=camera["rvec"], tvec=camera["tvec"])


def pixel_case(seed: int, cameras=(SIDE_CAMERA,), floor=True, n=30, fps=30.0, sigma_px=2.0,
               outlier_rate=0.1, offsets_s=None):
    """A ball flying over a table (z = 0) towards and across a camera's view, bouncing once
    where there is a floor, seen as pixels with Gaussian noise and uniform outliers: by one
    camera, or by several with their own clocks (`offsets_s`: each camera's first frame
    after the first's). Returns (scene, truth, obs, outlier, anchor state, cameras)."""
    from dataclasses import replace

    from fgphys.estimate.measurement import pinhole_camera
    from fgphys.io.scene import Scene
    from fgphys.study.synthetic import observe_pixels, simulate

    rng = np.random.default_rng(seed)
    named = len(cameras) > 1
    settings = tuple(camera_settings(f"cam{i}" if named else None, **c) for i, c in enumerate(cameras))
    scene = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0 if floor else None, radius=0.02,
                  mass=0.0027, restitution=0.9)
    scene = replace(scene, cameras=settings) if named else replace(scene, camera=settings[0])
    p0 = np.array([rng.uniform(-0.2, 0.2), rng.uniform(1.2, 1.5), rng.uniform(0.25, 0.4)])
    v0 = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-5.5, -4.0), rng.uniform(0.5, 2.0)])
    offsets = np.zeros(len(cameras)) if offsets_s is None else np.asarray(offsets_s, float)
    t = np.concatenate([offset + np.arange(n) / fps for offset in offsets])
    which = np.repeat(np.arange(len(cameras)), n)
    order = np.argsort(t, kind="stable")
    t, which = t[order], which[order]
    truth = simulate(scene, p0, v0, t)
    pinholes = tuple(pinhole_camera(s) for s in settings)
    obs, outlier = observe_pixels(truth, pinholes, rng, sigma_px, outlier_rate, which)
    return scene, truth, obs, outlier, np.r_[p0, v0], pinholes


def load_script(path: Path, monkeypatch):
    """A script of scripts/ as a module (registered while the test runs: its dataclasses
    need it)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)
    spec.loader.exec_module(module)
    return module


@functools.cache
def stonesoup_peer():
    """scripts/stonesoup_peer.py as a module, loaded once (the study's peer is a script:
    Stone Soup is no dependency of the package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "scripts" / "stonesoup_peer.py"
    spec = importlib.util.spec_from_file_location("script_stonesoup_peer", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses need it registered
    spec.loader.exec_module(module)
    return module

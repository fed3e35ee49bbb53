"""Named evaluation cases shared by the accuracy tests and `scripts/evaluate_core.py`:
synthetic throws in the paper's 3D setting with one difficulty each (bounces, 25% outliers,
heavy-tailed noise, a gap over a bounce, inelastic bounces, unmodelled air drag, jittered
timestamps), and the real basketball flight of `shared/data/real` with frames held out."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgphys.observations import Observations
from fgphys.scene import Scene
from fgphys.synthetic import Trajectory, jittered_times, observe, paper_3d_scene, paper_3d_start, simulate

SYNTHETIC_CASES = ("bounces", "outliers-25", "heavy-tails", "gap-over-bounce", "inelastic",
                   "drag", "jittered")
SIGMA_M = 0.10
# Frames 0 and 77 of the basketball track repeat a neighbour's y (the second difference jumps
# by about 19 px): tracker errors, kept in the input as outliers but never used as truth.
TRACKER_ERRORS = (0, 77)
BASKETBALL_M_PER_PX = 0.12 / 23.37  # the source's scale
BASKETBALL_FPS = 60.0


@dataclass(frozen=True)
class Case:
    scene: Scene  # what the estimator is told
    truth: Trajectory
    obs: Observations
    outlier: np.ndarray  # rows that are outliers
    anchor: np.ndarray  # true state at the first time
    exact: bool  # whether bounce-global's model is the truth (the Cramer-Rao bound applies)


def synthetic_case(name: str, rng: np.random.Generator) -> Case:
    if name not in SYNTHETIC_CASES:
        raise ValueError(f"unknown case {name!r}")
    rate, dof, drag, e = 0.10, None, 0.0, 1.0
    t_s = np.arange(30) * 0.1
    if name == "outliers-25":
        rate = 0.25
    elif name == "heavy-tails":
        dof = 3.0
    elif name == "inelastic":
        e = 0.7
    elif name == "drag":
        drag = 0.05
    elif name == "jittered":
        t_s = np.sort(jittered_times(30, 0.1, 0.3, rng))
    scene = paper_3d_scene(restitution=e)
    p0, v0 = paper_3d_start(rng)
    truth = simulate(scene, p0, v0, t_s, drag=drag)
    gaps = ()
    if name == "gap-over-bounce":
        low = 3 + int(np.argmin(truth.p_world[3:-3, 2]))
        gaps = ((t_s[low - 3], t_s[low + 3]),)
    obs, outlier = observe(truth, rng, SIGMA_M, rate, gaps=gaps, heavy_tail_dof=dof)
    return Case(scene, truth, obs, outlier, np.r_[p0, v0], drag == 0.0 and dof is None)


def basketball(path: str | Path, holdout: slice):
    """(scene, t_s, measured p_world, observations with `holdout` frames hidden, mask of the
    held-out frames that have a trustworthy measurement) for the real basketball throw, in
    metres with y up (its second differences give g at the source's scale)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    p = np.column_stack([data["x"], data["y"]]) * BASKETBALL_M_PER_PX
    t = np.arange(len(p)) / BASKETBALL_FPS
    z = p.copy()
    z[holdout] = np.nan
    held = np.zeros(len(t), dtype=bool)
    held[holdout] = True
    held[list(TRACKER_ERRORS)] = False
    scene = Scene(gravity=(0.0, -9.81), floor_height=float(p[:, 1].min() - 2.0), radius=0.12)
    return scene, t, p, Observations(t, z, np.ones(len(t))), held


BASKETBALL_HOLDOUTS = tuple((f"real: frames {a}-{a + 9}", slice(a, a + 10)) for a in (8, 20, 34, 45, 58)) \
    + (("real: every 3rd", slice(2, None, 3)),)

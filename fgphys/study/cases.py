"""Named evaluation cases shared by the accuracy tests and `scripts/evaluate_core.py`:
synthetic throws in the paper's 3D setting with one difficulty each (bounces, 25% outliers,
heavy-tailed noise, a gap over a bounce, inelastic bounces, unmodelled air drag, jittered
timestamps), and the real basketball flight of `shared/data/real` with frames held out."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fgphys.io.observations import Observations
from fgphys.io.scene import Scene
from fgphys.study.synthetic import (Trajectory, jittered_times, observe, paper_3d_scene, paper_3d_start,
                              simulate, simulate_with_hits)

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


TABLE_HEIGHT_M = 0.76
TABLE_TENNIS_VARIANTS = ("exact", "friction", "hit")


def table_tennis_scene(**changes) -> Scene:
    """What a user tells the estimator of a table-tennis rally: the table as the floor, the
    ball's size, guesses of its restitution, drag and Magnus coefficient."""
    base = Scene(gravity=(0.0, 0.0, -9.81), floor_height=TABLE_HEIGHT_M, radius=0.02,
                 mass=0.0027, restitution=0.9, drag=0.12, magnus=0.002)
    return replace(base, **changes)


def table_tennis_flight(rng: np.random.Generator, variant: str = "exact"):
    """(truth, observations, outlier rows, true drag, true spin): a synthetic stand-in for a
    measured table-tennis flight (no such recording is in shared/data): about 10 m/s across
    the table with a bounce on it, quadratic drag (0.11-0.16 1/m, a 2.7 g ball) and Magnus
    lift from a constant spin, 120 Hz timestamps jittered by 30%, 4 mm noise, 5% outliers.
    Variants: "exact" (the bounce model's physics, frictionless), "friction" (the bounce
    also keeps only 85-95% of the velocity along the table: tangential restitution), "hit"
    (a racket sends it back up 0.25-0.35 s after the bounce: an unmodelled impulse)."""
    if variant not in TABLE_TENNIS_VARIANTS:
        raise ValueError(f"unknown variant {variant!r}")
    spin = (0.0, float(rng.uniform(-300.0, 300.0)), float(rng.uniform(-100.0, 100.0)))
    truth_scene = table_tennis_scene(restitution=float(rng.uniform(0.85, 0.92)), spin=spin)
    if variant == "friction":
        truth_scene = replace(truth_scene, tangential_restitution=float(rng.uniform(0.85, 0.95)))
    t_s = np.sort(jittered_times(int(rng.uniform(70, 120)), 1.0 / 120.0, 0.3, rng))
    t_s -= t_s[0]
    p0 = [rng.uniform(-1.5, -1.3), rng.uniform(-0.3, 0.3), TABLE_HEIGHT_M + rng.uniform(0.15, 0.35)]
    v0 = [rng.uniform(6.0, 11.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.5)]
    drag = float(rng.uniform(0.11, 0.16))
    truth = simulate(truth_scene, p0, v0, t_s, drag=drag)
    if variant == "hit":
        bounce = int(np.argmin(truth.p_world[:, 2]))
        hit = (float(t_s[bounce] + rng.uniform(0.25, 0.35)),
               (-2.0 * truth.v_world[bounce, 0], float(rng.uniform(-1.0, 1.0)), 2.0))
        truth = simulate_with_hits(truth_scene, p0, v0, t_s, (hit,), drag=drag)
    obs, outlier = observe(truth, rng, 0.004, 0.05, outlier_margin=0.3)
    return truth, obs, outlier, drag, spin


# The streaming cases (`scripts/evaluate_stream.py`): what a live user meets, each 30 Hz
STREAM_CASES = ("throws-10", "outliers-25-inelastic", "heavy-tails", "gap-over-bounce", "drag",
                "many-bounces-300", "no-floor")
STREAM_RATE_HZ = 30.0


def stream_case(name: str, rng: np.random.Generator) -> Case:
    """A paper-like 3 s throw at 30 Hz (0.1 m noise) with one difficulty: 10% outliers;
    25% with inelastic bounces (e = 0.7); Student-t noise (3 dof); no observations for
    0.2 s either side of a bounce; unmodelled drag (0.05 1/m); 300 steps of an elastic ball
    bouncing on; free flight in a scene without a floor."""
    if name not in STREAM_CASES:
        raise ValueError(f"unknown case {name!r}")
    rate, dof, drag, e, steps, gaps = 0.10, None, 0.0, 1.0, 90, ()
    if name == "outliers-25-inelastic":
        rate, e = 0.25, 0.7
    elif name == "heavy-tails":
        rate, dof = 0.0, 3.0
    elif name == "drag":
        drag = 0.05
    elif name == "many-bounces-300":
        steps, rate = 300, 0.05
    scene = paper_3d_scene(restitution=e)
    if name == "no-floor":
        scene = replace(scene, floor_height=None)
    t_s = np.arange(steps) / STREAM_RATE_HZ
    p0, v0 = paper_3d_start(rng)
    if name == "many-bounces-300":
        p0, v0 = np.array([-4.0, 0.0, 3.0]), np.array([0.3, 0.1, 4.0])
    truth = simulate(scene, p0, v0, t_s, drag=drag)
    if name == "gap-over-bounce":
        low = 6 + int(np.argmin(truth.p_world[6:-6, 2]))
        gaps = ((t_s[low] - 0.2, t_s[low] + 0.2),)
    obs, outlier = observe(truth, rng, SIGMA_M, rate, gaps=gaps, heavy_tail_dof=dof)
    return Case(scene, truth, obs, outlier, np.r_[p0, v0], drag == 0.0 and dof is None)

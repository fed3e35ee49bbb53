"""Accuracy study of the core estimator: bounce-local and bounce-global against a
constant-velocity RTS smoother tuned to its best (oracle choice of process noise and gate)
and, where the model is exact, against the Cramer-Rao bound. Cases: bounces, 10-25%
outliers, heavy-tailed noise, a gap over a bounce, inelastic bounces, unmodelled air drag,
jittered timestamps, and the real basketball flight of shared/data/real (held-out frames).

    python scripts/evaluate_core.py [--seeds N] [--first-seed S]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fgphys.baselines import first_candidate, tuned_cv_rts
from fgphys.metrics import global_crb_mse, rms
from fgphys.models import make_model
from fgphys.observations import Observations
from fgphys.scene import Scene
from fgphys.smoother import smooth
from fgphys.synthetic import jittered_times, observe, paper_3d_scene, paper_3d_start, simulate

MODELS = ("bounce-local", "bounce-global")
# Frames 0 and 77 of the basketball track repeat a neighbour's y (the second difference
# jumps by about 19 px): tracker errors, kept in the input as outliers, not used as truth.
TRACKER_ERRORS = (0, 77)
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "basketball-throw-60fps.csv"


def synthetic_case(name: str, rng: np.random.Generator):
    """(scene given to the estimator, truth, observations, exact?) for one named case."""
    sigma, rate, gaps, dof, drag, e = 0.10, 0.10, (), None, 0.0, 1.0
    t_s = np.arange(30) * 0.1
    if name == "outliers-25":
        rate = 0.25
    elif name == "heavy-tails":
        dof = 3.0
    elif name == "gap-over-bounce":
        gaps = "bounce"
    elif name == "inelastic":
        e = 0.7
    elif name == "drag":
        drag = 0.05
    elif name == "jittered":
        t_s = np.sort(jittered_times(30, 0.1, 0.3, rng))
    truth_scene = paper_3d_scene(restitution=e)
    p0, v0 = paper_3d_start(rng)
    truth = simulate(truth_scene, p0, v0, t_s, drag=drag)
    if gaps == "bounce":
        low = int(np.argmin(truth.p_world[:, 2]))
        gaps = ((t_s[max(low - 3, 0)], t_s[min(low + 3, len(t_s) - 1)]),)
    obs, outlier = observe(truth, rng, sigma, rate, gaps=gaps, heavy_tail_dof=dof)
    exact = drag == 0.0 and dof is None
    return truth_scene, truth, obs, sigma, exact, (p0, v0), outlier


def real_flight(holdout: slice):
    """The basketball throw in metres (y up, 0.12 m per 23.37 px, 60 fps) with a block of
    frames held out; truth at the held-out frames is the measurement itself."""
    data = np.genfromtxt(REAL, delimiter=",", names=True)
    p = np.column_stack([data["x"], data["y"]]) * (0.12 / 23.37)
    t = np.arange(len(p)) / 60.0
    z = p.copy()
    z[holdout] = np.nan
    scene = Scene(gravity=(0.0, -9.81), floor_height=float(p[:, 1].min() - 2.0), radius=0.12)
    return scene, t, p, Observations(t, z, np.ones(len(t)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1000)
    args = parser.parse_args(argv)
    cases = ["bounces", "outliers-25", "heavy-tails", "gap-over-bounce", "inelastic", "drag",
             "jittered"]
    print(f"{'case':<16} {'CRB':>7} {'bounce-local':>13} {'bounce-global':>14} {'tuned CV RTS':>13}"
          f" {'local wins':>10} {'global wins':>11}")
    for case in cases:
        errs = {m: [] for m in MODELS + ("cv-rts",)}
        crbs = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            rng = np.random.default_rng(seed)
            scene, truth, obs, sigma, exact, (p0, v0), outlier = synthetic_case(case, rng)
            for m in MODELS:
                errs[m].append(rms(smooth(obs, scene, m).p_world, truth.p_world))
            times, z = first_candidate(obs.t_s, obs.p_world)
            cv, _, _ = tuned_cv_rts(times, z, sigma, lambda p: rms(p, truth.p_world))
            errs["cv-rts"].append(rms(cv, truth.p_world))
            if exact:
                dyn = make_model("bounce-global", scene).dynamics
                crbs.append(global_crb_mse(dyn, np.r_[p0, v0], truth.t_s,
                                           obs.observed & ~outlier, sigma))
        e = {k: np.array(v) for k, v in errs.items()}
        crb = f"{np.sqrt(np.mean(crbs)):7.4f}" if crbs else "      -"
        print(f"{case:<16} {crb} {e['bounce-local'].mean():13.4f} {e['bounce-global'].mean():14.4f}"
              f" {e['cv-rts'].mean():13.4f} {np.sum(e['bounce-local'] < e['cv-rts']):>5}/{args.seeds:<4}"
              f" {np.sum(e['bounce-global'] < e['cv-rts']):>6}/{args.seeds:<4}")
    if REAL.exists():
        holdouts = [(f"real: {a}-{a + 9}", slice(a, a + 10)) for a in (8, 20, 34, 45, 58)]
        holdouts.append(("real: every 3rd", slice(2, None, 3)))
        for name, hold in holdouts:
            scene, t, p, obs = real_flight(hold)
            held = np.zeros(len(t), dtype=bool)
            held[hold] = True
            held[list(TRACKER_ERRORS)] = False  # no truth there: the tracker's own errors
            out = {m: rms(smooth(obs, scene, m).p_world[held], p[held]) for m in MODELS}
            cv, _, _ = tuned_cv_rts(t, obs.p_world, 0.002, lambda q: rms(q[held], p[held]))
            print(f"{name:<16} {'-':>7} {out['bounce-local']:13.4f} {out['bounce-global']:14.4f}"
                  f" {rms(cv[held], p[held]):13.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

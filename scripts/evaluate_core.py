"""Accuracy study of the estimator: the bounce and bullet models against a
constant-velocity RTS smoother tuned to its best (oracle choice of process noise and gate)
and, where the model is exact, against the Cramer-Rao bound, on the cases of
`fgphys.study.cases`: synthetic throws with one difficulty each, and the real basketball flight
(shared/data/real) with blocks of frames held out.

    python scripts/evaluate_core.py [--seeds N] [--first-seed S] [--models M,M,...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fgphys.study.baselines import first_candidate, tuned_cv_rts
from fgphys.estimate.fixed_lag import FixedLagSmoother
from fgphys.study.cases import BASKETBALL_HOLDOUTS, SIGMA_M, SYNTHETIC_CASES, basketball, synthetic_case
from fgphys.study.metrics import global_crb_mse, rms
from fgphys.estimate.models import make_model
from fgphys.estimate.smoother import smooth

MODELS = ("bounce-local", "bounce-global", "bullet-local", "bullet-global")
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "basketball-throw-60fps.csv"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--real", default=str(REAL), help="the basketball CSV")
    parser.add_argument("--models", default=",".join(MODELS), help="comma-separated")
    args = parser.parse_args(argv)
    models = tuple(args.models.split(","))
    width = max(len(m) for m in models) + 1
    print(f"{'case':<20} {'CRB':>7}" + "".join(f"{m:>{width}}" for m in models)
          + f" {'tuned CV RTS':>13}  wins against it")
    for name in SYNTHETIC_CASES:
        errs = {m: [] for m in models + ("cv-rts",)}
        crbs = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            case = synthetic_case(name, np.random.default_rng(seed))
            for m in models:
                errs[m].append(rms(smooth(case.obs, case.scene, m).p_world, case.truth.p_world))
            times, z = first_candidate(case.obs.t_s, case.obs.p_world)
            cv, _, _ = tuned_cv_rts(times, z, SIGMA_M, lambda p: rms(p, case.truth.p_world))
            errs["cv-rts"].append(rms(cv, case.truth.p_world))
            if case.exact:
                dyn = make_model("bounce-global", case.scene).dynamics
                crbs.append(global_crb_mse(dyn, case.anchor, case.truth.t_s,
                                           case.obs.observed & ~case.outlier, SIGMA_M))
        e = {k: np.array(v) for k, v in errs.items()}
        # RMS over all times of all seeds (comparable with the bound)
        r = {k: np.sqrt(np.mean(v ** 2)) for k, v in e.items()}
        crb = f"{np.sqrt(np.mean(crbs)):7.4f}" if crbs else "      -"
        wins = " ".join(f"{np.sum(e[m] < e['cv-rts'])}/{args.seeds}" for m in models)
        print(f"{name:<20} {crb}" + "".join(f"{r[m]:{width}.4f}" for m in models)
              + f" {r['cv-rts']:13.4f}  {wins}")
    print()
    print(f"{'causal (stream)':<20} {'bounce-local 0.5 s lag':>23} {'tuned CV Kalman filter':>23} {'wins':>6}")
    for name in ("bounces", "outliers-25", "gap-over-bounce", "heavy-tails", "drag"):
        ours, reference = [], []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            case = synthetic_case(name, np.random.default_rng(seed))
            smoother = FixedLagSmoother(case.scene, "bounce-local", 0.5)
            p = np.array([smoother.add(t, None if np.isnan(z[0]) else z[None]).p_world
                          for t, z in zip(case.obs.t_s, case.obs.p_world)])
            # both over the rows the stream answered (it gives no position with under
            # three observed times, where nothing tells the ball from an outlier)
            has = ~np.isnan(p[:, 0])
            truth = case.truth.p_world[has]
            ours.append(rms(p[has], truth))
            times, z = first_candidate(case.obs.t_s, case.obs.p_world)
            kf, _, _ = tuned_cv_rts(times, z, SIGMA_M, lambda q: rms(q[has], truth), causal=True)
            reference.append(rms(kf[has], truth))
        o, r = np.array(ours), np.array(reference)
        print(f"{name:<20} {np.sqrt(np.mean(o ** 2)):>23.4f} {np.sqrt(np.mean(r ** 2)):>23.4f}"
              f" {np.sum(o < r):>3}/{args.seeds}")
    print()
    if Path(args.real).exists():
        for name, hold in BASKETBALL_HOLDOUTS:
            scene, t, p, obs, held = basketball(args.real, hold)
            out = {m: rms(smooth(obs, scene, m).p_world[held], p[held]) for m in models}
            cv, _, _ = tuned_cv_rts(t, obs.p_world, 0.002, lambda q: rms(q[held], p[held]))
            print(f"{name:<20} {'-':>7}" + "".join(f"{out[m]:{width}.4f}" for m in models)
                  + f" {rms(cv[held], p[held]):13.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Real table-tennis flights from 3D points: TT3D's 69 flights as its multi-camera rig
measured them (`shared/data/real/tt3d/3D_gt`, about 180 Hz, a racket hit, one table bounce,
the next hit), with 1 cm Gaussian noise per axis and 10% outliers added (uniform over the
flight's box grown by 0.5 m; seed 20240 + the flight's number), smoothed by fgphys with a
spinning ball (drag, Magnus lift, the friction bounce; spin, drag, restitution, friction
and Magnus estimated per flight), beside the constant-velocity RTS smoother tuned to its
best on the truth (process noise, gate, and a plain or robust start: an oracle). Per flight
the RMS 3D error against the rig's own measurement (its 2-3 mm noise included), the better
fgphys model's over the RTS's; then how many flights it beats the RTS on and the median ratio.

    PYTHONPATH=. python scripts/evaluate_tt3d_points.py [--flights 1-69] [--jobs 2]
        [--models bounce-global,bounce-local] [--out FILE.csv]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from evaluate_tt3d import BALL, DATA, flight_names  # noqa: E402  (the same ball and table)

from fgphys.errors import EstimationError, InputError  # noqa: E402
from fgphys.estimate.smoother import smooth  # noqa: E402
from fgphys.io.observations import Observations  # noqa: E402
from fgphys.io.scene import Scene  # noqa: E402
from fgphys.io.settings import EstimatorSettings  # noqa: E402
from fgphys.study.baselines import tuned_cv_rts  # noqa: E402
from fgphys.study.metrics import rms  # noqa: E402
from fgphys.study.synthetic import with_outliers  # noqa: E402

NOISE_M = 0.01
OUTLIER_RATE = 0.10
ESTIMATE = ("spin", "drag", "restitution", "friction", "magnus")


def corrupt(name: str, p_true: np.ndarray) -> np.ndarray:
    return with_outliers(p_true, np.random.default_rng(20240 + int(name)), NOISE_M,
                         OUTLIER_RATE, p_true.min(axis=0) - 0.5, p_true.max(axis=0) + 0.5)


def run_flight(job) -> dict:
    name, models = job
    gt = np.loadtxt(DATA / "3D_gt" / f"{name}.csv", delimiter=",", skiprows=1)
    t_s, p_true = gt[:, 0] - gt[0, 0], gt[:, 1:4]
    z = corrupt(name, p_true)
    rts, _, _ = tuned_cv_rts(t_s, z, NOISE_M, lambda p: rms(p, p_true), starts=(False, True))
    scene = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0,
                  estimator=EstimatorSettings(estimate=ESTIMATE), **BALL)
    out = {"flight": name, "rts": rms(rts, p_true)}
    for model in models:
        began = time.perf_counter()
        try:
            result = smooth(Observations(t_s, z, np.ones(len(t_s))), scene, model)
            p = np.column_stack([np.interp(t_s, result.t_s, result.p_world[:, i]) for i in range(3)])
            out[model] = rms(p, p_true)
        except (InputError, EstimationError) as exc:
            print(f"{name} {model}: {exc}", file=sys.stderr)
            out[model] = float("inf")
        out[f"{model}_s"] = time.perf_counter() - began
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", default="1-69")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--models", default="bounce-global,bounce-local")
    parser.add_argument("--out", help="per-flight CSV")
    args = parser.parse_args(argv)
    if not (DATA / "3D_gt").is_dir():
        print(f"evaluate_tt3d_points: {DATA / '3D_gt'} is not here", file=sys.stderr)
        return 2
    models = tuple(args.models.split(","))
    jobs = [(name, models) for name in flight_names(args.flights)]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(run_flight, jobs)
    rts = np.array([r["rts"] for r in rows])
    best = np.min([[r[m] for m in models] for r in rows], axis=1)
    for model in models:
        e = np.array([r[model] for r in rows])
        seconds = np.mean([r[f"{model}_s"] for r in rows])
        print(f"{model:14s} RMS median {1000 * np.median(e):.2f} mm, beats the RTS on "
              f"{int(np.sum(e < rts))} of {len(rows)}, median ratio {np.median(e / rts):.3f} "
              f"({seconds:.1f} s a flight)")
    print(f"{'tuned CV RTS':14s} RMS median {1000 * np.median(rts):.2f} mm")
    print(f"better of {'+'.join(models)}: beats the RTS on {int(np.sum(best < rts))} of "
          f"{len(rows)} ({100 * np.mean(best < rts):.0f}%), median ratio {np.median(best / rts):.3f}")
    if args.out:
        with open(args.out, "w") as handle:
            handle.write("flight,rts_m," + ",".join(f"{m}_m" for m in models) + "\n")
            for r in rows:
                handle.write(",".join([r["flight"], repr(r["rts"])] + [repr(r[m]) for m in models]) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

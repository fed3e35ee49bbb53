"""Issue 23's study: the robot juggling five balls (shared/data/real/mocap-juggling.csv),
stitched into truth and prepared as the issue says (fgphys.study.juggling: 60 Hz, 5 mm per
axis, 10% of detections dropped, one clutter point per frame on average, a fixed seed). fgphys
associates the detections by physics and smooths each object with each model asked for;
Stone Soup's tracker (scripts/stonesoup_peer.py, its configuration tuned on the truth, or
the whole grid with --tune) runs beside it on the same detections. Each is scored by the mean
GOSPA (c = 0.1 m, p = 2, alpha = 2) over the observation times and its identity switches
(fgphys.study.gospa); the gap times (where the mocap lost a ball and the truth is its
interpolation) are also reported apart. The goal: at most half of Stone Soup's GOSPA, and no
more identity switches.

    PYTHONPATH=. python scripts/evaluate_juggling.py [--seed 0] [--models cv,ballistic]
        [--scene examples/juggling.toml] [--tune] [--obs-out juggling.csv] [--max-speed 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fgphys.associate.tracklets import AssociationSettings
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.objects import smooth_objects
from fgphys.extras import require_for_script
from fgphys.io.observations import Observations
from fgphys.io.scene import load_scene
from fgphys.study.gospa import Track, score_tracks
from fgphys.study.juggling import RATE_HZ, load_markers, observations, stitch


def _report(name: str, seconds: float, summary, gap: np.ndarray) -> None:
    per_time = summary.per_time
    print(f"{name:32s} {1000 * summary.mean_gospa_m:7.2f} mm  switches {summary.identity_switches:2d}"
          f"  missed {summary.missed:4d}  false {summary.false:4d}"
          f"  measured times {1000 * per_time[~gap].mean():6.2f} mm"
          f"  gap times {1000 * per_time[gap].mean():6.2f} mm  {seconds:6.1f} s")


def _write(path: str, obs) -> None:
    """The detections as OBS.csv, for `fgphys smooth --objects`, and the truth beside them."""
    from fgphys.io.observations import csv_text, format_number

    out = Path(path)
    out.write_text(csv_text(["t", "x", "y", "z"], [[format_number(v) for v in (t, *p)]
                                                   for t, p in zip(obs.t_s, obs.p_world)]))
    rows = [[format_number(t), str(b), *(format_number(v) for v in obs.truth[k, b])]
            for k, t in enumerate(obs.times) for b in range(obs.truth.shape[1])
            if np.isfinite(obs.truth[k, b, 0])]
    out.with_name(out.stem + ".truth.csv").write_text(csv_text(["t", "id", "x", "y", "z"], rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--models", default="cv,ballistic")
    parser.add_argument("--scene", default="examples/juggling.toml")
    parser.add_argument("--tune", action="store_true", help="run Stone Soup's whole grid")
    parser.add_argument("--max-speed", type=float, default=AssociationSettings().max_speed_m_s,
                        help="how far a one-point tracklet reaches, m/s (the association's)")
    parser.add_argument("--obs-out", help="also write the prepared detections here (OBS.csv: "
                        "t,x,y,z) and the truth beside it (<stem>.truth.csv: t,id,x,y,z)")
    args = parser.parse_args()
    require_for_script("study", "evaluate_juggling.py")  # the peer, before any work

    frame, p = load_markers()
    truth = stitch(frame, p)
    obs = observations(truth, frame, p, seed=args.seed)
    k = np.round(obs.times * RATE_HZ).astype(int)
    gap = (~truth.measured[k]).any(axis=1)
    print(f"{len(obs.t_s)} detections at {len(obs.times)} times, "
          f"{int((obs.truth_id < 0).sum())} of them clutter or ghosts; "
          f"{int(gap.sum())} times with a ball in a mocap gap")
    if args.obs_out:
        _write(args.obs_out, obs)
    scene = load_scene(args.scene)
    detections = Observations(obs.t_s, obs.p_world, np.ones(len(obs.t_s)))
    for model in args.models.split(","):
        start = time.perf_counter()
        try:
            result = smooth_objects(detections, scene, model, scene.track.objects,
                                    settings=AssociationSettings(max_speed_m_s=args.max_speed))
        except (InputError, EstimationError) as exc:
            print(f"fgphys {model:25s} failed: {exc}")
            continue
        seconds = time.perf_counter() - start
        tracks = [Track(o.id, o.estimate.t_s, o.estimate.p_world) for o in result.objects]
        _report(f"fgphys {model}", seconds, score_tracks(obs.times, obs.truth, tracks), gap)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from stonesoup_peer import (BEST_ON_TRUTH, default_grid, print_best, run_stonesoup,
                                tune_stonesoup)

    if args.tune:
        best, table = tune_stonesoup(obs, obs.times, obs.truth, default_grid())
        print_best(table)
    else:
        best = BEST_ON_TRUTH
    start = time.perf_counter()
    tracks = run_stonesoup(obs.t_s, obs.p_world, best)
    seconds = time.perf_counter() - start
    name = f"stonesoup {best.motion} {best.associator}{' smoothed' if best.smooth else ''}"
    _report(name, seconds, score_tracks(obs.times, obs.truth, tracks), gap)


if __name__ == "__main__":
    main()

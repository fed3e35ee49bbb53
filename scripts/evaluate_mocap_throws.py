"""Real hand throws as a sensor would see them: the six throws of
`shared/data/real/mocap-hand-throws.csv` (Qualisys motion capture, 300 Hz), each cut from its
release to where it first stops rolling (or tracking is lost, at most 4 s), decimated to 60 Hz,
with 1 cm Gaussian noise per axis and 10% outliers (uniform over the throw's box grown by
0.5 m; seed 1000 + the throw's number). fgphys's bounce models, with the scene guessing
restitution 0.4 and friction 0.5, estimating the restitution from the data and giving the
steps on the floor their own process noise (`contact_noise = true`), beside the
constant-velocity RTS smoother tuned to its best on the truth (process noise, gate, a plain
or robust start: an oracle). Per throw the RMS 3D error against the mocap at the same times,
the better fgphys model's over the RTS's; then how many throws it beats the RTS on and the
median ratio (issue 21's goal: at least 5 of 6, under 0.7).

The cuts (first and last 300 Hz frame): the release is the first frame of the free-flight
interval around the apex (the mocap's acceleration, a cubic Savitzky-Golay fit over 9
frames, within 4 m/s^2 of gravity, and staying there); the end is the first frame after the
landing where the horizontal speed (a quadratic fit over 31 frames) falls under 0.1 m/s, or
the last tracked frame. Throw 4 ends on the robot and throw 5 in a hand, not on the floor.

    PYTHONPATH=. python scripts/evaluate_mocap_throws.py [--throws 1-6]
        [--models bounce-local,bounce-global] [--friction 0.5] [--seed-offset 0]
        [--one-intensity] [--estimate restitution] [--held-model cv]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fgphys.errors import EstimationError, InputError
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene
from fgphys.io.settings import HELD_MODELS, EstimatorSettings
from fgphys.study.baselines import first_candidate, tuned_cv_rts
from fgphys.study.metrics import rms
from fgphys.study.synthetic import with_outliers

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "mocap-hand-throws.csv"
CUTS = {1: (50, 591), 2: (1029, 1467), 3: (2219, 2678), 4: (3154, 3524), 5: (4625, 4888),
        6: (5734, 6085)}
DECIMATE = 5  # 300 Hz to 60 Hz
MAX_FRAMES = 1200  # 4 s
NOISE_M = 0.01
OUTLIER_RATE = 0.10
# what the scene knows: the measured radius (the README's) and floor; guesses for the rest
BALL = dict(radius=0.0447, mass=0.1, restitution=0.4)


def load() -> tuple[np.ndarray, np.ndarray]:
    data = np.genfromtxt(DATA, delimiter=",", skip_header=1)
    return data[:, 0], data[:, 1:4]


def sensor_view(throw: int, t_all, p_all, seed_offset: int = 0):
    """(t_s from the cut's start, the true positions, the observations) of one throw."""
    first, last = CUTS[throw]
    frames = np.arange(first, min(last, first + MAX_FRAMES) + 1, DECIMATE)
    frames = frames[~np.isnan(p_all[frames, 0])]
    truth = p_all[frames]
    rng = np.random.default_rng(1000 + throw + 100 * seed_offset)
    z = with_outliers(truth, rng, NOISE_M, OUTLIER_RATE, truth.min(axis=0) - 0.5,
                      truth.max(axis=0) + 0.5, sorted_rows=True)
    return t_all[frames] - t_all[frames[0]], truth, z


def scene_for(friction: float, contact_noise: bool = True,
              estimate: tuple[str, ...] = ("restitution",), held_model: str | None = None
              ) -> Scene:
    return Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, friction=friction,
                 estimator=EstimatorSettings(estimate=estimate, contact_noise=contact_noise,
                                             held_model=held_model), **BALL)


def run_throw(throw: int, models, scene: Scene, t_all, p_all, seed_offset: int) -> dict:
    t_s, truth, z = sensor_view(throw, t_all, p_all, seed_offset)
    times, first = first_candidate(t_s, z)
    rts, _, _ = tuned_cv_rts(times, first, NOISE_M, lambda p: rms(p, truth), starts=(False, True))
    out = {"throw": throw, "n": len(t_s), "rts": rms(rts, truth)}
    obs = Observations(t_s=t_s, p_world=z, score=np.ones(len(t_s)))
    for model in models:
        start = time.perf_counter()
        try:
            result = smooth(obs, scene, model)
        except (EstimationError, InputError) as error:
            out[model] = (float("nan"), str(error))
            continue
        params = ", ".join(f"{p.name} {p.value[0]:.3g}" for p in result.parameters)
        out[model] = (rms(result.p_world, truth), f"{params}; {time.perf_counter() - start:.1f} s")
    return out


def parse_throws(text: str) -> list[int]:
    if "-" in text:
        a, b = (int(x) for x in text.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",")]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--throws", default="1-6")
    parser.add_argument("--models", default="bounce-local,bounce-global")
    parser.add_argument("--friction", type=float, default=0.5,
                        help="the scene's ball.friction (0: the frictionless bounce)")
    parser.add_argument("--seed-offset", type=int, default=0,
                        help="noise seeds 1000 + throw + 100 x this (0: the issue's table)")
    parser.add_argument("--estimate", default="restitution",
                        help="the parameters estimated, comma-separated")
    parser.add_argument("--held-model", default=None, choices=HELD_MODELS,
                        help="cut each throw into flight, floor and held segments first")
    parser.add_argument("--one-intensity", action="store_true",
                        help="contact_noise = false: one process noise for flight and floor")
    args = parser.parse_args(argv)
    models = args.models.split(",")
    t_all, p_all = load()
    print(f"mocap hand throws at 60 Hz, 1 cm noise, 10% outliers (seed offset "
          f"{args.seed_offset}); scene: restitution 0.4, friction {args.friction}, estimated: "
          f"{args.estimate}, "
          f"g 9.81, contact_noise {not args.one_intensity}; RMS in mm against the mocap")
    print("| throw | samples | " + " | ".join(models) + " | tuned RTS | better / RTS |")
    print("| --- | --- | " + " | ".join("---" for _ in models) + " | --- | --- |")
    ratios, notes = [], []
    scene = scene_for(args.friction, not args.one_intensity, tuple(args.estimate.split(",")),
                      args.held_model)
    for throw in parse_throws(args.throws):
        row = run_throw(throw, models, scene, t_all, p_all, args.seed_offset)
        best = np.nanmin([row[m][0] for m in models])
        ratios.append(best / row["rts"])
        cells = " | ".join(f"{1000 * row[m][0]:.1f}" for m in models)
        print(f"| {throw} | {row['n']} | {cells} | {1000 * row['rts']:.1f} | {ratios[-1]:.2f} |",
              flush=True)
        notes += [f"throw {throw} {m}: {row[m][1]}" for m in models]
    ratios = np.array(ratios)
    print(f"\nbetter fgphys model below the tuned RTS on {int(np.sum(ratios < 1))} of "
          f"{len(ratios)} throws, median ratio {np.median(ratios):.2f} (goal: 5 of 6, under 0.7)")
    print("\n".join(notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())

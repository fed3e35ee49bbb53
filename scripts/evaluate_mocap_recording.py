"""The whole 21 s hand-throws recording (`shared/data/real/mocap-hand-throws.csv`, Qualisys,
300 Hz, raw) in one `smooth` call with `[estimator] held_model = "cv"`, checked against a
reference segmentation made here from the mocap's own acceleration, and the flights against
the mocap (issue 21: the releases and landings within 3 frames, in flight within 2 mm RMS,
under a minute).

The reference: the acceleration is a quadratic Savitzky-Golay fit over 15 frames of each
tracked run. Each throw's apex is the highest frame of its flight; the release is the frame
after the last one, before the apex, where the acceleration differs from gravity by more
than g (the hand's force above the ball's weight; a soft ball's ringing after its release
stays under it); where tracking begins after that, the release is not seen. The flight ends
at the first frame after the apex that differs by more than g: on the floor, the landing is
the frame of the largest upward acceleration in the 20 frames from there (the impact);
otherwise it is a catch (throw 4 on the robot, throw 5 in a hand).

With `--sensor`, the recording as a sensor would see it (60 Hz, 1 cm noise, 10% outliers, as
scripts/evaluate_mocap_throws.py makes each throw), with the constant-velocity RTS smoother
tuned to its best on the flights' truth beside it.

    PYTHONPATH=. python scripts/evaluate_mocap_recording.py [--held-model cv] [--sensor]
        [--seed 1000] [--jobs N]

The segments are solved on `--jobs` processes (default: one per core, as `fgphys smooth`
does); the estimate is the same to the bit with any number. The peak memory printed is the
largest of this process's and each worker's.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from fgphys.estimate.processes import default_jobs
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations, read_observations
from fgphys.io.scene import load_scene
from fgphys.io.settings import HELD_MODELS
from fgphys.study.baselines import tuned_cv_rts
from fgphys.study.synthetic import with_outliers

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "mocap-hand-throws.csv"
RATE_HZ = 300.0
G = np.array([0.0, 0.0, -9.81])
CONTACT_M = 0.0447  # the README's: the centre at rest on the floor
# the user's scene: the measured radius and floor, restitution guessed and estimated
SCENE = Path(__file__).resolve().parents[1] / "examples" / "mocap-hand-throws.toml"
FLOOR_BAND_M = 0.02  # the README's rolling heights are 41-45 mm
APEX_ABOVE_M = 1.0  # a throw's flight goes above this; the hand's motion does not
DECIMATE, NOISE_M, OUTLIER_RATE = 5, 0.01, 0.10  # the sensor view: 60 Hz, 1 cm, 10%


def reference(t_s: np.ndarray, p: np.ndarray) -> list[dict]:
    """Per throw: the apex, release and end frames (None where not seen) and the end's kind."""
    tracked = ~np.isnan(p[:, 0])
    acc = np.full_like(p, np.nan)
    for first, last in _runs(tracked):
        if last - first + 1 >= 15:
            acc[first:last + 1] = savgol_filter(p[first:last + 1], 15, 2, deriv=2,
                                                delta=1 / RATE_HZ, axis=0)
    off = np.linalg.norm(acc - G, axis=1) > np.linalg.norm(G)
    throws = []
    for first, last in _runs(tracked & (p[:, 2] > APEX_ABOVE_M)):
        apex = first + int(np.argmax(p[first:last + 1, 2]))
        k = apex
        while k > 0 and tracked[k - 1] and not off[k - 1]:
            k -= 1
        release = k if tracked[k - 1] else None  # tracking began in flight: not seen
        k = apex
        while k + 1 < len(p) and tracked[k + 1] and not off[k + 1]:
            k += 1
        end, kind = k + 1, "catch"
        if np.nanmin(p[end:end + 20, 2]) < CONTACT_M + FLOOR_BAND_M:
            end = end + int(np.nanargmax(acc[end:end + 20, 2]))
            kind = "landing"
        throws.append(dict(apex=apex, release=release, end=end, kind=kind))
    return throws


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(mask.astype(int)))
    starts = [0] + list(edges + 1)
    return [(a, b - 1) for a, b in zip(starts, list(edges + 1) + [len(mask)]) if mask[a]]


def sensor_view(t_s: np.ndarray, p: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(300 Hz frames, observations): the tracked frames decimated to 60 Hz, with 1 cm of
    Gaussian noise per axis and 10% outliers uniform over the recording's box grown by 0.5 m
    (as scripts/evaluate_mocap_throws.py does per throw)."""
    frames = np.arange(0, len(t_s), DECIMATE)
    frames = frames[~np.isnan(p[frames, 0])]
    truth = p[frames]
    z = with_outliers(truth, np.random.default_rng(seed), NOISE_M, OUTLIER_RATE,
                      np.nanmin(p, axis=0) - 0.5, np.nanmax(p, axis=0) + 0.5, sorted_rows=True)
    return frames, z


def boundaries(segments, t_obs: np.ndarray) -> tuple[list[int], list[int]]:
    """The 300 Hz frames where fgphys's flights start after a hold or a tracking gap (a
    release), and where they first touch the floor or end (a landing or a catch)."""
    frame = lambda t: int(round(t * RATE_HZ))  # noqa: E731  (t = (frame - 1)/300, row = frame - 1)
    step = float(np.median(np.diff(t_obs)))
    starts, ends = [], []
    for k, s in enumerate(segments):
        if s.kind != "flight":
            continue
        before = t_obs[t_obs < s.t_start_s]
        if k == 0 or segments[k - 1].kind == "held" or (
                len(before) and s.t_start_s - before[-1] > 3 * step):
            starts.append(frame(s.t_start_s))
        if s.landing_s is not None:
            ends.append(frame(s.landing_s))
        if k + 1 < len(segments):
            ends.append(frame(segments[k + 1].t_start_s))
    return starts, ends


def flight_frames(throw: dict, p: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Indices into `frames` of the throw's flight (from the first tracked frame where the
    release is not seen) to its end."""
    lo = throw["release"]
    if lo is None:
        lo = throw["apex"]
        while lo > 0 and not np.isnan(p[lo - 1, 0]):
            lo -= 1
    return np.flatnonzero((frames >= lo) & (frames < throw["end"]))


def report(result, t_s, p, frames, rts) -> None:
    starts, ends = boundaries(result.segments, result.t_s[result.inlier == result.inlier])
    print("\nthrow | release: mocap, fgphys (300 Hz frames) | flight end: kind, mocap, fgphys | "
          "flight RMS mm" + (" | tuned RTS mm" if rts is not None else ""))
    worst, errors, rts_errors = 0, [], []
    for n, throw in enumerate(reference(t_s, p), start=1):
        rel, end = throw["release"], throw["end"]
        est_rel = min(starts, key=lambda f: abs(f - (rel if rel is not None else throw["apex"])))
        est_end = min(ends, key=lambda f: abs(f - end))
        rows = flight_frames(throw, p, frames)
        err = np.linalg.norm(result.p_world[rows] - p[frames[rows]], axis=1)
        errors.append(err)
        worst = max(worst, abs(est_end - end), 0 if rel is None else abs(est_rel - rel))
        rel_text = ("not seen (tracking starts in flight)" if rel is None
                    else f"{rel}, {est_rel} ({est_rel - rel:+d})")
        line = (f"{n} | {rel_text} | {throw['kind']}, {end}, {est_end} ({est_end - end:+d}) | "
                f"{1000 * rms(err):.2f} (worst {1000 * err.max():.1f} at frame {frames[rows][np.argmax(err)]})")
        if rts is not None:
            rts_errors.append(np.linalg.norm(rts[rows] - p[frames[rows]], axis=1))
            line += f" | {1000 * rms(rts_errors[-1]):.2f}"
        print(line)
    every = np.concatenate(errors)
    print(f"\nlargest boundary offset {worst} frames (300 Hz); in flight "
          f"{1000 * rms(every):.2f} mm RMS over {len(every)} times"
          + (f", the tuned RTS {1000 * rms(np.concatenate(rts_errors)):.2f} mm" if rts is not None else ""))


def rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err ** 2)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--held-model", default="cv", choices=HELD_MODELS)
    parser.add_argument("--sensor", action="store_true",
                        help="60 Hz, 1 cm noise, 10%% outliers, with the tuned RTS beside")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=default_jobs(),
                        help="processes for the segments (default: one per core)")
    args = parser.parse_args()
    data = np.genfromtxt(DATA, delimiter=",", skip_header=1)
    t_s, p = data[:, 0], data[:, 1:4]
    scene = load_scene(SCENE)
    scene = replace(scene, estimator=replace(scene.estimator, held_model=args.held_model))
    if args.sensor:
        frames, z = sensor_view(t_s, p, args.seed)
        obs = Observations(t_s=t_s[frames], p_world=z, score=np.ones(len(frames)))
    else:
        obs, frames = read_observations(DATA, scene), np.arange(len(t_s))
    start = time.perf_counter()
    result = smooth(obs, scene, "bounce-local", jobs=args.jobs)
    seconds = time.perf_counter() - start
    peak_mb = max(resource.getrusage(who).ru_maxrss
                  for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024
    for note in result.notes:
        print(note)
    rts = None
    if args.sensor:  # the RTS tuned to its best on the flights' truth
        flights = np.concatenate([flight_frames(th, p, frames) for th in reference(t_s, p)])
        rts, _, _ = tuned_cv_rts(t_s[frames], z, NOISE_M,
                                 lambda q: rms(np.linalg.norm(q[flights] - p[frames[flights]], axis=1)),
                                 starts=(False, True))
    report(result, t_s, p, frames, rts)
    print(f"{seconds:.1f} s, peak memory {peak_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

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

    PYTHONPATH=. python scripts/evaluate_mocap_recording.py [--held-model cv]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from fgphys.estimate.smoother import smooth
from fgphys.io.observations import read_observations
from fgphys.io.scene import parse_scene
from fgphys.io.settings import HELD_MODELS

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "mocap-hand-throws.csv"
RATE_HZ = 300.0
G = np.array([0.0, 0.0, -9.81])
CONTACT_M = 0.0447  # the README's: the centre at rest on the floor
SCENE = {"world": {"gravity": list(G), "floor_height": 0.0},
         "ball": {"radius": CONTACT_M, "mass": 0.1, "restitution": 0.4},
         "estimator": {"estimate": ["restitution", "floor_height"], "held_model": "cv"}}
FLOOR_BAND_M = 0.02  # the README's rolling heights are 41-45 mm
APEX_ABOVE_M = 1.0  # a throw's flight goes above this; the hand's motion does not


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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--held-model", default="cv", choices=HELD_MODELS)
    args = parser.parse_args()
    data = np.genfromtxt(DATA, delimiter=",", skip_header=1)
    t_s, p = data[:, 0], data[:, 1:4]
    table = dict(SCENE, estimator=dict(SCENE["estimator"], held_model=args.held_model))
    scene = parse_scene(table, "evaluate_mocap_recording")
    obs = read_observations(DATA, scene)
    start = time.perf_counter()
    result = smooth(obs, scene, "bounce-local")
    seconds = time.perf_counter() - start
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for note in result.notes:
        print(note)
    frame = lambda t: int(round(t * RATE_HZ))  # noqa: E731  (t = (frame - 1)/300, row = frame - 1)
    segs = result.segments
    starts = [frame(s.t_start_s) for k, s in enumerate(segs)
              if s.kind == "flight" and (k == 0 or segs[k - 1].kind == "held")]
    ends = [frame(segs[k + 1].t_start_s) for k, s in enumerate(segs[:-1]) if s.kind == "flight"]
    print("\nthrow | release: mocap, fgphys (frames) | flight end: kind, mocap, fgphys | "
          "flight RMS mm")
    worst, flight_err = 0, []
    for n, throw in enumerate(reference(t_s, p), start=1):
        rel, end = throw["release"], throw["end"]
        est_rel = min(starts, key=lambda f: abs(f - (rel if rel is not None else throw["apex"])))
        est_end = min(ends, key=lambda f: abs(f - end))
        lo = rel if rel is not None else throw["apex"] - 1
        while lo > 0 and not np.isnan(p[lo - 1, 0]) and rel is None:
            lo -= 1
        rows = np.arange(lo, end)
        rows = rows[~np.isnan(p[rows, 0])]
        err = np.linalg.norm(result.p_world[rows] - p[rows], axis=1)
        flight_err.append(err)
        d_rel = None if rel is None else est_rel - rel
        worst = max(worst, abs(est_end - end), 0 if d_rel is None else abs(d_rel))
        rel_text = "not seen (tracking starts in flight)" if rel is None else \
            f"{rel}, {est_rel} ({d_rel:+d})"
        print(f"{n} | {rel_text} | {throw['kind']}, {end}, {est_end} ({est_end - end:+d}) | "
              f"{1000 * np.sqrt(np.mean(err ** 2)):.2f} (worst {1000 * err.max():.1f} at "
              f"frame {rows[np.argmax(err)]})")
    every = np.concatenate(flight_err)
    print(f"\nlargest boundary offset {worst} frames; in flight {1000 * np.sqrt(np.mean(every ** 2)):.2f}"
          f" mm RMS over {len(every)} frames; {seconds:.1f} s, peak memory {peak_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

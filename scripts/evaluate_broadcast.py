"""Issue 22's broadcast-like clips (fgphys.study.broadcast: 1280x720, a 5-10 px ball with
motion blur, noise and compression, a static logo of the ball's colour, moving players, a
second ball on a circle, 10% of frames hidden), one per seed: the RMS pixel error of `track`
against the rendered truth over every frame (hidden ones included), per model, with the
scene's box and without it (the ball found by what moves), and the inlier count. The goal:
the physics models under 3 px on every seed where `none` is over 50 px, and without the
box within 1 px of with it.

    PYTHONPATH=. python scripts/evaluate_broadcast.py [--seeds 1-10] [--frames 50]
        [--models none,bounce-local,bounce-global]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fgphys.errors import EstimationError, InputError
from fgphys.io.scene import load_scene
from fgphys.study.broadcast import broadcast_spec, render_broadcast
from fgphys.video.track import track


def _seeds(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def _rms(uv_px, truth_px) -> float:
    return float(np.sqrt(np.mean(np.sum((uv_px - truth_px) ** 2, axis=1))))


def evaluate(seed: int, frames: int, models: list[str], out: Path) -> dict:
    seq = render_broadcast(broadcast_spec(seed, frames), out)
    scene = load_scene(seq.scene)
    boxless = dataclasses.replace(scene, track=dataclasses.replace(scene.track, first_bbox=None))
    row = {}
    for model in models:
        for name, here in (("box", scene), ("no box", boxless)):
            if model == "none" and name == "no box":
                continue
            try:
                result = track(seq.video, here, model)
                row[(model, name)] = (_rms(result.uv_px, seq.truth.uv_px),
                                      int((result.estimate.inlier == 1.0).sum()))
            except (InputError, EstimationError) as error:
                row[(model, name)] = (float("nan"), str(error)[:60])
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1-10")
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--models", default="none,bounce-local,bounce-global")
    args = parser.parse_args(argv)
    models = args.models.split(",")
    started = time.perf_counter()
    table = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in _seeds(args.seeds):
            out = Path(tmp) / str(seed)
            out.mkdir()
            table[seed] = evaluate(seed, args.frames, models, out)
            cells = "  ".join(f"{m} {b}: {v[0]:.2f} px ({v[1]})"
                              for (m, b), v in table[seed].items())
            print(f"seed {seed}: {cells}", flush=True)
    keys = list(next(iter(table.values())))
    print("\nRMS px over every frame (inliers): " + ", ".join(f"{m} {b}" for m, b in keys))
    for key in keys:
        values = np.array([table[s][key][0] for s in table])
        print(f"{key[0]:>14} {key[1]:>6}: median {np.nanmedian(values):.2f}, worst "
              f"{np.nanmax(values):.2f}, failed {int(np.isnan(values).sum())}")
    print(f"({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

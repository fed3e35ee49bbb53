"""Issue 22's "never worse than the detections": rendered clips "a" and "b" (the paper's
sequences, 60 frames, a seed no development used), their scene made wrong (the restitution
20% low or high, a linear damping of 0.2/s the ball does not have, or both), tracked by the
local and the global bounce model; the RMS pixel error of the estimate against the
rendered truth beside that of the detections it used, over the frames where the ball is
fully visible, and what the estimator found or said.

    PYTHONPATH=. python scripts/evaluate_wrong_scene.py [--seed 9001]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from fgphys.errors import EstimationError, InputError
from fgphys.io.scene import load_scene
from fgphys.study.render import paper_sequence, render_sequence
from fgphys.video.track import track

MODELS = ("bounce-local", "bounce-global")


def _wrongs(scene):
    low = dataclasses.replace(scene, restitution=0.8 * scene.restitution)
    high = dataclasses.replace(scene, restitution=min(1.2 * scene.restitution, 1.0))
    return (("restitution x0.8", low), ("restitution x1.2", high),
            ("damping 0.2/s", dataclasses.replace(scene, linear_damping=0.2)),
            ("x1.2 and damping", dataclasses.replace(high, linear_damping=0.2)))


def _rms(a, b) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=9001)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for name in "ab":
            out = Path(tmp) / name
            out.mkdir()
            seq = render_sequence(paper_sequence(name, args.seed, 60), out)
            for label, scene in _wrongs(load_scene(seq.scene)):
                for model in MODELS:
                    try:
                        result = track(seq.video, scene, model)
                    except (InputError, EstimationError) as exc:
                        print(f"{name} {label:18s} {model:14s} failed: {exc}")
                        continue
                    est = result.estimate
                    k = np.flatnonzero((est.chosen_row >= 0) & (seq.truth.visible > 0.99))
                    detected = result.detections.uv_px[est.chosen_row[k]]
                    said = [n for n in est.notes if "used its estimate" in n]
                    print(f"{name} {label:18s} {model:14s} detections "
                          f"{_rms(detected, seq.truth.uv_px[k]):.2f} px, estimate "
                          f"{_rms(result.uv_px[k], seq.truth.uv_px[k]):.2f} px; found "
                          f"{[p.name for p in est.parameters]}{'; asked its twin' if said else ''}")


if __name__ == "__main__":
    main()

"""The paper's 2D video experiment (section IV-B) on rendered sequences like its Fig. 3:
(a) a bounce with glare and motion blur, (b) a bounce behind a stationary box, (c) a roll
behind a box on a slightly tilted floor, (d) a bounce with blur, glare, partial and full
occlusion and a same-coloured distractor. Each video is rendered, its frames detected once,
and every model smoothed twice:

  Fig. 4  each model used for RANSAC and refinement
  Fig. 5  every model seeded by the collision model's RANSAC, then refined by itself

RMS pixel error against the labels over every frame (hidden ones included) goes to
fig4.csv / fig5.csv and bar charts fig4.png / fig5.png; fig6_<sequence>.png draws, on a
frame of each sequence, each model's estimate (white), the no-dynamics estimate (black),
the detections (yellow) and the label (red cross, joined to the estimates), as the
paper's Fig. 6 does. A model that cannot be built is "n/a"; one that fails is "failed".

Both figures run the paper's estimator: the scene as the renderer tells it (a level floor),
nothing detected (`[estimator] detect = []`). A third table, detected.csv, runs the global
models as fgphys does by default, testing for drag and a tilted floor (fgphys.estimate.smoother).

    python scripts/reproduce_2d.py --out DIR [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from fgphys.extras import require_for_script
from fgphys.errors import InputError
from fgphys.study.render import PAPER_SEQUENCES, paper_sequence, render_sequence
from fgphys.io.scene import load_scene
from fgphys.errors import EstimationError
from fgphys.estimate.smoother import smooth
from fgphys.video.reading import detect_video
from fgphys.video.track import check_track_scene, planar_camera, to_observations, video_scene

MODELS = ("none", "cd", "cv", "bounce-local", "bounce-global", "bullet-local", "bullet-global")
DETECTING_MODELS = ("bounce-global", "bullet-global")  # the ones `detect` applies to
SEED_MODEL = "bounce-local"  # "the collision RANSAC" of Fig. 5
FIG6_MODELS = ("cd", "cv", "bounce-local", "bounce-global")
TITLES = {"a": "(a) bounce, glare, blur", "b": "(b) bounce behind a box",
          "c": "(c) roll, tilted floor", "d": "(d) distractor, occlusion"}
CROP_PX = (256, 192)  # Fig. 6 panels: this much of the frame around the label


@dataclass(frozen=True)
class Outcome:
    rms_px: float | None
    status: str  # "ok", "n/a" (the model cannot be built yet) or "failed: why"
    uv_px: np.ndarray | None = None


def run_model(obs, scene, camera, truth_uv, model: str, seed_model: str | None) -> Outcome:
    try:
        result = smooth(obs, scene, model, seed_model=seed_model)
    except InputError as exc:
        if "not built yet" in str(exc):
            return Outcome(None, "n/a")
        return Outcome(None, f"failed: {exc}")
    except EstimationError as exc:
        return Outcome(None, f"failed: {exc}")
    uv = camera.to_px(result.p_world)
    return Outcome(float(np.sqrt(np.mean(np.sum((uv - truth_uv) ** 2, axis=1)))), "ok", uv)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for videos, tables and figures")
    parser.add_argument("--seed", type=int, default=0, help="renders the sequences (default 0)")
    args = parser.parse_args(argv)
    require_for_script("figures", "reproduce_2d")  # before minutes of work, not after
    out = Path(args.out)
    (out / "videos").mkdir(parents=True, exist_ok=True)
    outcomes = {"fig4": {}, "fig5": {}, "detected": {}}
    frames_of = {}
    for name in PAPER_SEQUENCES:
        seq = render_sequence(paper_sequence(name, args.seed), out / "videos")
        scene = load_scene(seq.scene)
        check_track_scene(scene, str(seq.scene))
        detections = detect_video(seq.video, scene.track.first_bbox, scene.track.bbox_frame)
        camera, _ = planar_camera(scene, detections)
        obs = to_observations(detections, camera)
        scene = video_scene(scene, camera, detections.radius_px)
        paper = replace(scene, estimator=replace(scene.estimator, detect=()))
        for figure, seed_model in (("fig4", None), ("fig5", SEED_MODEL)):
            for model in MODELS:
                outcomes[figure][name, model] = run_model(obs, paper, camera, seq.truth.uv_px,
                                                          model, seed_model)
        for model in DETECTING_MODELS:
            outcomes["detected"][name, model] = run_model(obs, scene, camera, seq.truth.uv_px,
                                                          model, None)
        frames_of[name] = (seq, detections)
        print(f"{name}: " + "  ".join(_cell(outcomes["fig4"][name, m]) + f" {m}" for m in MODELS),
              file=sys.stderr)
    for figure, title in (("fig4", "Fig. 4: each model for RANSAC and refinement"),
                          ("fig5", f"Fig. 5: RANSAC by {SEED_MODEL}, refinement by each model")):
        _write_csv(out / f"{figure}.csv", outcomes[figure], MODELS)
        _bar_chart(out / f"{figure}.png", outcomes[figure], title)
        print(_table(title, outcomes[figure], MODELS))
    _write_csv(out / "detected.csv", outcomes["detected"], DETECTING_MODELS)
    print(_table("fgphys's default: drag and a tilted floor detected (Fig. 4's set-up)",
                 outcomes["detected"], DETECTING_MODELS))
    for name, (seq, detections) in frames_of.items():
        _fig6(out / f"fig6_{name}.png", name, seq, detections, outcomes["fig4"])
    print(f"videos, labels and scenes in {out / 'videos'}; tables and figures in {out}")
    return 0


def _cell(outcome: Outcome) -> str:
    if outcome.status == "ok":
        return f"{outcome.rms_px:.2f}"
    return "n/a" if outcome.status == "n/a" else "failed"


def _table(title: str, outcomes: dict, models) -> str:
    lines = [title, f"{'RMS px':<27}" + "".join(f"{m:>14}" for m in models)]
    for name in PAPER_SEQUENCES:
        lines.append(f"{TITLES[name]:<27}" + "".join(f"{_cell(outcomes[name, m]):>14}"
                                                    for m in models))
    return "\n".join(lines) + "\n"


def _write_csv(path: Path, outcomes: dict, models) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["sequence", "model", "rms_px", "status"])
        for name in PAPER_SEQUENCES:
            for model in models:
                o = outcomes[name, model]
                writer.writerow([name, model, "" if o.rms_px is None else f"{o.rms_px:.4f}",
                                 o.status])


def _bar_chart(path: Path, outcomes: dict, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.2), dpi=100)
    width = 0.8 / len(MODELS)
    colors = plt.get_cmap("tab10").colors
    for j, model in enumerate(MODELS):
        for i, name in enumerate(PAPER_SEQUENCES):
            o = outcomes[name, model]
            x = i + (j - (len(MODELS) - 1) / 2) * width
            if o.status == "ok":
                ax.bar(x, o.rms_px, width, color=colors[j], label=model if i == 0 else None)
            else:
                ax.bar(x, 0.0, width, color=colors[j], label=model if i == 0 else None)
                ax.text(x, 0.12, _cell(o), rotation=90, ha="center", va="bottom", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylim(0.1, 3000)
    ax.set_xticks(range(len(PAPER_SEQUENCES)), [TITLES[n] for n in PAPER_SEQUENCES])
    ax.set_ylabel("RMS error against the labels (px, log)")
    ax.set_title(title)
    ax.axhline(4.0, color="grey", lw=0.8, ls=":")
    ax.legend(ncol=4, fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _fig6_frame(seq) -> int:
    """The frame to draw: the middle of the longest stretch with the ball hidden, or (a
    sequence where it never is) the frame of its first bounce."""
    hidden = seq.truth.visible < 0.05
    best, run, start = (None, 0), 0, 0
    for k, h in enumerate(hidden):
        if h:
            start = k if run == 0 else start
            run += 1
            if run > best[1]:
                best = (start + run // 2, run)
        else:
            run = 0
    if best[0] is not None:
        return best[0]
    v = seq.truth.uv_px[:, 1]
    lows = [k for k in range(1, len(v) - 1) if v[k] >= v[k - 1] and v[k] >= v[k + 1]]
    return lows[0] if lows else len(v) // 2


def _fig6(path: Path, name: str, seq, detections, outcomes: dict) -> None:
    from fgphys.video.reading import frames

    k = _fig6_frame(seq)
    frame = next(f for j, f in enumerate(frames(seq.video)) if j == k)
    label = seq.truth.uv_px[k]
    r = detections.radius_px
    width, height = CROP_PX
    x0 = int(np.clip(label[0] - width / 2, 0, frame.shape[1] - width))
    y0 = int(np.clip(label[1] - height / 2, 0, frame.shape[0] - height))
    panels = []
    for model in FIG6_MODELS:
        image = frame.copy()
        for uv in detections.uv_px[(detections.frame == k) & ~np.isnan(detections.uv_px[:, 0])]:
            cv2.circle(image, _pt(uv), 3, (0, 220, 255), -1, cv2.LINE_AA)
        for who, color in (("none", (0, 0, 0)), (model, (255, 255, 255))):
            o = outcomes[name, who]
            if o.uv_px is not None:
                cv2.circle(image, _pt(o.uv_px[k]), int(round(r)), color, 2, cv2.LINE_AA)
                cv2.line(image, _pt(label), _pt(o.uv_px[k]), (0, 0, 255), 1, cv2.LINE_AA)
        cv2.drawMarker(image, _pt(label), (0, 0, 255), cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
        panel = image[y0:y0 + height, x0:x0 + width].copy()
        o = outcomes[name, model]
        text = f"{model}: " + (f"{np.linalg.norm(o.uv_px[k] - label):.1f} px" if o.uv_px is not None
                               else _cell(o))
        cv2.rectangle(panel, (0, 0), (width, 18), (40, 40, 40), -1)
        cv2.putText(panel, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
        panels.append(panel)
    strip = np.hstack([np.pad(p, ((0, 0), (0, 4), (0, 0)), constant_values=255) for p in panels])
    caption = np.full((22, strip.shape[1], 3), 255, np.uint8)
    cv2.putText(caption, f"{TITLES[name]}, frame {k}: white = model, black = none, "
                "yellow = detections, red = label", (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), np.vstack([caption, strip]), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def _pt(uv) -> tuple[int, int]:
    return int(round(uv[0])), int(round(uv[1]))


if __name__ == "__main__":
    sys.exit(main())

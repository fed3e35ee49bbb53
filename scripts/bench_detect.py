"""Detection speed on one core. At 640x480: `fgphys.detect.detect` over the frames of a
rendered sequence (the paper's (d): blur, glare, a distractor), beside a plain OpenCV loop
of colour conversion and calcBackProject on the same frames in the same process (the floor
any colour-histogram detector pays), so the ratio says what the detector adds. At 1280x720
(a broadcast-like clip, fgphys.study.broadcast): the whole per-frame work of `track`'s
colour pass (MOG2's mask and background, its blobs, the colour proposals, their outlines and
scores) beside a plain cvtColor + MOG2 apply loop over the same frames:
`detect_vs_mog2_1280x720` is the plain loop's time over ours (issue 22 asks for at least 0.5).

    python scripts/bench_detect.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from fgphys.study.broadcast import broadcast_frames, broadcast_spec
from fgphys.study.render import first_bbox, paper_sequence, render_frames
from fgphys.video.detect import detect, learn_ball
from fgphys.video.motion import MotionDetector, MotionSettings, blobs


def measure(repeats: int = 5) -> dict:
    """Frames per second of detection and of the plain OpenCV loop, on one core."""
    cv2.setNumThreads(1)
    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_setaffinity") else None
    if affinity:
        os.sched_setaffinity(0, {min(affinity)})
    try:
        spec = paper_sequence("d", seed=0)
        frames = [frame for frame, _ in render_frames(spec)]
        model = learn_ball(frames[0], first_bbox(spec))

        def plain(frame):
            hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
            return cv2.calcBackProject([hsv], [0, 1], model.backprojection, [0, 180, 0, 256], 1)

        for _ in range(2):  # warm caches and OpenCV's dispatch
            detect(frames[0], model)
            plain(frames[0])
        timings = {}
        for name, work in (("detect", lambda f: detect(f, model)), ("plain", plain)):
            best = np.inf
            for _ in range(repeats):
                start = time.perf_counter()
                for frame in frames:
                    work(frame)
                best = min(best, time.perf_counter() - start)
            timings[name] = len(frames) / best
    finally:
        if affinity:
            os.sched_setaffinity(0, affinity)
    height, width = frames[0].shape[:2]
    return {"detect_fps_640x480": timings["detect"], "plain_opencv_fps_640x480": timings["plain"],
            "frames": len(frames), "width": width, "height": height, **broadcast(repeats)}


def broadcast(repeats: int) -> dict:
    """Frames per second of the colour pass with motion and of a plain cvtColor + MOG2
    loop at 1280x720, one core (the caller pins it)."""
    spec = broadcast_spec(1, frames=30)
    frames = [frame for frame, _ in broadcast_frames(spec)]
    model = learn_ball(frames[0], first_bbox(spec.ball))
    motion = MotionSettings()

    def ours():
        mover = MotionDetector(motion)
        for frame in frames:
            mask = mover.mask(frame)
            detect(frame, model, mask, motion.static_floor,
                   blobs(mask, motion, model.radius_px).uv_px, mover.background())

    def plain():
        subtractor = cv2.createBackgroundSubtractorMOG2()
        for frame in frames:
            cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
            subtractor.apply(frame)

    best = {}
    for name, work in (("ours", ours), ("plain", plain)):
        work()  # warm
        best[name] = min(_timed(work) for _ in range(repeats))
    return {"detect_motion_fps_1280x720": len(frames) / best["ours"],
            "plain_mog2_fps_1280x720": len(frames) / best["plain"],
            "detect_vs_mog2_1280x720": best["plain"] / best["ours"]}


def _timed(work) -> float:
    start = time.perf_counter()
    work()
    return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="passes over the frames")
    args = parser.parse_args(argv)
    m = measure(args.repeats)
    print(f"{m['frames']} frames of {m['width']}x{m['height']}, one core, best of {args.repeats} passes")
    print(f"detect                      {m['detect_fps_640x480']:7.0f} frames/s")
    print(f"cvtColor + calcBackProject  {m['plain_opencv_fps_640x480']:7.0f} frames/s  "
          f"(detect takes {m['plain_opencv_fps_640x480'] / m['detect_fps_640x480']:.2f}x its time)")
    print(f"1280x720, colour and motion  {m['detect_motion_fps_1280x720']:7.0f} frames/s")
    print(f"cvtColor + MOG2 apply        {m['plain_mog2_fps_1280x720']:7.0f} frames/s  "
          f"(ratio {m['detect_vs_mog2_1280x720']:.2f}; issue 22 asks for at least 0.5)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

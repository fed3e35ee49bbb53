"""The `fgphys` command line. It only parses arguments, calls the library and maps known
errors to exit codes: bad input (and estimates that cannot be made from it) is one line on
stderr and exit status 2, never a traceback, never a partial output file; a closed pipe
ends it quietly."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path

import fgphys
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.models import MODEL_NAMES, MODELS
from fgphys.io.atomic import check_output_path

RRD_HELP = "rerun log to write (alone: logs/<stem of --out>.rrd)"
MODELS_HELP = ", ".join(MODEL_NAMES)
LOCAL_MODELS_HELP = ", ".join(n for n, s in MODELS.items() if s.parametrisation == "local")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, like every other bad input
        raise InputError(message if message.startswith(self.prog) else f"{self.prog}: {message}")


def _add_stream_parser(sub) -> None:
    stream = sub.add_parser("stream", help="the fixed-lag smoother over one observations CSV")
    stream.add_argument("observations", help="OBS.csv, or - for rows read live from standard "
                        "input (one row per time, each estimated as it arrives)")
    stream.add_argument("--config", required=True, help="SCENE.toml")
    stream.add_argument("--model", required=True, help=LOCAL_MODELS_HELP)
    stream.add_argument("--lag", required=True, type=float, help="smoother lag (seconds)")
    stream.add_argument("--out", required=True, help="EST.csv to write: the causal estimates "
                        "(- for standard output, each row flushed as it is made)")
    stream.add_argument("--backend", default="isam2", help="isam2 (default) or batch")
    stream.add_argument("--rrd", nargs="?", const="", help=RRD_HELP)
    stream.add_argument("--connect", metavar="ADDRESS", help="a running rerun viewer or server "
                        "to log to as estimates are made (e.g. rerun+http://127.0.0.1:9876/proxy)")
    stream.set_defaults(run=_stream)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fgphys", description="Physics-aware trajectory estimation: the "
                     "whole trajectory of a thrown, bouncing ball from noisy observations.")
    parser.add_argument("--version", action="version", version=f"fgphys {fgphys.__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    demo = sub.add_parser("demo", help="every model side by side on the paper's 3D setting")
    demo.add_argument("--rrd", default="logs/demo.rrd", help="rerun log (default logs/demo.rrd)")
    demo.add_argument("--trials", type=int, default=10, help="seeded sequences (default 10)")
    demo.set_defaults(run=_demo)

    smooth = sub.add_parser("smooth", help="batch-smooth one observations CSV")
    smooth.add_argument("observations", help="OBS.csv")
    smooth.add_argument("--config", required=True, help="SCENE.toml")
    smooth.add_argument("--model", required=True, help=MODELS_HELP)
    smooth.add_argument("--out", required=True, help="EST.csv to write")
    smooth.add_argument("--rrd", nargs="?", const="", help=RRD_HELP)
    smooth.add_argument("--params-out", help="estimated physical parameters (JSON)")
    smooth.add_argument("--objects", help="N or auto: rows sharing a time are N objects' "
                        "detections or clutter (default [track] objects, else 1: "
                        "alternatives for one ball)")
    smooth.add_argument("--jobs", type=int, help="local processes a recording's segments "
                        "are solved on ([estimator] held_model; default: one per core; "
                        "not with --objects)")
    smooth.set_defaults(run=_smooth)

    _add_stream_parser(sub)

    track = sub.add_parser("track", help="estimate the ball's trajectory in a video")
    track.add_argument("video", help="VIDEO (any format OpenCV decodes)")
    track.add_argument("--config", required=True, help="SCENE.toml with [camera] and [track]")
    track.add_argument("--model", required=True, help=MODELS_HELP)
    track.add_argument("--out", required=True, help="EST.csv to write: frame,t,u,v, then x,y,...")
    track.add_argument("--rrd", nargs="?", const="", help=RRD_HELP)
    track.add_argument("--params-out", help="estimated physical parameters (JSON)")
    track.add_argument("--candidates-png", help="FILE.png: a contact sheet of what the detector "
                       "saw (candidates, the chosen one, the estimate) in the frames it rejected "
                       "and a spread of the others")
    track.set_defaults(run=_track)

    batch = sub.add_parser("smooth-batch", help="batch-smooth every *.csv of a folder, on "
                           "local processes or a Dask cluster")
    batch.add_argument("input_dir", help="INPUT_DIR: OBS.csv files (and <stem>.toml overrides)")
    batch.add_argument("--config", required=True, help="SCENE.toml shared by the files")
    batch.add_argument("--model", required=True, help="as for smooth")
    batch.add_argument("--out-dir", required=True, help="OUT: <stem>.est.csv and summary.csv")
    batch.add_argument("--jobs", type=int, help="local worker processes (default: one per core)")
    batch.add_argument("--scheduler", help="tcp://HOST:PORT of a running Dask scheduler")
    batch.set_defaults(run=_smooth_batch)

    inspect = sub.add_parser("inspect", help="summarise a rerun log (.rrd)")
    inspect.add_argument("rrd", help="FILE.rrd")
    inspect.set_defaults(run=_inspect)

    score = sub.add_parser("score", help="error statistics of an estimate against the truth")
    score.add_argument("estimate", help="EST.csv")
    score.add_argument("truth", help="TRUTH.csv (t and the same coordinates)")
    score.add_argument("--plot", help="FILE.png: the error over time (needs fgphys[figures])")
    score.set_defaults(run=_score)
    return parser


class Terminated(BaseException):
    """SIGTERM (a scheduler's or a supervisor's stop), raised where the process is, so that
    it ends as an interrupt does: its worker processes stopped, no output file written.
    A BaseException, as KeyboardInterrupt is, so that no `except Exception` takes it."""


def _terminated(signum, frame):
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    # only the main thread may set a handler; main() may run in a test's process
    handling = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if handling else None
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        return args.run(args)
    except (InputError, EstimationError) as exc:
        print(f"fgphys: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fgphys: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("fgphys: terminated", file=sys.stderr)
        return 143
    except BrokenPipeError:
        # the reader went away (`fgphys inspect log.rrd | head`): nothing more to say, and
        # Python's own flush at exit must not complain either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    finally:
        if handling:  # (None: a handler set outside Python, which cannot be put back)
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _demo(args) -> int:
    from fgphys.demo import DemoSettings, run_demo

    if args.trials < 1:
        raise InputError("--trials: must be at least 1")
    rrd = args.rrd
    if rrd == "logs/demo.rrd":
        Path("logs").mkdir(exist_ok=True)
    run_demo(rrd, DemoSettings(trials=args.trials))
    return 0


def _smooth(args) -> int:
    from fgphys.estimate.measurement import camera_names
    from fgphys.estimate.processes import checked_jobs, default_jobs
    from fgphys.estimate.smoother import smooth
    from fgphys.io.estimate_csv import write_estimate
    from fgphys.io.observations import read_observations
    from fgphys.io.scene import load_scene, parse_objects

    scene = load_scene(args.config)
    objects = scene.track.objects if args.objects is None else \
        parse_objects(args.objects, "--objects", "command line")
    if objects != 1:
        if args.jobs is not None:  # spawning costs more than the objects' smooths (measured)
            raise InputError("--jobs: a recording's segments; not with --objects")
        return _smooth_objects(args, scene, objects)
    _check_params_out(args, scene)
    check_output_path(args.out)
    rrd = _rrd_path(args)
    jobs = checked_jobs(args.jobs, default_jobs())
    obs = read_observations(args.observations, scene)
    # covariances: EST.csv's sd columns
    result = smooth(obs, scene, args.model, covariances=True, jobs=jobs)
    if rrd:
        from fgphys.rerun_log import RunLog

        with RunLog(rrd, scene.dim) as log:
            log.log_observations(obs, camera_names(scene))
            log.log_estimate(obs, result)
    write_estimate(args.out, result)
    _write_params(args, result, scene)
    _print_notes(result.notes)
    observed = int((result.inlier == result.inlier).sum())
    inliers = int((result.inlier == 1.0).sum())
    unit = "px" if obs.pixels else "m"
    noise = "" if result.obs_sigma != result.obs_sigma else f", sigma {result.obs_sigma:.4g} {unit}"
    sims = result.simulations_per_linearization
    # a simulator's count (an analytic model's Jacobians chain along its one rollout)
    sims = "" if sims is None or sims <= 1 else f", {sims:g} simulations per linearisation"
    print(f"{args.model}: {len(result.t_s)} times, {inliers} of {observed} observed times "
          f"inliers{noise}{sims}{_spin_note(result, scene)} -> {args.out}", file=sys.stderr)
    _print_breaks(result)
    _print_log(rrd)
    return 0


def _smooth_objects(args, scene, objects: int | None) -> int:
    """`smooth --objects N|auto`: the detections associated into objects, each smoothed."""
    from fgphys.estimate.objects import smooth_objects
    from fgphys.io.estimate_csv import write_objects_estimate
    from fgphys.io.observations import read_observations

    if args.params_out:
        raise InputError("--params-out: one object's parameters; not with --objects")
    check_output_path(args.out)
    rrd = _rrd_path(args)
    obs = read_observations(args.observations, scene)
    result = smooth_objects(obs, scene, args.model, objects, covariances=True)
    if rrd:
        from fgphys.rerun_log import RunLog

        with RunLog(rrd, scene.dim) as log:
            log.log_observations(obs)
            log.log_objects(obs, result)
    write_objects_estimate(args.out, result)
    for obj in result.objects:
        est = obj.estimate
        print(f"object {obj.id}: t {est.t_s[0]:.4g}-{est.t_s[-1]:.4g} s, "
              f"{int((est.inlier == 1.0).sum())} of {len(obj.rows)} detections inliers",
              file=sys.stderr)
        _print_notes(tuple(f"object {obj.id}: {note}" for note in est.notes))
    print(f"{args.model}: {len(result.objects)} objects, {len(result.clutter_rows)} detections "
          f"left as clutter -> {args.out}", file=sys.stderr)
    _print_log(rrd)
    return 0


def _one_object(scene, command: str, source) -> None:
    """Only `smooth` associates several objects: elsewhere `[track] objects` is refused, not
    ignored."""
    if scene.track.objects != 1:
        raise InputError(f"track.objects: fgphys {command} follows one ball; several "
                         "objects: fgphys smooth", str(source))


def _spin_note(result, scene) -> str:
    """For poses: the constant spin fitted and its noise level, in the pose cost's unit."""
    if result.q_world is None or result.rot_sigma is None:
        return ""
    import numpy as np

    turns = float(np.linalg.norm(result.w_world[0])) / (2.0 * np.pi)
    sigma = (f"{np.degrees(result.rot_sigma):.3g} deg" if scene.estimator.pose_cost == "geodesic"
             else f"{result.rot_sigma:.4g} m")
    return f", spin {turns:.4g} turns/s, orientation sigma {sigma}"


def _stream(args) -> int:
    from fgphys.io.observations import read_observations
    from fgphys.io.scene import load_scene
    from fgphys.rerun_log import optional_log
    from fgphys.stream import stream_live, stream_to_csv

    scene = load_scene(args.config)
    _one_object(scene, "stream", args.config)
    target = sys.stdout if args.out == "-" else args.out
    if target is not sys.stdout:
        check_output_path(args.out)
    rrd = _rrd_path(args)
    obs = None if args.observations == "-" else read_observations(args.observations, scene)
    with optional_log(rrd, scene.dim, connect=args.connect) as log:
        if obs is None:
            count, inliers = stream_live(sys.stdin, scene, args.model, args.lag, target,
                                         args.backend, log)
        else:
            count, inliers = stream_to_csv(obs, scene, args.model, args.lag, target,
                                           args.backend, log)
            if log:
                log.log_observations(obs)
    print(f"{args.model}: {count} times streamed with a {args.lag:g} s lag, {inliers} inliers "
          f"-> {args.out}", file=sys.stderr)
    _print_log(rrd)
    return 0


def _smooth_batch(args) -> int:
    """Exit status 0 when every file was smoothed (or already was), 1 when some failed
    (their errors are in the summary), 2 when the batch could not start."""
    from fgphys.batch import SUMMARY, smooth_batch
    from fgphys.progress import ProgressBar

    bar = ProgressBar("smooth-batch", min_items=1, unit=" files")
    failed = 0

    def progress(result, finished: int, total: int) -> None:
        nonlocal failed
        failed += result.status == "error"
        bar(finished, total, failed)

    try:
        summary = smooth_batch(args.input_dir, args.config, args.model, args.out_dir,
                               args.jobs, args.scheduler, progress=progress)
    finally:
        bar.close()
    print(f"fgphys smooth-batch: {summary.describe()} -> {Path(args.out_dir) / SUMMARY}",
          file=sys.stderr)
    return 1 if summary.count("error") else 0


def _inspect(args) -> int:
    from fgphys.io.inspect_log import format_summary, summarize

    print("\n".join(format_summary(args.rrd, summarize(args.rrd))))
    return 0


def _score(args) -> int:
    from fgphys.extras import require
    from fgphys.score import plot_error, score_files

    if args.plot is not None:
        require("figures", "--plot")
        check_output_path(args.plot)
    result = score_files(args.estimate, args.truth)
    print(f"{args.estimate} against {args.truth}: {result.summary()}")
    if args.plot is not None:
        plot_error(result, args.plot, f"{Path(args.estimate).name} against "
                                      f"{Path(args.truth).name}")
        print(f"plot: {args.plot}", file=sys.stderr)
    return 0


def _rrd_path(args) -> str | None:
    """--rrd FILE, or --rrd alone for logs/<stem of --out>.rrd (logs/ made if missing)."""
    if args.rrd is None:
        return None
    if args.rrd == "":
        Path("logs").mkdir(exist_ok=True)
        stem = "stream" if args.out == "-" else Path(args.out).stem
        return str(Path("logs") / (stem + ".rrd"))
    check_output_path(args.rrd)
    return args.rrd


def _track(args) -> int:
    from fgphys.io.estimate_csv import write_track_estimate
    from fgphys.io.scene import load_scene
    from fgphys.progress import ProgressBar
    from fgphys.video.track import check_track_scene, scale_estimated, track

    scene = load_scene(args.config)
    _one_object(scene, "track", args.config)
    check_track_scene(scene, args.config)
    if scale_estimated(scene, args.model):  # as track will: the scale is the scene's to find
        scene = replace(scene, estimator=replace(
            scene.estimator, estimate=(*scene.estimator.estimate, "px_per_m")))
    _check_params_out(args, scene)
    check_output_path(args.out)
    if args.candidates_png is not None:
        check_output_path(args.candidates_png)
    rrd = _rrd_path(args)
    bar = ProgressBar(f"{Path(args.video).name}: detecting")
    try:
        result = track(args.video, scene, args.model, progress=bar, covariances=True,
                       source=args.config)
    finally:
        bar.close()
    if rrd:
        from fgphys.rerun_log import RunLog

        with RunLog(rrd, scene.dim, focus=(args.model,)) as log:
            log.log_track(args.video, result)
    estimate = result.estimate
    write_track_estimate(args.out, range(result.detections.n_frames), result.uv_px,
                         result.sd_uv_px, estimate)
    if args.candidates_png is not None:
        from fgphys.video.contact_sheet import write_contact_sheet

        write_contact_sheet(args.candidates_png, args.video, result)
    _write_params(args, estimate, scene)
    _print_notes(result.notes + estimate.notes)
    detected = int((estimate.inlier == estimate.inlier).sum())
    inliers = int((estimate.inlier == 1.0).sum())
    px = 1.0 if result.camera is None else result.camera.px_per_m  # a planar camera's metres
    noise = ("" if estimate.obs_sigma != estimate.obs_sigma
             else f", sigma {estimate.obs_sigma * px:.3g} px")
    print(f"{args.model}: {result.detections.n_frames} frames, {detected} with a detection, "
          f"{inliers} inliers{noise} -> {args.out}", file=sys.stderr)
    if args.candidates_png is not None:
        print(f"what the detector saw: {args.candidates_png}", file=sys.stderr)
    _print_breaks(estimate)
    _print_log(rrd)
    return 0


def _print_notes(notes) -> None:
    for note in notes:
        print(f"fgphys: {note}", file=sys.stderr)


def _print_log(rrd: str | None) -> None:
    if rrd:
        print(f"rerun log: {rrd}  (open with: rerun {rrd})", file=sys.stderr)


def _print_breaks(result) -> None:
    for before, after in result.breaks:
        print(f"dynamics break between t = {before:.6g} and {after:.6g} s: the motion on each "
              "side is its own trajectory (an unmodelled impulse, or the model's mismatch "
              "growing beyond RANSAC's threshold)", file=sys.stderr)


def _check_params_out(args, scene) -> None:
    if args.params_out is None:
        return
    spec = MODELS.get(args.model)
    detects = spec is not None and spec.parametrisation == "global" and scene.estimator.detect
    if not scene.estimator.estimate and not detects:
        raise InputError("--params-out: the scene's [estimator] estimate names no parameters "
                         f"to estimate, and model '{args.model}' detects none", args.config)
    if args.model == "none":
        raise InputError("--params-out: model 'none' estimates no parameters")
    check_output_path(args.params_out)


def _write_params(args, result, scene) -> None:
    """PARAMS.json, if asked for: {"restitution": {"value": 0.74, "sigma": 0.01}, ...}; a
    vector parameter (floor_tilt, gravity_direction) has lists; sigma is null where GTSAM
    could not compute the marginals; {} where nothing was estimated or detected. The values
    are printed either way, those `[estimator] detect` found marked so."""
    if args.params_out is not None:
        import json

        from fgphys.io.atomic import write_text_atomic

        text = json.dumps({p.name: p.as_json() for p in result.parameters}, indent=2) + "\n"
        write_text_atomic(args.params_out, text)
    for p in result.parameters:
        sigma = "" if p.sigma is None else " +- " + ", ".join(f"{s:.3g}" for s in p.sigma)
        found = ("  (detected: the scene leaves it out; see [estimator] detect)"
                 if p.name in scene.estimator.detect and p.name not in scene.estimator.estimate
                 else "")
        print(f"{p.name} = {', '.join(f'{v:.4g}' for v in p.value)}{sigma} {p.unit}".rstrip()
              + found, file=sys.stderr)

"""3D table-tennis flights from the pixels of one calibrated camera (or two, unsynchronised),
on TT3D's benchmark (`shared/data/real/tt3d`: 69 real flights measured by a multi-camera rig,
their pixels in three calibrated views at 25 fps, with about 2 px of noise and without).
Only `t,u,v` and the camera are the input; the rig's `X,Y,Z` is the truth. The metric is
TT3D's: the mean Euclidean 3D error over a flight (at the views' sample times), averaged
over flights; a flight fails where that error exceeds 1 m or nothing comes out.

    PYTHONPATH=. python scripts/evaluate_tt3d.py --views side,oblique,back [--no-noise]
        [--flights 1-69] [--model bounce-global] [--jobs 2] [--two-cameras] [--out DIR]
        [--peer PATH/run_tt3d.py --peer-python PYTHON] [--calibrated]

With --calibrated, the ball's drag and the table's restitution are not TT3D's constants but
calibrated as a user would, once, from 3D: the spinning ball fitted to the rig's measurement
of other flights (every third sample, 60 Hz), the medians of their estimates. Two folds: the
odd flights are run with the constants of the even ones, and the even with the odd ones', so
no flight's own truth sets its constants. With --own-parameters (an oracle, not a method),
each flight is run with its own drag, restitution, friction and Magnus coefficient from the
same fit to its own 3D, held: what the model could do given the physics of every flight.

With --peer, TT3D's own reconstruction runs beside, on the same flights and pixels: its
published code (cogsys-tuebingen/tt3d, casadi) in its own environment, through a runner
that writes `flight,mean_error_m,failed,seconds` per flight (OUTDIR/VIEW.csv); its
summary is printed under ours, with the ratio of the two per flight.
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from factors.projection import PinholeCamera
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import CameraSettings, Scene
from fgphys.io.settings import EstimatorSettings

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "tt3d"
VIEWS = ("side", "oblique", "back")
FAIL_M = 1.0
CLOCK_OFFSET_S = 0.013  # the second camera's clock, in the two-camera case
PIXEL_NOISE = 2.0
# What a user knows of a table-tennis ball and its table, not from these flights: the
# table's top is the floor (z = 0) and the 40 mm, 2.7 g ball's centre bounces at 20 mm; a
# thin shell (I = 2/3 m r^2); drag, Magnus coefficient, restitution and friction as the peer
# TT3D's reconstruction takes them (its constants.py: KD/M, KM/M, COR, MU), the spin found
# with the trajectory.
# Per flight, the restitution of this table and the Magnus coefficient of this ball (both vary
# from flight to flight), with priors a user would give: the restitution within 0.1 of the
# configured value, Magnus within a third. Drag is held: from one camera a ball slowed by
# drag and one farther off that is not draw nearly the same pixels.
ESTIMATE = ("restitution", "magnus")
PRIOR_SIGMA = (("restitution", 0.1), ("magnus", 0.0006))
BALL = dict(radius=0.02, mass=0.0027, inertia=2.0 / 3.0, drag=3.8e-4 / 0.0027,
            magnus=4.86e-6 / 0.0027, restitution=0.85, friction=0.3)
# --calibrated: what is the same for every flight (this ball's drag, this table's
# restitution), from the rig's 3D at every CALIBRATION_STRIDE-th sample, all the spinning
# ball's parameters free so that the two are not made to stand in for the others
CALIBRATED = ("drag", "restitution")
CALIBRATION_ESTIMATE = ("spin", "drag", "restitution", "friction", "magnus")
CALIBRATION_STRIDE = 3
CALIBRATION_SIGMA_M = 0.003  # the rig's own noise
ALL_FLIGHTS = "1-69"
OWN_PARAMETERS = ("drag", "restitution", "friction", "magnus")  # --own-parameters holds these


@dataclass(frozen=True)
class Flight:
    name: str
    t_s: np.ndarray
    uv_px: np.ndarray
    p_true: np.ndarray


def read_yaml_camera(path: Path, name: str | None = None) -> CameraSettings:
    values = {}
    for line in path.read_text().splitlines():
        key, _, value = line.partition(":")
        values[key.strip()] = value.strip()
    vector = lambda text: tuple(float(x) for x in text.strip("[]").split(","))
    w, h = int(values["w"]), int(values["h"])
    return CameraSettings("pinhole", name=name, image_size=(w, h), fx_px=float(values["f"]),
                          fy_px=float(values["f"]), principal_px=(w / 2.0, h / 2.0),
                          rvec=vector(values["rvec"]), tvec=vector(values["tvec"]))


def read_flight(view_dir: Path, name: str) -> Flight:
    rows = list(csv.DictReader(open(view_dir / f"{name}.csv")))
    column = lambda *keys: np.array([[float(r[k]) for k in keys] for r in rows])
    return Flight(name, column("Timestamp")[:, 0], column("u", "v"), column("X", "Y", "Z"))


def scene_for(cameras: tuple[CameraSettings, ...], settings: EstimatorSettings) -> Scene:
    if len(cameras) == 1:
        return Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, camera=cameras[0],
                     estimator=settings, **BALL)
    return Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, cameras=cameras,
                 estimator=settings, **BALL)


def mean_error(result, t_s: np.ndarray, p_true: np.ndarray) -> float:
    """The mean 3D error at the truth's times (the estimate interpolated between its own)."""
    estimate = np.column_stack([np.interp(t_s, result.t_s, result.p_world[:, i]) for i in range(3)])
    return float(np.mean(np.linalg.norm(estimate - p_true, axis=1)))


def run_one(job) -> tuple[str, float, float]:
    """(flight, mean error or inf, seconds) of one monocular or fused run."""
    name, observations, scene, model, t_true, p_true = job
    started = time.perf_counter()
    try:
        result = smooth(observations, scene, model)
        error = mean_error(result, t_true, p_true)
    except (InputError, EstimationError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        error = float("inf")
    return name, error, time.perf_counter() - started


def monocular_jobs(view: str, noise: bool, flights, scene: Scene, model: str):
    folder = DATA / (view if noise else f"{view}_no_noise")
    for name in flights:
        flight = read_flight(folder, name)
        obs = Observations(flight.t_s, None, np.ones(len(flight.t_s)), uv_px=flight.uv_px,
                           camera=np.zeros(len(flight.t_s), dtype=np.int64))
        yield name, obs, scene, model, flight.t_s, flight.p_true


def two_camera_jobs(flights, cameras, settings, model, seed: int = 0):
    """The rig's 180 Hz truth projected into side and oblique at 25 fps, the oblique clock
    CLOCK_OFFSET_S late, 2 px of noise: each camera alone, and both fused."""
    rng = np.random.default_rng(seed)
    pinholes = [PinholeCamera(c.fx_px, c.fy_px, *c.principal_px, c.rvec, c.tvec, (), c.image_size)
                for c in cameras]
    for name in flights:
        gt = np.loadtxt(DATA / "3D_gt" / f"{name}.csv", delimiter=",", skiprows=1)
        t_gt = gt[:, 0] - gt[0, 0]
        per_camera = []
        for i, camera in enumerate(pinholes):
            t = np.arange(t_gt[0] + i * CLOCK_OFFSET_S, t_gt[-1], 0.04)
            p = np.column_stack([np.interp(t, t_gt, gt[:, 1 + a]) for a in range(3)])
            uv = camera.project(p) + rng.normal(0.0, PIXEL_NOISE, (len(t), 2))
            per_camera.append((t, uv, p))
        t_true = np.concatenate([t for t, _, _ in per_camera])
        p_true = np.concatenate([p for _, _, p in per_camera])
        for i, (t, uv, p) in enumerate(per_camera):
            obs = Observations(t, None, np.ones(len(t)), uv_px=uv,
                               camera=np.zeros(len(t), dtype=np.int64))
            yield f"{name}:{cameras[i].name}", obs, scene_for((cameras[i],), settings), model, t, p
        order = np.argsort(t_true, kind="stable")
        which = np.concatenate([np.full(len(t), i) for i, (t, _, _) in enumerate(per_camera)])
        obs = Observations(t_true[order], None, np.ones(len(order)),
                           uv_px=np.concatenate([uv for _, uv, _ in per_camera])[order],
                           camera=which[order].astype(np.int64))
        yield f"{name}:both", obs, scene_for(tuple(cameras), settings), model, t_true[order], \
            p_true[order]


def calibration_fit(name: str) -> dict[str, float]:
    """The spinning ball's parameters fitted to the rig's 3D measurement of one flight ({}
    where the fit fails)."""
    gt = np.loadtxt(DATA / "3D_gt" / f"{name}.csv", delimiter=",", skiprows=1)[::CALIBRATION_STRIDE]
    settings = EstimatorSettings(estimate=CALIBRATION_ESTIMATE, obs_sigma=CALIBRATION_SIGMA_M)
    scene = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, estimator=settings, **BALL)
    t_s = gt[:, 0] - gt[0, 0]
    try:
        result = smooth(Observations(t_s, gt[:, 1:4], np.ones(len(t_s))), scene, "bounce-global")
    except (InputError, EstimationError):
        return {}
    return {q.name: q.value[0] for q in result.parameters if len(q.value) == 1}


def calibrations(pool) -> dict[int, dict[str, float]]:
    """Per parity of a flight's number, the constants calibrated on the other parity's
    flights (medians of their fits)."""
    names = flight_names(ALL_FLIGHTS)
    fits = dict(zip(names, pool.map(calibration_fit, names)))
    out = {}
    for parity in (0, 1):
        others = [f for n, f in fits.items() if int(n) % 2 != parity and f]
        out[parity] = {k: float(np.median([f[k] for f in others])) for k in CALIBRATED}
    return out


def calibrated_jobs(jobs, calibrated: dict[int, dict[str, float]]):
    """Each flight's job with its fold's constants in its scene."""
    for name, obs, scene, model, t_s, p_true in jobs:
        yield name, obs, replace(scene, **calibrated[int(name.split(":")[0]) % 2]), model, t_s, p_true


def own_parameter_jobs(jobs, own: dict[str, dict[str, float]]):
    """The oracle: each flight's job with its own fitted parameters (`own`, by flight), held."""
    for name, obs, scene, model, t_s, p_true in jobs:
        values = {k: v for k, v in own[name.split(":")[0]].items() if k in OWN_PARAMETERS}
        held = replace(scene.estimator, estimate=tuple(
            k for k in scene.estimator.estimate if k not in values))
        yield name, obs, replace(scene, estimator=held, **values), model, t_s, p_true


def summary(errors: dict[str, float]) -> str:
    e = np.array(list(errors.values()))
    ok = e[np.isfinite(e) & (e <= FAIL_M)]
    failures = len(e) - len(ok)
    return (f"mean {100 * np.mean(ok):.1f} cm, median {100 * np.median(ok):.1f} cm, worst "
            f"{100 * np.max(ok):.1f} cm, failures {failures} of {len(e)}")


def run_peer(runner: Path, python: str, view: str, noise: bool, flights: str) -> dict[str, float]:
    """TT3D on one view: {flight: mean error, inf where it failed}."""
    outdir = Path(tempfile.mkdtemp(prefix="tt3d-"))
    command = [python, str(runner), "--view", view, "--flights", flights, "--outdir", str(outdir),
               "--no-gt-times"] + ([] if noise else ["--no-noise"])
    subprocess.run(command, check=True, capture_output=True)
    rows = csv.DictReader(open(outdir / f"{view}{'' if noise else '_no_noise'}.csv"))
    return {r["flight"]: (float("inf") if r["failed"] == "1" or not r["mean_error_m"]
                          else float(r["mean_error_m"])) for r in rows}


def flight_names(text: str) -> list[str]:
    first, _, last = text.partition("-")
    return [f"{k:03d}" for k in range(int(first), int(last or first) + 1)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", default="side,oblique,back")
    parser.add_argument("--no-noise", action="store_true", help="the *_no_noise pixels")
    parser.add_argument("--flights", default="1-69")
    parser.add_argument("--model", default="bounce-local")
    parser.add_argument("--estimate", default=",".join(ESTIMATE),
                        help="parameters to estimate per flight ('' for none)")
    parser.add_argument("--detect", default="drag,floor_tilt",
                        help="what the global model may find the scene has wrong ('' for nothing)")
    parser.add_argument("--prior", default=",".join(f"{k}={v}" for k, v in PRIOR_SIGMA),
                        help="prior sigmas, e.g. drag=0.02,restitution=0.1")
    parser.add_argument("--ball", default="", help="ball constants to change, e.g. restitution=0.9")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--two-cameras", action="store_true")
    parser.add_argument("--out", help="folder for per-flight CSVs")
    parser.add_argument("--peer", type=Path, help="TT3D's runner (run_tt3d.py), run beside")
    parser.add_argument("--peer-python", default=sys.executable, help="the runner's Python")
    parser.add_argument("--calibrated", action="store_true",
                        help="drag and restitution calibrated from other flights' 3D (two folds)")
    parser.add_argument("--own-parameters", action="store_true",
                        help="an oracle: each flight's own parameters from its own 3D, held")
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        print(f"evaluate_tt3d: {DATA} is not here", file=sys.stderr)
        return 2
    flights = flight_names(args.flights)
    for item in filter(None, args.ball.split(",")):
        key, _, value = item.partition("=")
        BALL[key] = float(value)
    settings = EstimatorSettings(estimate=tuple(p for p in args.estimate.split(",") if p),
                                 detect=tuple(p for p in args.detect.split(",") if p),
                                 prior_sigma=tuple((k, float(v)) for k, _, v in
                                                   (i.partition("=") for i in args.prior.split(",") if i)))
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    if args.two_cameras:
        cameras = tuple(read_yaml_camera(DATA / f"{v}.yaml", v) for v in ("side", "oblique"))
        tables = {"two cameras": list(two_camera_jobs(flights, cameras, settings, args.model))}
    else:
        tables = {}
        for view in args.views.split(","):
            scene = scene_for((read_yaml_camera(DATA / f"{view}.yaml"),), settings)
            tables[view] = list(monocular_jobs(view, not args.no_noise, flights, scene,
                                               args.model))
    context = multiprocessing.get_context("spawn")
    if args.calibrated:
        with context.Pool(args.jobs) as pool:
            calibrated = calibrations(pool)
        for parity, values in calibrated.items():
            print(f"{'even' if parity == 0 else 'odd'} flights run with "
                  + ", ".join(f"{k} {v:.4g}" for k, v in values.items()))
        tables = {label: list(calibrated_jobs(jobs, calibrated)) for label, jobs in tables.items()}
    if args.own_parameters:
        with context.Pool(args.jobs) as pool:
            own = dict(zip(flights, pool.map(calibration_fit, flights)))
        tables = {label: list(own_parameter_jobs(jobs, own)) for label, jobs in tables.items()}
    for label, jobs in tables.items():
        with context.Pool(args.jobs) as pool:
            results = pool.map(run_one, jobs)
        errors = {name: error for name, error, _ in results}
        seconds = sum(s for _, _, s in results)
        if args.two_cameras:
            for suffix in ("side", "oblique", "both"):
                part = {k: v for k, v in errors.items() if k.endswith(":" + suffix)}
                print(f"{label} {suffix:8s} {summary(part)}")
            both = np.array([errors[f"{n}:both"] for n in flights])
            alone = np.minimum([errors[f"{n}:side"] for n in flights],
                               [errors[f"{n}:oblique"] for n in flights])
            print(f"fused below either camera alone on {int(np.sum(both < alone))} of {len(flights)}")
        else:
            print(f"{label:8s} {'no noise' if args.no_noise else 'noisy'} {args.model}: "
                  f"{summary(errors)}  ({seconds / len(results):.1f} s a flight)")
            if args.peer:
                peer = run_peer(args.peer, args.peer_python, label, not args.no_noise, args.flights)
                both = [n for n in flights if np.isfinite(peer[n]) and np.isfinite(errors[n])]
                ratio = np.median([errors[n] / peer[n] for n in both])
                print(f"{label:8s} {'no noise' if args.no_noise else 'noisy'} TT3D: "
                      f"{summary(peer)}  (fgphys / TT3D per flight: median {ratio:.2f})")
        if out:
            with open(out / f"{label.replace(' ', '_')}.csv", "w") as handle:
                handle.write("flight,mean_error_m,seconds\n")
                for name, error, s in results:
                    handle.write(f"{name},{error!r},{s:.2f}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

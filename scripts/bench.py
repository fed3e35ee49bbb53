"""The benchmark: fgphys's speed as ratios against references run in the same process (so
that the machine's speed cancels out), each with the accuracy of the run beside it.

    python scripts/bench.py [--quick] [--json OUT.json]

Keys (also printed as a table):
- batch_speed_vs_scipy: scipy.optimize.least_squares on the same cost (vectorised numpy
  residuals, analytic sparse Jacobian) over fgphys's solve of it; 3D bounce-local, 300
  states, the same start (the smoother's seed), inliers and noise levels, no robust kernel
  (scipy's losses act per residual component, GTSAM's on each observation's norm); the
  fastest of several runs of each, taken in turn.
- batch_scaling_10x: the whole fgphys batch (RANSAC, refinement, noise estimation) at 3000
  states over the same at 300 (timed before and after the long run, the mean taken).
- bullet_efficiency: the time raw pybullet (reset + the same substeps + read in a tight loop
  on the same client, measured right after each run) would take for the estimator's frame
  simulations, over the estimator's time (bullet-global and bullet-local, whole smooth).
- stream_step_ms_p50, _p95, _p99, _max: every fixed-lag step (seeds, bounces, re-solves
  included), bounce-local, 30 Hz, 0.5 s lag; stream_wall_ms_per_step: a whole `fgphys
  stream` run of the same observations minus `fgphys smooth --model none` of them (the same
  file read and written), per step, to set beside the p50.
- global_sims_per_linearization: bullet-global's simulations per linearisation.
- monocular_flight_over_points: one table-tennis flight (15 frames at 25 fps, a bounce, a
  spinning ball with drag estimated) smoothed from the pixels of one calibrated camera
  (2 px noise), over the same flight smoothed from 3D points (5 mm), bounce-global, the
  fastest of several runs of each.
- recording_scaling_2x: the real hand-throws recording (21 s at 300 Hz, cut into flight,
  floor and held segments by `held_model`) twice over, end to end, over it once (2:
  linear), the single run timed before and after the double, all on one process;
  recording_whole_s, its time; recording_processes_s, the same on one process per core (as
  `fgphys smooth` runs it), and recording_processes_speedup, the one over the other.
- juggling_5_balls_s: the juggling robot's 8 s (fgphys.study.juggling: five balls, 60 Hz,
  clutter) associated and smoothed, model cv, end to end (the issue's target: under 30 s);
  juggling_vs_known_ids: that over smoothing the same objects with their true detections
  (the fastest of three runs of each, taken in turn).
- detect_fps_640x480: colour-histogram detection on one core, frames per second, beside a
  plain cvtColor + calcBackProject loop over the same frames.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.optimize
import scipy.sparse

from factors.bullet import BulletSimulator
from fgphys.estimate import graph as graphs
from fgphys.estimate import models
from fgphys.estimate.fixed_lag import FixedLagSmoother
from fgphys.estimate.models import make_model
from fgphys.estimate.noise import initial_noise
from fgphys.estimate.problem import Problem, Start
from fgphys.estimate.ransac import ransac
from fgphys.estimate.seeding import refined_seed
from fgphys.estimate.smoother import smooth
from fgphys.estimate.solve import solve
from fgphys.io.observations import Observations
from fgphys.io.scene import CameraSettings, Scene
from fgphys.io.settings import EstimatorSettings
from fgphys.estimate.measurement import pinhole_camera
from fgphys.study.metrics import rms
from fgphys.study.synthetic import observe, paper_3d_scene, paper_3d_start, simulate

SIGMA_M = 0.02
RAW_CALLS = 10000  # the raw rate's tight loop, per run
RATE_HZ = 30.0


def bouncing_case(n: int, seed: int = 0):
    """n frames at 30 Hz of an elastic ball bouncing on (no rest: the same regime at any
    length), 2 cm noise, 5% outliers."""
    scene = paper_3d_scene(restitution=1.0)
    t_s = np.arange(n) / RATE_HZ
    truth = simulate(scene, [0.0, 0.0, 3.0], [0.3, 0.1, 4.0], t_s)
    obs, _ = observe(truth, np.random.default_rng(seed), SIGMA_M, 0.05)
    return scene, truth, obs


# -- batch against scipy -------------------------------------------------------------------
def _same_problem(scene, obs):
    """The smoother's own start for its refinement: RANSAC's inliers and the refitted seed,
    the noise levels it begins with."""
    problem = Problem.of(obs, make_model("bounce-local", scene), scene.estimator)
    seed = ransac(problem)
    rows = np.flatnonzero(seed.inlier_rows)
    noise = initial_noise(problem, rows, seed.threshold)
    start = refined_seed(problem, Start(seed.states, rows, noise))
    return problem, Start(start, rows, noise)


def _fgphys_solve(scene, obs, same):
    problem, start = same
    problem = dataclasses.replace(problem, settings=dataclasses.replace(problem.settings,
                                                                        kernel="none"))
    began = time.perf_counter()
    fit = solve(problem, start)
    return time.perf_counter() - began, fit.states, fit.costs[-1]


def _scipy_solve(obs, same):
    """least_squares on the same cost: whitened observation residuals of the inliers and
    whitened dynamics residuals R (f(x_k) - x_k+1), f vectorised over the free-flight steps
    (one affine map at a fixed rate) and per step through contacts."""
    problem, begin = same
    model, times, row_time = problem.model, problem.times, problem.row_time
    rows, noise, start = begin.rows, begin.noise, begin.states
    dyn = model.dynamics
    d, n = dyn.dim, dyn.state_dim
    T = len(times)
    dt = float(np.median(np.diff(times)))
    assert np.allclose(np.diff(times), dt)
    R = graphs.DynamicsNoise(dyn, noise.sigma, noise.q).noise_model(dt).R()
    A, b = dyn._flight.affine_at(np.zeros(n), dt)
    k_obs = row_time[rows]
    z = obs.p_world[rows]
    w = np.sqrt(obs.score[rows])[:, None] / noise.sigma
    contact_height, up = dyn.contact_height, dyn.up

    def steps(x):
        """f(x_k) and, for the contact steps, their Jacobians."""
        h0 = x[:-1, :d] @ up
        vn = x[:-1, d:] @ up
        h1 = h0 + vn * dt - 0.5 * dyn.g_norm * dt * dt
        free = np.minimum(h0, h1) > contact_height
        pred = x[:-1] @ A.T + b
        jac = {}
        for k in np.flatnonzero(~free):
            pred[k], jac[k] = dyn.step_and_jacobian(x[k], dt)
        return pred, jac

    def residuals(flat):
        x = flat.reshape(T, n)
        pred, _ = steps(x)
        r_obs = (w * (x[k_obs, :d] - z)).ravel()
        r_dyn = ((pred - x[1:]) @ R.T).ravel()
        return np.concatenate([r_obs, r_dyn])

    obs_rows = np.arange(len(rows) * d)
    obs_cols = (k_obs[:, None] * n + np.arange(d)).ravel()
    obs_vals = np.repeat(w[:, 0], d)

    def jacobian(flat):
        x = flat.reshape(T, n)
        _, contact = steps(x)
        RA = np.broadcast_to(R @ A, (T - 1, n, n)).copy()
        for k, jac in contact.items():
            RA[k] = R @ jac
        base = len(rows) * d
        ks = np.arange(T - 1)
        row = base + ks[:, None, None] * n + np.arange(n)[None, :, None]
        col_i = ks[:, None, None] * n + np.arange(n)[None, None, :]
        rows_all = np.concatenate([obs_rows, np.broadcast_to(row, RA.shape).ravel(),
                                   np.broadcast_to(row, RA.shape).ravel()])
        cols_all = np.concatenate([obs_cols, np.broadcast_to(col_i, RA.shape).ravel(),
                                   np.broadcast_to(col_i + n, RA.shape).ravel()])
        vals_all = np.concatenate([obs_vals, RA.ravel(), np.broadcast_to(-R, RA.shape).ravel()])
        return scipy.sparse.csr_matrix((vals_all, (rows_all, cols_all)),
                                       shape=(base + (T - 1) * n, T * n))

    began = time.perf_counter()
    result = scipy.optimize.least_squares(residuals, np.asarray(start, float).ravel(), jac=jacobian,
                                          method="trf", tr_solver="lsmr", x_scale="jac",
                                          ftol=1e-10, xtol=1e-10, gtol=1e-10)
    seconds = time.perf_counter() - began
    return seconds, result.x.reshape(T, n), result.cost


def batch_vs_scipy(repeats: int):
    """The fastest of `repeats` runs of each, taken in turn (one of ours, one of scipy's):
    this machine's speed drifts over seconds, which runs taken in two blocks would book
    against one of them."""
    scene, truth, obs = bouncing_case(300)
    problem = _same_problem(scene, obs)
    runs = [(_fgphys_solve(scene, obs, problem), _scipy_solve(obs, problem)) for _ in range(repeats)]
    ours = min((r[0] for r in runs), key=lambda r: r[0])
    theirs = min((r[1] for r in runs), key=lambda r: r[0])
    return {
        "batch_speed_vs_scipy": theirs[0] / ours[0],
        "batch_300_solve_s": ours[0], "scipy_300_solve_s": theirs[0],
        "batch_300_solve_cost": ours[2], "scipy_300_solve_cost": theirs[2],
        "batch_300_solve_rms_m": rms(ours[1][:, :3], truth.p_world),
        "scipy_300_solve_rms_m": rms(theirs[1][:, :3], truth.p_world),
    }


def batch_scaling():
    """The 300-state batch timed before and after the 3000-state one, their mean taken:
    a drift of the machine's speed during the long run then cancels to first order."""
    out = {}
    seconds = {300: [], 3000: []}
    for n in (300, 3000, 300):
        scene, truth, obs = bouncing_case(n)
        began = time.perf_counter()
        result = smooth(obs, scene, "bounce-local")
        seconds[n].append(time.perf_counter() - began)
        out[f"batch_{n}_rms_m"] = rms(result.p_world, truth.p_world)
    out["batch_300_s"] = float(np.mean(seconds[300]))
    out["batch_3000_s"] = seconds[3000][0]
    out["batch_scaling_10x"] = out["batch_3000_s"] / out["batch_300_s"]
    return out


# -- the simulator in the estimator against raw pybullet --------------------------------
class _Counting:
    """Wraps a simulator's one-frame simulation to count calls and substeps."""

    def __init__(self, simulator: BulletSimulator):
        self.calls = 0
        self.inner = simulator._simulate
        simulator._simulate = self

    def __call__(self, p3, v3, dt, n):
        self.calls += 1
        return self.inner(p3, v3, dt, n)


def _raw_rate(simulator: BulletSimulator, substeps_per_call: float, calls: int) -> float:
    """reset + k steps + read per call, in a tight loop on the same client: calls/s."""
    pb, c, ball = simulator._pb, simulator._client, simulator._ball
    k = max(1, int(round(substeps_per_call)))
    began = time.perf_counter()
    for i in range(calls):
        pb.resetBasePositionAndOrientation(ball, [0.0, 0.0, 3.0 + 1e-3 * (i % 7)],
                                           [0.0, 0.0, 0.0, 1.0], physicsClientId=c)
        pb.resetBaseVelocity(ball, [1.0, 0.0, 0.5], [0.0, 0.0, 0.0], physicsClientId=c)
        for _ in range(k):
            pb.stepSimulation(physicsClientId=c)
        pb.getBasePositionAndOrientation(ball, physicsClientId=c)
        pb.getBaseVelocity(ball, physicsClientId=c)
    return calls / (time.perf_counter() - began) * (substeps_per_call / k)


def bullet_efficiency(seeds: int):
    """Per model, the time raw pybullet would take for the estimator's frame simulations
    over the estimator's time. The raw rate is measured right after each run, with that
    run's substeps per call: this machine's speed was seen to drift by 3x between runs
    minutes apart, which a single reference run would book against the estimator."""
    out = {}
    scene = paper_3d_scene()
    ratios = []
    for name in ("bullet-global", "bullet-local"):
        calls = seconds = raw_seconds = 0.0
        errors, sims = [], []
        for seed in range(seeds):
            rng = np.random.default_rng(5000 + seed)
            p0, v0 = paper_3d_start(rng)
            truth = simulate(scene, p0, v0, np.arange(30) * 0.1)
            obs, _ = observe(truth, rng, 0.1, 0.1)
            # the model smooth() builds, counted: patch the registry's builder for this run
            made = []
            original = models.MODELS[name]

            def counted(scene_, name_, build=original.build, made=made):
                dyn = build(scene_, name_)
                made.append((dyn, _Counting(dyn.simulator)))
                return dyn

            models.MODELS[name] = dataclasses.replace(original, build=counted)
            try:
                began = time.perf_counter()
                result = smooth(obs, scene, name)
                run_seconds = time.perf_counter() - began
            finally:
                models.MODELS[name] = original
            run_calls = sum(counter.calls for _, counter in made)
            run_substeps = sum(dyn.simulator.substeps for dyn, _ in made)
            raw = _raw_rate(made[0][0].simulator, run_substeps / run_calls, RAW_CALLS)
            calls += run_calls
            seconds += run_seconds
            raw_seconds += run_calls / raw
            errors.append(rms(result.p_world, truth.p_world))
            if result.simulations_per_linearization is not None:
                sims.append(result.simulations_per_linearization)
        ratio = raw_seconds / seconds
        ratios.append(ratio)
        key = name.replace("-", "_")
        out[f"{key}_frames_per_s"] = calls / seconds
        out[f"{key}_raw_frames_per_s"] = calls / raw_seconds
        out[f"{key}_efficiency"] = ratio
        out[f"{key}_rms_m"] = float(np.sqrt(np.mean(np.square(errors))))
        out[f"{key}_s_per_run"] = seconds / seeds
        if sims:
            out["global_sims_per_linearization"] = float(np.mean(sims))
    out["bullet_efficiency"] = min(ratios)
    return out


def stream_steps(steps: int):
    """Every step of a stream (the seeds, bounces and re-solves included), and the whole
    `fgphys stream` run of the same observations against `smooth --model none` of them
    (reading and writing the same file), per step."""
    scene, truth, obs = bouncing_case(steps, seed=1)
    smoother = FixedLagSmoother(scene, "bounce-local", 0.5)
    step_ms, estimates = [], []
    for t, z in zip(obs.t_s, obs.p_world):
        began = time.perf_counter()
        estimates.append(smoother.add(t, z[None]).p_world)
        step_ms.append(1000.0 * (time.perf_counter() - began))
    step_ms = np.array(step_ms)
    p = np.array(estimates)
    ok = ~np.isnan(p[:, 0])
    return {"stream_step_ms_p50": float(np.median(step_ms)),
            "stream_step_ms_p95": float(np.percentile(step_ms, 95)),
            "stream_step_ms_p99": float(np.percentile(step_ms, 99)),
            "stream_step_ms_max": float(np.max(step_ms)),
            "stream_wall_ms_per_step": _stream_wall_ms_per_step(scene, obs),
            "stream_causal_rms_m": rms(p[ok], truth.p_world[ok])}


def _stream_wall_ms_per_step(scene: Scene, obs: Observations) -> float:
    from fgphys.cli import main as cli
    from fgphys.io.observations import write_observations

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        write_observations(folder / "obs.csv", obs)
        (folder / "scene.toml").write_text(
            f"[world]\ngravity = {list(scene.gravity)}\nfloor_height = {scene.floor_height}\n"
            f"[ball]\nradius = {scene.radius}\nrestitution = {scene.restitution}\n")
        common = [str(folder / "obs.csv"), "--config", str(folder / "scene.toml")]
        seconds = {}
        for name, args in (("none", ["smooth", *common, "--model", "none"]),
                           ("stream", ["stream", *common, "--model", "bounce-local",
                                       "--lag", "0.5"])):
            began = time.perf_counter()
            with contextlib.redirect_stderr(io.StringIO()):
                cli([*args, "--out", str(folder / f"{name}.csv")])
            seconds[name] = time.perf_counter() - began
    return 1000.0 * (seconds["stream"] - seconds["none"]) / len(np.unique(obs.t_s))


def monocular_flight(repeats: int):
    # TT3D's side camera and a table-tennis ball (scripts/evaluate_tt3d.py)
    camera = CameraSettings("pinhole", image_size=(1280, 720), fx_px=1283.447, fy_px=1283.447,
                            principal_px=(640.0, 360.0), rvec=(1.3574336, -1.3784685, 1.1363020),
                            tvec=(-0.0296657, 0.3765063, 4.4970121))
    scene = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.02, mass=0.0027,
                  inertia=2.0 / 3.0, drag=0.1407, magnus=0.0018, restitution=0.85,
                  friction=0.3, camera=camera, estimator=EstimatorSettings(estimate=("drag",)))
    ball = make_model("bounce-global", scene).dynamics
    t_s = np.arange(15) * 0.04
    states = [np.array([0.0, 1.4, 0.3, 0.2, -6.0, 0.8, 150.0, 0.0, 0.0])]  # topspin
    for dt in np.diff(t_s):
        states.append(ball.step(states[-1], float(dt)))
    p_true = np.array(states)[:, :3]
    rng = np.random.default_rng(0)
    uv = pinhole_camera(camera).project(p_true) + rng.normal(0.0, 2.0, (15, 2))
    pixels = Observations(t_s, None, np.ones(15), uv_px=uv, camera=np.zeros(15, dtype=np.int64))
    points = Observations(t_s, p_true + rng.normal(0.0, 0.005, (15, 3)), np.ones(15))
    runs = {"pixels": [], "points": []}
    errors = {}
    for _ in range(repeats):
        for name, obs in (("pixels", pixels), ("points", points)):
            started = time.perf_counter()
            result = smooth(obs, scene, "bounce-global")
            runs[name].append(time.perf_counter() - started)
            errors[name] = rms(result.p_world, p_true)
    return {"monocular_flight_over_points": min(runs["pixels"]) / min(runs["points"]),
            "monocular_flight_s": min(runs["pixels"]), "points_flight_s": min(runs["points"]),
            "monocular_flight_rms_m": errors["pixels"], "points_flight_rms_m": errors["points"]}


def recording_scaling():
    """The real hand-throws recording (6,282 frames at 300 Hz, cut into segments by
    `held_model`) twice over, end to end a second apart, over it once (timed before and
    after the double)."""
    from fgphys.estimate.processes import default_jobs
    from fgphys.io.observations import read_observations
    from fgphys.io.scene import load_scene

    root = Path(__file__).resolve().parents[1]
    data = root.parent / "shared" / "data" / "real" / "mocap-hand-throws.csv"
    if not data.exists():
        return {"recording_scaling_2x": None}
    scene = load_scene(root / "examples" / "mocap-hand-throws.toml")
    once = read_observations(data, scene)
    shift = once.t_s[-1] - once.t_s[0] + 1.0
    twice = Observations(t_s=np.concatenate([once.t_s, once.t_s + shift]),
                         p_world=np.concatenate([once.p_world, once.p_world]),
                         score=np.concatenate([once.score, once.score]))

    def timed(o):
        start = time.perf_counter()
        result = smooth(o, scene, "bounce-local")
        return time.perf_counter() - start, result

    before, result = timed(once)
    twice_s, _ = timed(twice)
    after, _ = timed(once)
    once_s = 0.5 * (before + after)
    jobs = default_jobs()
    start = time.perf_counter()
    smooth(once, scene, "bounce-local", jobs=jobs)
    spread_s = time.perf_counter() - start
    return {"recording_scaling_2x": twice_s / once_s, "recording_whole_s": once_s,
            "recording_segments": len(result.segments), "recording_processes": jobs,
            "recording_processes_s": spread_s, "recording_processes_speedup": once_s / spread_s}


def juggling():
    """Several objects: the juggling study's detections associated and smoothed, over the
    same objects smoothed from their true detections (the association's cost)."""
    from fgphys.estimate.objects import smooth_objects
    from fgphys.io.scene import load_scene
    from fgphys.study.juggling import DEFAULT_CSV, load_markers, observations, stitch

    if not DEFAULT_CSV.exists():
        return {"juggling_5_balls_s": None}
    scene = load_scene(Path(__file__).resolve().parents[1] / "examples" / "juggling.toml")
    frame, p = load_markers()
    obs = observations(stitch(frame, p), frame, p, seed=0)
    detections = Observations(obs.t_s, obs.p_world, np.ones(len(obs.t_s)))
    known = [Observations(obs.t_s[rows], obs.p_world[rows], np.ones(len(rows)))
             for rows in (np.flatnonzero(obs.truth_id == b) for b in range(obs.truth.shape[1]))]
    whole, alone = [], []
    for _ in range(3):  # taken in turn, the fastest of each
        start = time.perf_counter()
        result = smooth_objects(detections, scene, "cv", 5)
        whole.append(time.perf_counter() - start)
        start = time.perf_counter()
        for one in known:
            smooth(one, scene, "cv")
        alone.append(time.perf_counter() - start)
    whole_s, known_s = min(whole), min(alone)
    return {"juggling_5_balls_s": whole_s, "juggling_vs_known_ids": whole_s / known_s,
            "juggling_objects": len(result.objects)}


def detection(repeats: int):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_detect import measure  # the front end's own benchmark

    m = measure(repeats)
    return {k: float(m[k]) for k in ("detect_fps_640x480", "plain_opencv_fps_640x480",
                                     "detect_motion_fps_1280x720", "plain_mog2_fps_1280x720",
                                     "detect_vs_mog2_1280x720")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (about a minute)")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    results = {}
    for what, run in (("batch vs scipy", lambda: batch_vs_scipy(5 if args.quick else 15)),
                      ("batch scaling", batch_scaling),
                      ("bullet in the estimator", lambda: bullet_efficiency(2 if args.quick else 6)),
                      ("stream", lambda: stream_steps(600 if args.quick else 3000)),
                      ("monocular flight", lambda: monocular_flight(2 if args.quick else 5)),
                      ("a whole recording", recording_scaling),
                      ("several objects", juggling),
                      ("detection", lambda: detection(2 if args.quick else 5))):
        print(f"... {what}", file=sys.stderr, flush=True)
        results.update(run())
    width = max(len(k) for k in results)
    for key, value in results.items():
        shown = "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
        print(f"{key:<{width}}  {shown}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({k: (None if v is None else float(v)) for k, v in results.items()}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Estimated physical parameters (fgphys.estimate.physical, issue 10): recovered from a wrong
starting guess on synthetic flights, the trajectory then close to the oracle that knows
them; the scene keys, --params-out and the refusals."""

import json
from dataclasses import replace

import numpy as np
import pytest

from fgphys.errors import InputError
from fgphys.io.observations import Observations, write_observations
from fgphys.io.scene import CameraSettings, parse_scene
from fgphys.io.settings import EstimatorSettings
from fgphys.estimate.smoother import smooth
from fgphys.study.synthetic import observe, paper_3d_scene, paper_3d_start, simulate
from tests.fgphys.helpers import SCENE, run

E_TRUE, DRAG_TRUE, SIGMA = 0.8, 0.1, 0.03
SEEDS = range(6)


def _flight(seed):
    """3 s at 20 Hz in the paper's 3D setting, inelastic bounces and air drag, 3 cm noise,
    10% outliers."""
    rng = np.random.default_rng(seed)
    scene = paper_3d_scene(restitution=E_TRUE)
    p0, v0 = paper_3d_start(rng)
    truth = simulate(scene, p0, v0, np.arange(60) * 0.05, drag=DRAG_TRUE)
    obs, outlier = observe(truth, rng, SIGMA, 0.1)
    return scene, truth, obs, outlier


def _rms(result, truth):
    return float(np.sqrt(np.mean(np.sum((result.p_world - truth.p_world) ** 2, axis=1))))


@pytest.fixture(scope="module")
def recovered():
    """Per seed: (estimated parameters, squared error sum, the oracle's squared error sum).
    The oracle: bounce-global told the true parameters, the true inliers and sigma."""
    out = []
    for seed in SEEDS:
        scene, truth, obs, outlier = _flight(seed)
        wrong = replace(scene, restitution=1.0, drag=0.0,
                        estimator=EstimatorSettings(estimate=("restitution", "drag")))
        result = smooth(obs, wrong, "bounce-global")
        z = obs.p_world.copy()
        z[outlier] = np.nan
        oracle = smooth(Observations(obs.t_s, z, obs.score),
                        replace(scene, drag=DRAG_TRUE, estimator=EstimatorSettings(obs_sigma=SIGMA)),
                        "bounce-global")
        params = {p.name: (p.value[0], p.sigma[0]) for p in result.parameters}
        out.append((params, _rms(result, truth) ** 2, _rms(oracle, truth) ** 2))
    return out


@pytest.mark.slow  # 6 throws, each multi-started
def test_restitution_and_drag_recovered_from_a_wrong_guess(recovered):
    """Within the issue's 0.03 and 10%, from restitution 1 and no drag; and the marginal
    sigmas reported are honest: each error within three of them."""
    for params, _, _ in recovered:
        e, e_sigma = params["restitution"]
        drag, drag_sigma = params["drag"]
        assert abs(e - E_TRUE) < 0.03 and abs(e - E_TRUE) < 3.0 * e_sigma
        assert abs(drag - DRAG_TRUE) < 0.1 * DRAG_TRUE and abs(drag - DRAG_TRUE) < 3.0 * drag_sigma


@pytest.mark.slow  # the same 6 throws
def test_trajectory_within_one_and_a_half_of_the_oracle(recovered):
    """RMS over the flights, against the oracle that knows the parameters and the inliers.
    Two more unknowns on the anchor's six raise the error by sqrt(8/6) = 1.15 on average;
    one flight alone scatters too much to bound (from 1.06 to 1.99 on these seeds)."""
    est = np.sqrt(np.mean([e for _, e, _ in recovered]))
    oracle = np.sqrt(np.mean([o for _, _, o in recovered]))
    assert est <= 1.5 * oracle, (est, oracle)


@pytest.mark.slow  # a drag estimate through the CLI, minutes
def test_params_out_round_trip(tmp_path):
    scene, truth, obs, _ = _flight(0)
    write_observations(tmp_path / "obs.csv", obs)
    (tmp_path / "scene.toml").write_text(SCENE + "drag = 0.1\n[estimator]\nestimate = [\"restitution\"]\n")
    done = run("smooth", tmp_path / "obs.csv", "--config", tmp_path / "scene.toml", "--model",
                "bounce-global", "--out", tmp_path / "est.csv", "--params-out", tmp_path / "p.json")
    assert done.returncode == 0, done.stderr
    params = json.loads((tmp_path / "p.json").read_text())
    assert set(params) == {"restitution"}
    assert abs(params["restitution"]["value"] - E_TRUE) < 0.03
    assert 0.0 < params["restitution"]["sigma"] < 0.03
    assert "restitution = " in done.stderr


def test_detected_drag_is_printed_and_written(tmp_path):
    """A scene that says nothing of drag, a flight with it: `smooth` prints the drag it
    detected, marked as such, and --params-out holds it."""
    from fgphys.study.cases import synthetic_case

    case = synthetic_case("drag", np.random.default_rng(2101))
    write_observations(tmp_path / "obs.csv", case.obs)
    (tmp_path / "scene.toml").write_text(SCENE)
    done = run("smooth", tmp_path / "obs.csv", "--config", tmp_path / "scene.toml", "--model",
               "bounce-global", "--out", tmp_path / "est.csv", "--params-out", tmp_path / "p.json")
    assert done.returncode == 0, done.stderr
    params = json.loads((tmp_path / "p.json").read_text())
    assert set(params) == {"drag"} and abs(params["drag"]["value"] - 0.05) < 0.01
    assert "drag = " in done.stderr and "(detected" in done.stderr


@pytest.mark.parametrize("extra, args, message", [
    ("[estimator]\nestimate = [\"mass\"]\n", (), "unknown parameter 'mass'"),
    ("[estimator]\nestimate = [\"drag\", \"drag\"]\n", (), "named twice"),
    ("[estimator]\nestimate = [\"px_per_m\"]\n", (), "set camera.px_per_m"),
    ("[estimator]\nprior_sigma = {drag = -1.0}\n", (), "must be positive"),
    ("", ("--params-out", "p.json"), "names no parameters"),
    ("[estimator]\nestimate = [\"drag\"]\n", ("--model", "cv"), "no physical parameters"),
])
def test_bad_parameter_requests_exit_2(tmp_path, extra, args, message):
    _, _, obs, _ = _flight(0)
    write_observations(tmp_path / "obs.csv", obs)
    (tmp_path / "scene.toml").write_text(SCENE + extra)
    model = list(args[1:2]) if args[:1] == ("--model",) else ["bounce-local"]
    rest = [] if args[:1] == ("--model",) else [a if a != "p.json" else tmp_path / a for a in args]
    done = run("smooth", tmp_path / "obs.csv", "--config", tmp_path / "scene.toml", "--model",
                *model, "--out", tmp_path / "est.csv", *rest)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "est.csv").exists() and not (tmp_path / "p.json").exists()


def test_floor_tilt_in_the_scene():
    scene = parse_scene({"world": {"gravity": [0.0, -9.81], "floor_height": 0.0,
                                   "floor_tilt": [0.05]}})
    assert scene.floor_tilt == (0.05,)
    for bad, message in [([0.1, 0.2], "give 1 angle"), ([2.0], "a wall")]:
        with pytest.raises(InputError, match=message):
            parse_scene({"world": {"gravity": [0.0, -9.81], "floor_height": 0.0, "floor_tilt": bad}})


def test_the_fixed_lag_smoother_refuses_to_estimate():
    from fgphys.estimate.fixed_lag import FixedLagSmoother

    scene = parse_scene({"world": {"gravity": [0.0, 0.0, -9.81], "floor_height": 0.0},
                         "estimator": {"estimate": ["drag"]}})
    with pytest.raises(InputError, match="fixed-lag smoother takes the parameters as configured"):
        FixedLagSmoother(scene, "bounce-local", 0.5)


@pytest.mark.parametrize("seed", [0, 1])
def test_camera_scale_and_roll_recovered_from_gravity(seed):
    """A 2D camera 20% off in scale (px_per_m configured 100, truly 120) and rolled by 3
    degrees: gravity's own size and direction give both back, and the estimate comes out in
    true metres (in the camera's rolled frame)."""
    from fgphys.io.scene import Scene
    from fgphys.study.synthetic import simulate

    rng = np.random.default_rng(seed)
    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, radius=0.1, restitution=0.8)
    truth = simulate(scene, [0.0, 1.5], [2.0, 3.0], np.arange(60) / 30.0)
    roll = np.radians(3.0)
    turn = np.array([[np.cos(roll), -np.sin(roll)], [np.sin(roll), np.cos(roll)]])
    seen = truth.p_world @ turn.T  # metres in the rolled camera's frame
    obs, _ = observe(replace(truth, p_world=1.2 * seen), rng, 0.005, 0.0)
    told = replace(scene, camera=CameraSettings(px_per_m=100.0), estimator=EstimatorSettings(
        estimate=("px_per_m", "gravity_direction", "floor_height")))
    result = smooth(obs, told, "bounce-global")
    got = {p.name: (p.value[0], p.sigma[0]) for p in result.parameters}
    for name, true in [("px_per_m", 120.0), ("gravity_direction", roll), ("floor_height", 0.0)]:
        value, sigma = got[name]
        assert abs(value - true) < 3.0 * sigma, (name, value, sigma)
    assert got["px_per_m"][1] < 0.5 and got["gravity_direction"][1] < np.radians(0.1)
    # in metres, up to the scale's uncertainty (3 sigma of it, over the track's reach from
    # the origin) and the noise (5 mm in observed units: 5 / 1.2 mm)
    reach = np.sqrt(np.mean(np.sum(seen ** 2, axis=1)))
    bound = 3.0 * got["px_per_m"][1] / 120.0 * reach + 0.005 / 1.2
    assert np.sqrt(np.mean(np.sum((result.p_world - seen) ** 2, axis=1))) < bound


@pytest.mark.parametrize("seed", [0, 1])
def test_free_flight_acceleration_recovered(seed):
    """A flight whose measured acceleration is 9.55 m/s^2, 2 degrees off the scene's
    vertical (a recording's scale and its axes' tilt): gravity_magnitude and
    gravity_direction give both back within 3 sigma, and the trajectory comes within 1.5x
    the noise's Cramer-Rao level (9 coefficients, the start's position and velocity and the
    acceleration, from n points: sigma sqrt(9 / n) in 3D)."""
    from fgphys.io.scene import Scene, rotated

    rng = np.random.default_rng(seed)
    tilt = (np.radians(2.0), 0.0)
    true = Scene(gravity=tuple(np.asarray(rotated((0.0, 0.0, -9.81), tilt)) * 9.55 / 9.81))
    truth = simulate(true, [0.0, 0.0, 1.0], [0.5, -0.3, 3.5], np.arange(45) / 60.0)
    obs, _ = observe(truth, rng, 0.005, 0.0)
    told = Scene(gravity=(0.0, 0.0, -9.81), estimator=EstimatorSettings(
        estimate=("gravity_magnitude", "gravity_direction")))
    result = smooth(obs, told, "bounce-global")
    got = {p.name: (p.value, p.sigma) for p in result.parameters}
    value, sigma = got["gravity_magnitude"]
    assert abs(value[0] - 9.55) < 3.0 * sigma[0] and sigma[0] < 0.2
    angles, sigmas = got["gravity_direction"]
    assert np.all(np.abs(np.asarray(angles) - tilt) < 3.0 * np.asarray(sigmas))
    rms = np.sqrt(np.mean(np.sum((result.p_world - truth.p_world) ** 2, axis=1)))
    assert rms < 1.5 * 0.005 * np.sqrt(9.0 / len(obs.t_s))

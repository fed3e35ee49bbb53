"""The steps on the floor and their own process noise (fgphys.estimate.contact_steps)."""

import dataclasses

import gtsam
import numpy as np
import pytest

from fgphys.estimate import graph as graphs
from fgphys.estimate.contact_steps import (bounces_misfit, contact_redundancy, contact_steps,
                                           step_squares)
from fgphys.estimate.models import make_model
from fgphys.estimate.noise import Noise
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene
from fgphys.study.metrics import rms
from tests.fgphys.helpers import paper_case

G = 9.81
RADIUS = 0.045


def _throw_and_roll(seed: int, sigma: float = 0.01, rate_hz: float = 60.0):
    """A ball thrown up, landing without a bounce, then rolling against a resistance of
    1.8 m/s^2 that the bounce model does not have (a soft ball on a floor): (scene, t_s,
    true positions, observations, which times are in flight)."""
    t_s = np.arange(0.0, 1.6, 1.0 / rate_hz)
    p0, v0 = np.array([0.0, 0.0, 1.0]), np.array([0.6, 0.2, 3.0])
    # landing: 1.0 + 3 t - g t^2 / 2 = RADIUS
    t_land = (3.0 + np.sqrt(9.0 + 2.0 * G * (1.0 - RADIUS))) / G
    p = np.empty((len(t_s), 3))
    flight = t_s < t_land
    tf = t_s[flight][:, None]
    p[flight] = p0 + v0 * tf + 0.5 * np.array([0.0, 0.0, -G]) * tf ** 2
    v_h = v0[:2]
    speed = float(np.linalg.norm(v_h))
    stop = speed / 1.8
    tr = np.minimum(t_s[~flight] - t_land, stop)[:, None]
    land_xy = p0[:2] + v_h * t_land
    p[~flight, :2] = land_xy + v_h / speed * (speed * tr - 0.9 * tr ** 2)
    p[~flight, 2] = RADIUS
    rng = np.random.default_rng(seed)
    z = p + rng.normal(0.0, sigma, p.shape)
    scene = Scene(gravity=(0.0, 0.0, -G), floor_height=0.0, radius=RADIUS, restitution=0.2)
    return scene, t_s, p, Observations(t_s, z, np.ones(len(t_s))), flight


def test_steps_near_the_floor_are_contact_steps_and_flight_is_not():
    scene, t_s, p, _, flight = _throw_and_roll(0)
    dyn = make_model("bounce-local", scene).dynamics
    v = np.gradient(p, t_s, axis=0)
    contact = contact_steps(dyn, t_s, np.hstack([p, v]), band_m=0.03)
    in_flight = flight[:-1] & flight[1:]
    high = in_flight & (p[:-1, 2] > 0.5)
    assert not contact[high].any()  # well above the floor
    assert contact[~flight[:-1]].all()  # rolling
    assert contact[np.flatnonzero(flight)[-1]]  # the landing step
    assert not contact_steps(make_model("ballistic", scene).dynamics, t_s,
                             np.hstack([p, v]), 0.03).any()  # no floor, no contact


def test_bounces_misfit_where_the_models_restitution_is_not_the_balls():
    """The bounces of a thrown ball, its states a millimetre off (as a fit's are), stepped by
    its own model and by ones whose restitution is lower: only the wrong ones'
    steps on the floor misfit (the case's ball keeps its speed: 1.0; the wrong models
    0.8 and 0.6). The test is a ratio, so the intensity's scale cannot decide."""
    scene, truth, obs, _, _ = paper_case(43, outlier_rate=0.0)
    times, _ = obs.times()
    states = np.hstack([truth.p_world, truth.v_world])
    states = states + np.random.default_rng(2).normal(0.0, 0.001, states.shape)
    band = 0.05
    for factor, misfit in ((1.0, False), (0.8, True), (0.6, True)):
        dyn = make_model("bounce-local", dataclasses.replace(
            scene, restitution=factor * scene.restitution)).dynamics
        assert contact_steps(dyn, times, states, band).sum() >= 2  # it bounces
        for q in (0.1, 10.0):
            noise = graphs.DynamicsNoise(dyn, 0.01, q)
            assert bounces_misfit(dyn, times, states, noise, band) is misfit, (factor, q)


def test_step_squares_whiten_each_step_by_its_own_group():
    scene, truth, obs, _, _ = paper_case(43, outlier_rate=0.0)
    dyn = make_model("bounce-local", scene).dynamics
    times, _ = obs.times()
    states = np.hstack([truth.p_world, truth.v_world])
    states = states + np.random.default_rng(1).normal(0.0, 0.05, states.shape)
    flight, contact_noise = graphs.DynamicsNoise(dyn, 0.1, 0.5), graphs.DynamicsNoise(dyn, 0.1, 8.0)
    contact = (2, 5, 11)
    got = step_squares(dyn, times, states, flight, contact_noise, contact, skip=(7,))
    for k, dt in enumerate(graphs.step_lengths(times)):
        r = dyn.step(states[k], dt) - states[k + 1]
        noise = contact_noise if k in contact else flight
        expected = 0.0 if k == 7 else float(r @ np.linalg.solve(noise.covariance(dt), r))
        assert got[k] == pytest.approx(expected, rel=1e-10)


def test_partial_redundancies_add_up_to_the_total():
    """Helmert's identity: the observations' and every step's partial redundancies sum to
    the number of measurements less the number of unknowns. With every step counted as a
    contact step, contact_redundancy is the dynamics' whole share: a check of its joint
    marginals and Jacobians against the observations' share from the state marginals."""
    scene, truth, obs, _, _ = paper_case(7, outlier_rate=0.0)
    model = make_model("bounce-local", scene)
    gaussian = dataclasses.replace(scene.estimator, kernel="none", detect_impulses=False,
                                   contact_noise=True)
    result = smooth(obs, dataclasses.replace(scene, estimator=gaussian), "bounce-local",
                    covariances=True)
    times, row_time = obs.times()
    states = np.hstack([result.p_world, result.v_world])
    noise = graphs.DynamicsNoise(model.dynamics, result.obs_sigma, result.process_noise_contact)
    graph = gtsam.NonlinearFactorGraph()
    rows = np.flatnonzero(result.inlier[row_time] == 1.0)
    graph.push_back(graphs.state_observation_factors(rows, row_time, obs.p_world, obs.score, 6,
                                                     result.obs_sigma, "none", None))
    n_steps = len(times) - 1
    # every step with the contact noise: the graph as contact_redundancy sees it
    steps = graphs.dynamics_factors(model.dynamics, times, lambda k, dt: noise.noise_model(dt))
    graph.push_back(steps.graph())
    values = gtsam.Values()
    for k in range(len(times)):
        values.insert(graphs.state_key(k), states[k])
    marginals = gtsam.Marginals(graph, values)
    dyn_r = contact_redundancy(model.dynamics, times, states, noise, range(n_steps), marginals)
    obs_r = 3 * len(rows) - sum(np.trace(marginals.marginalCovariance(graphs.state_key(
        int(row_time[r])))[:3, :3]) for r in rows) / result.obs_sigma ** 2
    assert obs_r + dyn_r == pytest.approx(3 * len(rows) - 6, abs=1e-6)
    assert 0.0 < dyn_r < 6 * n_steps


@pytest.mark.parametrize("friction", [0.0, pytest.param(0.5, marks=pytest.mark.slow)])
def test_a_roll_the_model_misses_leaves_the_flight_its_physics(friction):
    """The roll's misfit (a resistance the model lacks) goes into the contact steps'
    intensity, not the flight's: the flight stays within twice what a six-parameter
    parabola through its observations can reach (sigma sqrt(6 / n)), and better than with
    one intensity for both, which follows the noise instead (7-10 mm here). With a friction
    the spinning ball's too: its spin turned by the contact's noise (before, seed 5's flight
    was 7.3 mm, over the bound)."""
    errors = {True: [], False: []}
    for seed in (3, 4, 5):
        scene, t_s, p, obs, flight = _throw_and_roll(seed)
        scene = dataclasses.replace(scene, friction=friction)
        for split in (True, False):
            settings = dataclasses.replace(scene.estimator, contact_noise=split)
            result = smooth(obs, dataclasses.replace(scene, estimator=settings), "bounce-local")
            errors[split].append(rms(result.p_world[flight], p[flight]))
            if split:
                assert result.process_noise_contact > 10.0 * result.process_noise
            else:
                assert result.process_noise_contact is None
    reach = 0.01 * np.sqrt(6.0 / np.count_nonzero(flight))
    assert max(errors[True]) < 2.0 * reach
    assert np.mean(errors[True]) < 0.8 * np.mean(errors[False])


def test_noise_settles_only_when_both_intensities_do():
    before = Noise(0.01, 1.0, q_contact=10.0)
    assert Noise(0.01, 1.0, q_contact=10.05).settled(before)
    assert not Noise(0.01, 1.0, q_contact=12.0).settled(before)
    assert not Noise(0.01, 1.2, q_contact=10.0).settled(before)


def test_a_flight_that_never_comes_down_keeps_one_intensity():
    """No step of the seed on the floor (here 10 m below the throw): one intensity and the
    loose start, as with contact_noise off, to the last bit."""
    scene, t_s, p, obs, flight = _throw_and_roll(3)
    rows = np.flatnonzero(flight)
    obs = Observations(t_s[rows], obs.p_world[rows], np.ones(len(rows)))
    deep = dataclasses.replace(scene, floor_height=-10.0, estimator=dataclasses.replace(
        scene.estimator, contact_noise=True))
    on = smooth(obs, deep, "bounce-local")
    off = smooth(obs, dataclasses.replace(deep, estimator=dataclasses.replace(
        deep.estimator, contact_noise=False)), "bounce-local")
    assert on.process_noise_contact is None
    assert np.array_equal(on.p_world, off.p_world) and on.process_noise == off.process_noise


def test_the_contact_redundancy_of_a_few_evenly_spaced_steps_stands_for_all(monkeypatch):
    """Over MAX_REDUNDANCY_STEPS contact steps the sum is taken over that many, scaled: on a
    throw and roll at its solution, 12 of its 45 contact steps give the whole sum within 10%
    (measured 3.4% off: each roll step's share is alike)."""
    from fgphys.estimate import contact_steps as module

    scene, t_s, p, obs, flight = _throw_and_roll(3)
    dyn = make_model("bounce-local", scene).dynamics
    settings = dataclasses.replace(scene.estimator, contact_noise=True)
    result = smooth(obs, dataclasses.replace(scene, estimator=settings), "bounce-local",
                    covariances=True)
    states = np.hstack([result.p_world, result.v_world])
    noise = graphs.DynamicsNoise(dyn, result.obs_sigma, result.process_noise_contact)
    graph = gtsam.NonlinearFactorGraph()
    rows = np.arange(len(t_s))
    graph.push_back(graphs.state_observation_factors(rows, rows, obs.p_world, obs.score, 6,
                                                     result.obs_sigma, "none", None))
    graph.push_back(graphs.dynamics_factors(dyn, t_s, lambda k, dt: noise.noise_model(dt)).graph())
    values = gtsam.Values()
    for k in range(len(t_s)):
        values.insert(graphs.state_key(k), states[k])
    marginals = gtsam.Marginals(graph, values)
    steps = np.flatnonzero(contact_steps(dyn, t_s, states, 3 * result.obs_sigma))
    exact = contact_redundancy(dyn, t_s, states, noise, steps, marginals)
    monkeypatch.setattr(module, "MAX_REDUNDANCY_STEPS", 12)
    sampled = contact_redundancy(dyn, t_s, states, noise, steps, marginals)
    assert len(steps) > 24 and sampled != exact
    assert sampled == pytest.approx(exact, rel=0.1)


def test_a_failed_split_falls_back_to_one_intensity_and_says_so(monkeypatch):
    from fgphys.errors import EstimationError
    from fgphys.estimate import positions

    real = positions._estimated

    def failing_split(problem, scene, seeder, covariances):
        if problem.settings.contact_noise:
            raise EstimationError("model 'bounce-local': the solver failed: Indeterminate")
        return real(problem, scene, seeder, covariances)

    monkeypatch.setattr(positions, "_estimated", failing_split)
    scene, t_s, p, obs, flight = _throw_and_roll(3)
    split = dataclasses.replace(scene, estimator=dataclasses.replace(scene.estimator,
                                                                     contact_noise=True))
    one = dataclasses.replace(scene, estimator=dataclasses.replace(scene.estimator,
                                                                   contact_noise=False))
    fell_back, plain = smooth(obs, split, "bounce-local"), smooth(obs, one, "bounce-local")
    assert np.array_equal(fell_back.p_world, plain.p_world)
    assert [n for n in fell_back.notes if "split failed" in n and "Indeterminate" in n]
    assert not [n for n in plain.notes if "split failed" in n]  # (its twin may have spoken)

    def failing(problem, scene, seeder, covariances):
        raise EstimationError("model 'bounce-local': only 1 observations are consistent")

    monkeypatch.setattr(positions, "_estimated", failing)
    with pytest.raises(EstimationError, match="only 1 observations"):
        smooth(obs, split, "bounce-local")


def test_the_spins_rows_are_squared_apart_from_position_and_velocity():
    """The spinning ball's step covariance is block diagonal (q's position and velocity, the
    spin's own: its walk, and on the floor the turn the contact's noise gives it): the squares of the first six coordinates and the spin's add up to the
    whole, and the first six are those of the frictionless ball's state."""
    scene, t_s, p, _, _ = _throw_and_roll(0)
    dyn = make_model("bounce-local", dataclasses.replace(scene, friction=0.5)).dynamics
    assert dyn.state_dim == 9
    rng = np.random.default_rng(2)
    states = np.hstack([p, np.gradient(p, t_s, axis=0), rng.normal(0.0, 20.0, (len(t_s), 3))])
    flight = graphs.DynamicsNoise(dyn, 0.01, 0.5)
    contact_noise = graphs.DynamicsNoise(dyn, 0.01, 8.0, contact=True)
    contact = tuple(np.flatnonzero(contact_steps(dyn, t_s, states, 0.03)).tolist())
    whole = step_squares(dyn, t_s, states, flight, contact_noise, contact)
    moving = step_squares(dyn, t_s, states, flight, contact_noise, contact, coordinates=6)
    for k, dt in enumerate(graphs.step_lengths(t_s)):
        r = dyn.step(states[k], dt) - states[k + 1]
        Q = (contact_noise if k in contact else flight).covariance(dt)
        assert moving[k] == pytest.approx(float(r[:6] @ np.linalg.solve(Q[:6, :6], r[:6])), rel=1e-10)
        spin = float(r[6:] @ np.linalg.solve(Q[6:, 6:], r[6:]))
        assert whole[k] == pytest.approx(moving[k] + spin, rel=1e-9)
    assert np.all(moving < whole)  # random spins: every step has a spin residual


def test_the_contact_steps_noise_is_the_models_for_a_step_on_the_floor():
    """Noise.contact_dynamics is the contact intensity with the model's contact covariance
    (the spinning ball's spin turned by it, factors.spin.SpinningBall.extra_covariance);
    the flight's keeps the spin's walk."""
    scene, _, _, _, _ = _throw_and_roll(0)
    model = make_model("bounce-local", dataclasses.replace(scene, friction=0.5))
    noise = Noise(0.01, 0.5, q_contact=8.0)
    dt = 1.0 / 60.0
    flight = noise.dynamics(model.dynamics, scene.estimator).covariance(dt)
    contact = noise.contact_dynamics(model.dynamics, scene.estimator).covariance(dt)
    np.testing.assert_allclose(flight[6:, 6:], model.dynamics.extra_covariance(dt))
    np.testing.assert_allclose(contact[6:, 6:], model.dynamics.extra_covariance(dt, 8.0))
    np.testing.assert_allclose(contact[:6, :6], 16.0 * flight[:6, :6])


def test_contact_steps_that_cannot_say_keep_their_intensity_and_the_flight_its_own(monkeypatch):
    """Where the contact steps have too little redundancy to estimate their intensity (a
    landing of two or three steps), the flight's is estimated from the flight alone and the
    contact steps' is kept: moved with the flight's, a real landing's shrank 250-fold and
    held the landing to the rigid bounce."""
    from fgphys.estimate import noise as module

    calls = []
    real = module.variance_components

    def spied(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append((args[3], out))
        return out

    monkeypatch.setattr(module, "contact_redundancy", lambda *args, **kwargs: 1.0)
    monkeypatch.setattr("fgphys.estimate.passes.variance_components", spied)
    scene, _, _, obs, _ = _throw_and_roll(3)
    settings = dataclasses.replace(scene.estimator, contact_noise=True)
    smooth(obs, dataclasses.replace(scene, estimator=settings), "bounce-local")
    assert calls
    assert all(after.q_contact == before.q_contact for before, after in calls)
    assert any(after.q != before.q for before, after in calls)

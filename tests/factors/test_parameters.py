"""The factors that depend on the estimated physical parameters: their Jacobians with
respect to the states and to theta against numerical derivatives, for every parameter in
2D and 3D, in free flight and through contacts."""

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from factors.parameters import parametrised_dynamics_factor, prior_factor
from factors.rollout import Rollout, rollout_point_factor
from fgphys.estimate.models import make_model
from fgphys.io.scene import CameraSettings, Scene
from fgphys.io.settings import EstimatorSettings
from tests.jacobian_check import assert_factor_jacobians

THETA = gtsam.symbol("p", 0)
A, B = gtsam.symbol("x", 0), gtsam.symbol("x", 1)


def _scene(dim, estimate, **world):
    gravity = (0.0, -9.81) if dim == 2 else (0.0, 0.0, -9.81)
    return Scene(gravity=gravity, floor_height=0.0, radius=0.2, restitution=0.8, drag=0.05,
                 magnus=0.01, camera=CameraSettings(px_per_m=100.0),
                 estimator=EstimatorSettings(estimate=estimate), **world)


ESTIMATES = [("restitution",), ("drag",), ("floor_height",), ("floor_tilt",),
             ("gravity_direction",), ("px_per_m",), ("spin",), ("tangential_restitution",),
             ("gravity_magnitude",), ("gravity_direction", "gravity_magnitude"),
             ("linear_damping",),
             ("restitution", "drag", "floor_height", "floor_tilt", "gravity_direction", "px_per_m",
              "spin", "tangential_restitution")]
STATES = {2: np.array([0.3, 1.0, 1.5, 1.0]), 3: np.array([0.3, -0.2, 1.0, 1.5, 0.4, 1.0])}


def _values(state, dt, theta, model):
    values = gtsam.Values()
    values.insert(A, state)
    values.insert(B, model.step(state, dt) + 0.01)
    values.insert(THETA, theta)
    return values


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("estimate", ESTIMATES, ids=["+".join(e) for e in ESTIMATES])
@pytest.mark.parametrize("dt", [0.05, 0.9], ids=["flight", "contact"])
def test_parametrised_dynamics_factor_jacobians(dim, estimate, dt):
    space = make_model("bounce-local", _scene(dim, estimate)).parameters
    theta = space.theta0 + 0.01  # off the configured values: a tilt, a turned gravity
    model = space.model(theta)
    state = STATES[dim]
    if dt > 0.5:  # make sure this step does meet the floor
        assert model.step_with_events(state, dt)[1] >= 1
    factor = parametrised_dynamics_factor(space, A, B, THETA, dt,
                                          gtsam.noiseModel.Unit.Create(2 * dim))
    assert_factor_jacobians(factor, _values(state, dt, theta, model), delta=1e-6, rtol=1e-4,
                            atol=1e-5)


@pytest.mark.parametrize("dim", [2, 3])
def test_rollout_factor_jacobians_with_parameters(dim):
    estimate = ("restitution", "drag", "floor_height", "floor_tilt")
    space = make_model("bounce-global", _scene(dim, estimate)).parameters
    theta = space.theta0 + 0.01
    t_s = np.linspace(0.0, 1.5, 16)
    rollout = Rollout(space.model(theta), t_s, parameters=space)
    values = gtsam.Values()
    values.insert(A, STATES[dim])
    values.insert(THETA, theta)
    states = rollout.states(STATES[dim], theta)
    for k in (3, 9, 15):
        factor = rollout_point_factor(rollout, A, k, states[k, :dim] + 0.02,
                                      gtsam.noiseModel.Unit.Create(dim), THETA)
        assert_factor_jacobians(factor, values, delta=1e-6, rtol=1e-4, atol=1e-5)


def test_prior_is_the_configured_values_with_their_sigmas():
    space = make_model("bounce-global", _scene(3, ("restitution", "floor_tilt"))).parameters
    assert space.names == ("restitution", "floor_tilt[0]", "floor_tilt[1]")
    np.testing.assert_array_equal(space.theta0, [0.8, 0.0, 0.0])
    assert make_model("bounce-global", _scene(3, ("spin",))).parameters.names == (
        "spin[0]", "spin[1]", "spin[2]")
    values = gtsam.Values()
    values.insert(THETA, space.theta0 + np.array([0.3, 0.0, 0.1]))
    # one prior sigma away in each: restitution 0.3, tilt 0.1 rad (the defaults)
    assert prior_factor(space, THETA).error(values) == pytest.approx(0.5 * (1.0 + 1.0))


def test_parameters_change_the_motion_as_named():
    """Each parameter acts where it should: restitution and floor only at a contact, drag
    and gravity's direction in flight, px_per_m as the scale of the observed world."""
    state = STATES[2]
    for name, flight_changes in [("restitution", False), ("floor_height", False),
                                 ("floor_tilt", False), ("drag", True),
                                 ("gravity_direction", True), ("px_per_m", True),
                                 ("spin", True), ("tangential_restitution", False),
                                 ("gravity_magnitude", True), ("linear_damping", True)]:
        space = make_model("bounce-local", _scene(2, (name,))).parameters
        moved = space.model(space.theta0 + 0.05)
        base = space.model(space.theta0)
        in_flight = np.abs(moved.step(state, 0.05) - base.step(state, 0.05)).max() > 1e-9
        through = np.abs(moved.step(state, 0.9) - base.step(state, 0.9)).max() > 1e-6
        assert in_flight == flight_changes, name
        assert through, name


def test_slope_at_a_bound_is_the_one_sided_one():
    """At drag 0 (the default) the model holds a negative drag at 0: a central difference
    there would see half the slope. The difference is taken on the inner side instead, and
    equals the slope just inside."""
    scene = replace(_scene(2, ("drag",)), drag=0.0)
    space = make_model("bounce-global", scene).parameters
    assert space.theta0[0] == 0.0
    t_s = np.linspace(0.0, 1.5, 16)
    at_bound = Rollout(space.model(space.theta0), t_s, parameters=space).theta_jacobians(
        STATES[2], space.theta0)
    inside = space.theta0 + 1e-4
    just_inside = Rollout(space.model(inside), t_s, parameters=space).theta_jacobians(
        STATES[2], inside)
    assert np.abs(at_bound).max() > 1e-3  # the parameter does act on this flight
    np.testing.assert_allclose(at_bound, just_inside, atol=2e-3 * np.abs(just_inside).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_a_resting_anchor_stays_on_the_floor_the_parameters_move(dim):
    """The anchor is relative to the floor: a ball rolling on the configured floor rolls on
    a raised and tilted one too, rather than dropping onto it (or starting inside it), and
    anchor_for gives the anchor of a world state at any theta."""
    space = make_model("bounce-global", _scene(dim, ("floor_height", "floor_tilt"))).parameters
    theta = space.theta0 + np.r_[0.05, np.full(space.size - 1, 0.02)]
    t_s = np.linspace(0.0, 1.0, 11)
    rolling = np.r_[0.0, np.zeros(dim - 2), 0.2, 0.8, np.zeros(dim - 1)]  # on the level floor
    rollout = Rollout(space.model(theta), t_s, parameters=space)
    moved = space.model(theta)
    states = rollout.states(rolling, theta)
    heights = states[:, :dim] @ moved.up - moved.contact_height
    np.testing.assert_allclose(heights, 0.0, atol=1e-12)
    np.testing.assert_allclose(states[:, dim:] @ moved.up, 0.0, atol=1e-12)
    world = states[4]
    anchor = rollout.anchor_for(states[0], theta)
    np.testing.assert_allclose(anchor, rolling, atol=1e-12)
    np.testing.assert_allclose(rollout.states(rollout.anchor_for(world, theta), theta)[0],
                               world, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_rolling_anchor_jacobians(dim):
    """A rolling anchor (its coordinates along the floor) on a floor the parameters raise
    and tilt: the Jacobians, with respect to it and to theta, against numerical ones."""
    scene = replace(_scene(dim, ("floor_height", "floor_tilt")), drag=0.0, magnus=0.0)
    space = make_model("bounce-global", scene).parameters
    theta = space.theta0 + np.r_[0.01, np.full(space.size - 1, 0.03)]
    rollout = Rollout(space.model(theta), np.linspace(0.0, 1.0, 11), parameters=space,
                      rolling=True)
    anchor = np.r_[0.1, np.zeros(dim - 2), 0.7, np.zeros(dim - 2)]
    assert rollout.anchor_dim == anchor.size
    values = gtsam.Values()
    values.insert(A, anchor)
    values.insert(THETA, theta)
    states = rollout.states(anchor, theta)
    for k in (3, 9):
        factor = rollout_point_factor(rollout, A, k, states[k, :dim] + 0.02,
                                      gtsam.noiseModel.Unit.Create(dim), THETA)
        assert_factor_jacobians(factor, values, delta=1e-6, rtol=1e-4, atol=1e-5)

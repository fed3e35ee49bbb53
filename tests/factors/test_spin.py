"""The spinning ball that bounces with friction: its rebound is a rigid-body impact (angular
momentum about the contact point kept, the impulse at most the Coulomb limit, a rolling
exit with no slip), topspin kicks the ball forward, its flight is the ODE's (against an
independent adaptive integrator), and its Jacobians are numerical derivatives' (the
parametrised ones in tests/factors/test_dynamics.py cover the steps)."""

import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11
from scipy.integrate import solve_ivp

from factors.jacobians import FactorError
from factors.spin import SpinningBall

G3 = (0.0, 0.0, -9.81)
R = 0.02
SHELL = 2.0 / 3.0


def ball(friction, floor_normal=None, **kw):
    return SpinningBall(G3, 0.0, R, 0.9, friction, inertia=SHELL, floor_normal=floor_normal, **kw)


def _contact_momentum(v, w, n):
    """Angular momentum (per mass) about the contact point, the part along the floor."""
    L = np.cross(R * n, v) + SHELL * R * R * w
    return L - (L @ n) * n


@pytest.mark.parametrize("friction", [0.05, 0.3, 2.0])
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.1, -0.05, 1.0)])
def test_rebound_is_a_rigid_body_impact(friction, normal):
    n = np.asarray(normal) / np.linalg.norm(normal)
    model = ball(friction, floor_normal=normal)
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = rng.normal(0.0, 3.0, 3)
        v -= (abs(v @ n) + 1.0) * n  # into the floor
        w = rng.normal(0.0, 150.0, 3)
        v_out, w_out = model.rebound(v, w)
        assert v_out @ n == pytest.approx(-0.9 * (v @ n))
        # the impulse acts at the contact point: no torque about it
        np.testing.assert_allclose(_contact_momentum(v_out, w_out, n), _contact_momentum(v, w, n),
                                   atol=1e-12)
        impulse = (v_out - v) - ((v_out - v) @ n) * n
        assert np.linalg.norm(impulse) <= friction * 1.9 * abs(v @ n) + 1e-12
        slip = lambda vel, spin: (vel - (vel @ n) * n) + R * np.cross(n, spin)
        if np.linalg.norm(impulse) < friction * 1.9 * abs(v @ n) - 1e-9:  # friction held
            np.testing.assert_allclose(slip(v_out, w_out), 0.0, atol=1e-9)  # rolls at exit


def test_topspin_kicks_the_ball_forward_and_backspin_holds_it_back():
    v = np.array([0.0, 3.0, -3.0])
    model = ball(0.3)
    for wx, faster in ((-300.0, True), (300.0, False)):  # bottom moving back, forward
        v_out, _ = model.rebound(v, np.array([wx, 0.0, 0.0]))
        assert (v_out[1] > v[1]) == faster


@pytest.mark.parametrize("friction", [0.05, 0.9])
def test_rebound_jacobian_is_the_numerical_one(friction):
    model = ball(friction)
    v, w = np.array([3.0, -4.0, -2.5]), np.array([100.0, -150.0, 20.0])
    _, _, J = model.rebound(v, w, True)
    numeric = numericalDerivative11(lambda x: np.concatenate(model.rebound(x[:3], x[3:])),
                                    np.r_[v, w], 1e-6)
    np.testing.assert_allclose(J, numeric, rtol=1e-6, atol=1e-6)


def test_flight_and_bounce_are_the_odes():
    """Against scipy's adaptive integrator (RK45 at 1e-11) with the contact as an event,
    the same rebound applied there: positions within a micrometre over half a second."""
    model = ball(0.3, drag=0.15, magnus=2e-3)
    x0 = np.array([0.0, 1.2, 0.3, 0.2, -5.0, 1.0, 120.0, -180.0, 30.0])
    t = np.linspace(0.0, 0.5, 11)

    def field(_, y):
        v, w = y[3:6], y[6:]
        a = np.array(G3) - 0.15 * np.linalg.norm(v) * v + 2e-3 * np.cross(w, v)
        return np.r_[v, a, np.zeros(3)]

    contact = lambda _, y: y[2] - R
    contact.terminal, contact.direction = True, -1
    first = solve_ivp(field, (0.0, 0.5), x0, events=contact, rtol=1e-11, atol=1e-12)
    t_hit, y_hit = first.t_events[0][0], first.y_events[0][0]
    v_out, w_out = model.rebound(y_hit[3:6], y_hit[6:])
    after = solve_ivp(field, (t_hit, 0.5), np.r_[y_hit[:3], v_out, w_out], dense_output=True,
                      rtol=1e-11, atol=1e-12)
    before = solve_ivp(field, (0.0, t_hit), x0, dense_output=True, rtol=1e-11, atol=1e-12)
    truth = np.array([before.sol(tk)[:3] if tk <= t_hit else after.sol(tk)[:3] for tk in t])
    states, _ = model.rollout(x0, t)
    np.testing.assert_allclose(states[:, :3], truth, atol=1e-6)


def test_runs_forwards_only():
    with pytest.raises(FactorError, match="forwards only"):
        ball(0.3).step(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), -0.1)


def test_a_dead_bounce_rests_and_rolls_without_slipping():
    model = SpinningBall(G3, 0.0, R, 0.0, 0.5, inertia=SHELL)  # restitution 0: no hop
    x = np.array([0.0, 0.0, 0.05, 1.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    out = model.step(x, 0.5)
    assert out[2] == pytest.approx(R) and out[5] == 0.0
    np.testing.assert_allclose(out[6:], np.cross([0.0, 0.0, 1.0], out[3:6]) / R, atol=1e-12)


@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.1, -0.05, 1.0)])
def test_a_contact_steps_noise_turns_the_spin_about_the_floors_axes(normal):
    """In flight the spin's noise is its own walk; on a step on the floor a velocity noise
    of q dt along the floor is a spin noise of q dt / r^2 about the floor's axes, and none
    about its normal (a force at the contact point has no torque about it)."""
    model, dt, q = ball(0.3, floor_normal=normal), 1.0 / 60.0, 8.0
    n = model.up
    walk = model.extra_covariance(dt)
    contact = model.extra_covariance(dt, q)
    np.testing.assert_allclose(walk, walk[0, 0] * np.eye(3))
    assert n @ contact @ n == pytest.approx(walk[0, 0], rel=1e-12)
    along = np.cross(n, [1.0, 0.0, 0.0])
    along /= np.linalg.norm(along)
    assert along @ contact @ along == pytest.approx(walk[0, 0] + q * dt / R ** 2, rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_a_state_inside_the_floor_has_the_numerical_jacobian(seed):
    """A noisy estimate can put the ball inside the floor: the model meets the floor at the
    state's own height, so that floor moves with the state, and the Jacobian must say so
    (it had the saltation term of a fixed floor: d z' / d z 0 where it is 1)."""
    model = SpinningBall(G3, 0.0, R, 0.1, 0.5, inertia=SHELL)
    rng = np.random.default_rng(seed)
    x = np.r_[rng.normal(0.0, 0.3, 2), R - rng.uniform(0.001, 0.01), rng.normal(0.0, 1.0, 2),
              -rng.uniform(0.1, 0.8), rng.normal(0.0, 20.0, 3)]
    _, J = model.step_and_jacobian(x, 1.0 / 60.0)
    numeric = numericalDerivative11(lambda s: model.step(s, 1.0 / 60.0), x, 1e-7)
    np.testing.assert_allclose(J, numeric, rtol=1e-5, atol=1e-5)
    assert J[2, 2] == pytest.approx(1.0)  # the floor, and so the state after, moves with it

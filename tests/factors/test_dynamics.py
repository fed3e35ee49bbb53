import numpy as np
import pytest

from factors.bounce import Bounce
from factors.capabilities import ForwardSimulator
from factors.dynamics import LinearFlight, flight_coefficients
from factors.jacobians import FactorError
from tests.jacobian_check import assert_model_jacobian
from tests.models_under_test import G2, G3, MODEL_CASES, MODEL_IDS


@pytest.mark.parametrize("name, model, state, dt", MODEL_CASES, ids=MODEL_IDS)
def test_jacobian_matches_numerical_derivative(name, model, state, dt):
    assert_model_jacobian(model, state, dt, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name, model, state, dt", MODEL_CASES, ids=MODEL_IDS)
def test_zero_step_is_identity(name, model, state, dt):
    np.testing.assert_array_equal(model.step(state, 0.0), state)


@pytest.mark.parametrize("name, model, state, dt", MODEL_CASES, ids=MODEL_IDS)
def test_two_steps_equal_one(name, model, state, dt):
    one = model.step(state, dt)
    two = model.step(model.step(state, 0.37 * dt), 0.63 * dt)
    np.testing.assert_allclose(two, one, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name, model, state, dt", MODEL_CASES, ids=MODEL_IDS)
def test_backwards_undoes_forwards(name, model, state, dt):
    if isinstance(model, ForwardSimulator):  # runs forwards only
        with pytest.raises(FactorError, match="forwards only"):
            model.step(state, -abs(dt))
        return
    if hasattr(model, "step_with_events") and model.step_with_events(state, dt)[2]:
        # it ends at rest: when it landed cannot be traced back, so backwards it rolls on
        # along the floor
        back = model.step(model.step(state, dt), -dt)
        assert abs(model.up @ back[:model.dim] - model.contact_height) < 1e-9
        assert abs(model.up @ back[model.dim:]) < 1e-9
        return
    np.testing.assert_allclose(model.step(model.step(state, dt), -dt), state, rtol=1e-9, atol=1e-9)


def test_flight_coefficients_series_meets_closed_form():
    for t in (0.1, 1.0):
        below = flight_coefficients(t, 0.99e-5 / t)
        above = flight_coefficients(t, 1.01e-5 / t)
        np.testing.assert_allclose(below, above, rtol=1e-6)


def test_ballistic_matches_closed_form():
    state = np.array([0.0, 1.0, 2.0, 3.0])
    out = LinearFlight(G2).step(state, 0.5)
    np.testing.assert_allclose(out, [1.0, 1.0 + 1.5 - 0.5 * 9.81 * 0.25, 2.0, 3.0 - 9.81 * 0.5])


def test_damping_is_exponential_decay():
    state = np.array([0.0, 0.0, 2.0, -1.0])
    out = LinearFlight((0.0, 0.0), damping=0.7).step(state, 1.5)
    np.testing.assert_allclose(out[2:], state[2:] * np.exp(-0.7 * 1.5), rtol=1e-12)
    np.testing.assert_allclose(out[:2], state[2:] * (1 - np.exp(-1.05)) / 0.7, rtol=1e-12)


def test_elastic_bounce_keeps_energy_over_many_bounces():
    model = Bounce(G3, 0.0, 0.5, 1.0)
    state = np.array([0.0, 0.0, 3.0, 1.0, -0.5, 1.0])

    def energy(x):
        return 0.5 * x[3:] @ x[3:] + 9.81 * x[2]

    later, events, _ = model.step_with_events(state, 20.0)
    assert events >= 10
    assert energy(later) == pytest.approx(energy(state), rel=1e-10)


def test_restitution_scales_normal_speed_at_contact():
    e = 0.6
    model = Bounce(G2, 0.0, 0.1, e)
    state = np.array([0.0, 2.1, 0.5, 0.0])  # 2 m above contact, falling from rest
    t_hit = np.sqrt(2 * 2.0 / 9.81)
    before = model.step(state, t_hit - 1e-9)
    after = model.step(state, t_hit + 1e-9)
    assert after[3] == pytest.approx(-e * before[3], rel=1e-6)
    assert after[2] == before[2]  # tangential velocity untouched (frictionless)


def test_several_bounces_inside_one_step():
    model = Bounce(G2, 0.0, 0.0, 0.9)
    _, events, _ = model.step_with_events(np.array([0.0, 0.5, 1.0, 0.0]), 3.0)
    assert events >= 3


def test_ball_comes_to_rest_and_rolls_on():
    model = Bounce(G3, 0.0, 0.5, 0.5, rest_speed=1e-3)
    state = np.array([0.0, 0.0, 2.0, 1.0, 0.0, 0.0])
    later, events, resting = model.step_with_events(state, 10.0)
    assert resting and events > 3
    assert later[2] == pytest.approx(0.5)  # centre at floor + radius
    assert later[5] == 0.0
    np.testing.assert_allclose(later[3:5], [1.0, 0.0])  # rolling at the same speed
    np.testing.assert_allclose(later[0], 10.0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("dt", [1.0 / 300.0, 0.05, -0.05])
@pytest.mark.parametrize("tangential, damping", [(1.0, 0.0), (0.7, 0.3)])
def test_rolling_steps_jacobian_matches_numerical_derivative(dim, dt, tangential, damping):
    """A ball on a tilted floor, a hair inside it: moving down, it reflects in place, hops
    and comes to rest; at rest, backwards in time, it rolls back. The steps whose Jacobian
    is differenced only along the floor's normal, the rest taken in closed form."""
    normal = np.r_[0.08, np.full(dim - 2, -0.05), 1.0]
    model = Bounce(G3 if dim == 3 else G2, 0.0, 0.2, 0.5, damping=damping, floor_normal=normal,
                   tangential_restitution=tangential, rest_speed=0.02, inertia=0.4)
    along = np.r_[1.0, np.full(dim - 1, 0.5)]
    along -= (along @ model.up) * model.up
    vn = -0.01 if dt > 0.0 else 0.0
    state = np.r_[0.3 * along + (0.2 - 1e-3) * model.up, 0.8 * along + vn * model.up]
    _, events, resting = model.step_with_events(state, dt)
    assert events and resting
    assert_model_jacobian(model, state, dt, delta=1e-7, rtol=1e-5, atol=1e-5)


def test_starting_below_the_floor_moving_down_reflects_at_once():
    model = Bounce(G2, 0.0, 0.0, 1.0)
    out = model.step(np.array([0.0, -0.01, 0.0, -2.0]), 1e-3)
    assert out[3] > 0.0


def test_damped_contact_time_is_exact():
    model = Bounce(G2, 0.0, 0.0, 1.0, damping=0.5)
    state = np.array([0.0, 3.0, 0.0, 4.0])
    free = LinearFlight(G2, damping=0.5)
    t_hit = next(t for t in np.linspace(0, 5, 500001) if free.step(state, t)[1] < 0)
    before = model.step(state, t_hit - 2e-5)
    after = model.step(state, t_hit + 2e-5)
    assert before[3] < 0 < after[3]


@pytest.mark.parametrize("name, model, state, dt", MODEL_CASES, ids=MODEL_IDS)
def test_step_and_jacobian_agree_with_each_alone(name, model, state, dt):
    both = model.step_and_jacobian(state, dt)
    np.testing.assert_array_equal(both[0], model.step(state, dt))
    np.testing.assert_array_equal(both[1], model.jacobian(state, dt))


@pytest.mark.parametrize("vn", [-0.3, 0.3])
def test_a_ball_inside_the_floor_is_continuous_and_differentiable(vn):
    """A state below the contact height (a noisy estimate can be) reflects in place when
    moving down and flies out when moving up: no jump in position with the sign of vn, and
    the Jacobian is the derivative on either side."""
    model = Bounce(G3, 0.0, 0.5, 0.8)
    state = np.array([0.0, 0.0, 0.49, 0.5, 0.0, vn])
    assert_model_jacobian(model, state, 0.05, delta=1e-7, rtol=1e-5, atol=1e-5)
    down = model.step(np.array([0.0, 0.0, 0.49, 0.5, 0.0, -1e-9]), 0.05)
    up = model.step(np.array([0.0, 0.0, 0.49, 0.5, 0.0, 1e-9]), 0.05)
    np.testing.assert_allclose(down, up, atol=1e-8)


def test_drag_fall_matches_closed_form():
    """Falling from rest under quadratic drag: v(t) = -v_t tanh(g t / v_t), drop
    (v_t^2 / g) ln cosh(g t / v_t), v_t = sqrt(g / drag)."""
    drag, g, t = 0.2, 9.81, 1.7
    v_t = np.sqrt(g / drag)
    out = Bounce(G3, None, 0.0, 1.0, drag=drag).step(np.array([0.0, 0.0, 50.0, 0.0, 0.0, 0.0]), t)
    np.testing.assert_allclose(out[5], -v_t * np.tanh(g * t / v_t), rtol=1e-9)
    np.testing.assert_allclose(out[2], 50.0 - v_t ** 2 / g * np.log(np.cosh(g * t / v_t)), rtol=1e-9)


def test_drag_bounces_match_an_independent_fine_integrator():
    """Through three bounces on a level floor, against fgphys.study.synthetic's own RK4 at
    0.2 ms with bisected contacts: the two agree to the finer one's error."""
    from fgphys.io.scene import Scene
    from fgphys.study.synthetic import simulate

    scene = Scene(gravity=G3, floor_height=0.0, radius=0.2, restitution=0.8)
    times = np.linspace(0.0, 3.0, 31)
    truth = simulate(scene, [0.0, 0.0, 2.0], [3.0, 1.0, 4.0], times, drag=0.12)
    model = Bounce(G3, 0.0, 0.2, 0.8, drag=0.12)
    state, events = np.r_[truth.p_world[0], truth.v_world[0]], 0
    for k, dt in enumerate(np.diff(times), start=1):
        state, n, _ = model.step_with_events(state, float(dt))
        events += n
        np.testing.assert_allclose(state[:3], truth.p_world[k], atol=1e-6)
    assert events >= 3


@pytest.mark.parametrize("inertia", [0.0, 0.4, 2.0 / 3.0], ids=["slides", "solid", "hollow"])
@pytest.mark.parametrize("drag", [0.0, 0.1], ids=["closed-form", "integrated"])
def test_tilted_floor_rolls_downhill(inertia, drag):
    """At rest on a floor tilted by angle a the ball rolls down with g sin a / (1 + k), k =
    I / (m r^2) (0: slides, frictionless), along the floor; with drag, that against the
    closed form of the speed under drag along a line."""
    a = 0.05
    model = Bounce(G2, 0.0, 0.1, 0.5, floor_normal=(-np.sin(a), np.cos(a)), inertia=inertia,
                   drag=drag)
    state = np.array([0.0, 0.1 / np.cos(a), 0.0, 0.0])  # on the floor at x = 0
    out = model.step(state, 2.0)
    downhill = np.array([np.cos(a), np.sin(a)])  # along the floor, which rises with x
    accel = 9.81 * np.sin(a) / (1.0 + inertia)
    # dv/dt = accel - drag v^2 from rest: v = sqrt(accel / drag) tanh(sqrt(accel drag) t)
    speed = accel * 2.0 if drag == 0.0 else np.sqrt(accel / drag) * np.tanh(np.sqrt(accel * drag) * 2.0)
    np.testing.assert_allclose(out[2:] @ downhill, -speed, rtol=1e-8)
    assert abs(model.up @ out[:2] - 0.1) < 1e-12  # it stays on the floor


def test_magnus_lift_matches_an_independent_fine_integrator():
    """Topspin on a drag flight through two bounces, against fgphys.study.synthetic's own RK4."""
    from fgphys.io.scene import Scene
    from fgphys.study.synthetic import simulate

    scene = Scene(gravity=G3, floor_height=0.0, radius=0.02, restitution=0.85, magnus=0.002,
                  spin=(0.0, 300.0, 0.0))
    times = np.linspace(0.0, 1.5, 16)
    truth = simulate(scene, [0.0, 0.0, 0.5], [6.0, 0.0, 1.0], times, drag=0.15)
    model = Bounce(G3, 0.0, 0.02, 0.85, drag=0.15, spin=(0.0, 300.0, 0.0), magnus=0.002)
    plain = Bounce(G3, 0.0, 0.02, 0.85, drag=0.15)
    state = plain_state = np.r_[truth.p_world[0], truth.v_world[0]]
    for k, dt in enumerate(np.diff(times), start=1):
        state = model.step(state, float(dt))
        plain_state = plain.step(plain_state, float(dt))
        np.testing.assert_allclose(state[:3], truth.p_world[k], atol=1e-6)
    assert np.abs(plain_state[:3] - truth.p_world[-1]).max() > 0.1  # the lift matters here


@pytest.mark.parametrize("inertia", [0.0, 0.4], ids=["slides", "solid"])
def test_rolling_through_two_points_on_the_floor_rests_and_reaches_the_second(inertia):
    """RANSAC's rolling guess: from two points on a tilted floor, the state resting at the
    first that rolls to the second; none where either point is off the floor."""
    a = 0.05
    model = Bounce(G2, 0.0, 0.1, 0.5, floor_normal=(-np.sin(a), np.cos(a)), inertia=inertia)
    start = np.array([0.3, (0.1 + 0.3 * np.sin(a)) / np.cos(a), -0.8, 0.0])
    start[2:] -= (model.up @ start[2:]) * model.up  # along the floor
    start[:2] += (0.1 - model.up @ start[:2]) * model.up  # on it
    z_b = model.step(start, 0.5)[:2]
    state = model.rolling_through(start[:2] + 0.002 * model.up, z_b, 0.5, tolerance=0.01)
    assert abs(model.up @ state[:2] - 0.1) < 1e-12 and abs(model.up @ state[2:]) < 1e-12
    np.testing.assert_allclose(model.step(state, 0.5)[:2], z_b, atol=1e-12)
    np.testing.assert_allclose(state, start, atol=0.003)
    assert model.rolling_through(start[:2] + 0.02 * model.up, z_b, 0.5, tolerance=0.01) is None


@pytest.mark.parametrize("dim", [2, 3])
def test_floor_carry_moves_a_state_with_the_floor(dim):
    """A state relative to one floor carried to another: a ball resting on the first rests
    on the second (same height above it, velocity along it), and the floors' difference
    is a rigid motion."""
    gravity = G2 if dim == 2 else G3
    level = Bounce(gravity, 0.0, 0.1, 0.5)
    normal = np.r_[np.zeros(dim - 1), 1.0]
    normal[0] = -0.05
    tilted = Bounce(gravity, 0.3, 0.1, 0.5, floor_normal=normal / np.linalg.norm(normal))
    assert level.floor_carry(level) is None
    carry, offset = tilted.floor_carry(level)
    resting = np.r_[0.4, np.full(dim - 2, -0.2), 0.1, 0.7, np.zeros(dim - 1)]
    moved = carry @ resting + offset
    assert abs(tilted.up @ moved[:dim] - tilted.contact_height) < 1e-12
    assert abs(tilted.up @ moved[dim:]) < 1e-12
    turn = carry[:dim, :dim]
    np.testing.assert_allclose(turn @ turn.T, np.eye(dim), atol=1e-12)
    np.testing.assert_allclose(turn @ level.up, tilted.up, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(moved[dim:]), np.linalg.norm(resting[dim:]))


def _stepped(model, state, t_s, index):
    """The definition: from t_s[index], one model step per time, forwards and backwards."""
    states = np.empty((len(t_s), model.state_dim))
    states[index] = state
    for k in range(index + 1, len(t_s)):
        states[k] = model.step(states[k - 1], t_s[k] - t_s[k - 1])
    for k in range(index - 1, -1, -1):
        states[k] = model.step(states[k + 1], t_s[k] - t_s[k + 1])
    return states


@pytest.mark.parametrize("name, model, state, dt", MODEL_CASES, ids=MODEL_IDS)
def test_closed_form_rollout_is_what_stepping_gives(name, model, state, dt):
    """A model's own `propagate` (flight in closed form from contact to contact) against a
    step per time, from random states above the floor over regular and irregular times,
    forwards and backwards. They agree to 1e-7 of the state's size: a grazing contact's
    time is a square root, which turns round-off into about 1e-8."""
    propagate = getattr(model, "propagate", None)
    if propagate is None:
        pytest.skip("no closed-form rollout: factors.rollout.propagate steps it")
    rng = np.random.default_rng(11)
    d = model.dim
    height = model.contact_height if np.isfinite(model.contact_height) else 0.0
    contacts = rests = closed = 0
    for trial in range(60):
        t_s = np.arange(60) / 30.0 if trial % 2 else np.sort(rng.uniform(0.0, 4.0, 40))
        index = int(rng.integers(0, len(t_s)))
        p = rng.uniform(-1.0, 1.0, d)
        p = p - (model.up @ p) * model.up + (height + rng.uniform(0.0, 3.0)) * model.up
        start = np.r_[p, rng.uniform(-4.0, 4.0, d)]
        fast = propagate(start, t_s, index)
        if fast is None:
            assert model.integrated or not np.isfinite(model.contact_height)
            continue
        closed += 1
        slow = _stepped(model, start, t_s, index)
        np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-7 * max(1.0, np.abs(slow).max()))
        ends = model.step_with_events(start, t_s[-1] - t_s[index])
        contacts += ends[1] > 0
        rests += ends[2]
    if closed:  # the trials went through contacts, and to rest on the floor
        assert contacts > 10 and (rests > 0 or model.rest_speed < 1e-2)

"""The bouncing ball's Jacobian (factors.bounce): exact through contacts by saltation matrices,
and where a perturbation adds or removes a contact or the ball comes to rest, central
differences along the floor's normal only, the part along the floor in closed form."""

from __future__ import annotations

import numpy as np

from factors.dynamics import flight_coefficients
from factors.jacobians import DEFAULT_STEP


def saltation_jacobian(model, record, dt):
    """Exact Jacobian through contacts: free-flight maps chained with a saltation
    matrix S = R + (f+ - R f-) grad(g)^T / (grad(g) . f-) at each contact, g the height
    above contact, f the vector field just before and after, R the reflection. Applied
    to the rows in place (this runs at every linearisation of a contact step)."""
    d, n = model.dim, model.up
    damping = model.damping if dt >= 0.0 else -model.damping
    jac = np.eye(2 * d)
    top, bottom = jac[:d], jac[d:]  # views: d position rows, d velocity rows
    for kind, value in record:
        if kind == "fly":
            if value:
                a, _, decay = flight_coefficients(value, damping)
                top += a * bottom  # [[I, a I], [0, decay I]]
                if decay != 1.0:
                    bottom *= decay
            continue
        v_minus, (e, e_t) = value
        vn = float(n @ v_minus)
        accel = model.gravity - damping * v_minus
        v_plus = bounced(v_minus, n, e, e_t)
        # f+ - R f-: the position rows differ by v+ - v-; the velocity rows by the
        # field after minus the reflected field before
        u_top = v_plus - v_minus
        reflected = bounced(accel, n, e, e_t)
        u_bottom = (model.gravity - damping * v_plus) - reflected
        slope = (n @ top) / vn  # grad(g)^T jac / (grad(g) . f-), grad(g) = [n, 0]
        normal_rows = n @ bottom  # R = e_t I - (e + e_t) n n^T on the velocity rows
        if e_t != 1.0:
            bottom *= e_t
        bottom -= (e + e_t) * np.outer(n, normal_rows)
        top += np.outer(u_top, slope)
        bottom += np.outer(u_bottom, slope)
    return time_flipped(jac, dt)

def contact_jacobian(model, state, dt, nominal, events, resting, record=None,
                     step=DEFAULT_STEP):
    """Central differences through contacts (the map is piecewise smooth), but a
    perturbation that adds or removes a contact is a jump, not a slope: there the
    one-sided difference that keeps the nominal contacts is used. In closed form only
    the height and the normal speed are differenced: the contacts' times and the rest
    depend on them alone, and the step is affine along the floor (`along_floor`)."""
    closed_form = not model.integrated and record is not None
    if closed_form:
        d = model.dim
        directions = np.zeros((2, state.size))
        directions[0, :d] = model.up
        directions[1, d:] = model.up
    else:
        directions = np.eye(state.size)
    columns = []
    for direction, scale in zip(directions, np.abs(directions @ state)):
        h = step * max(1.0, scale)
        sides = []
        for sign in (1.0, -1.0):
            out, n, rest = model.step_with_events(state + sign * h * direction, dt)
            sides.append((out, n == events and rest == resting))
        (plus, plus_ok), (minus, minus_ok) = sides
        if plus_ok == minus_ok:
            columns.append((plus - minus) / (2.0 * h))
        elif plus_ok:
            columns.append((plus - nominal) / h)
        else:
            columns.append((nominal - minus) / h)
    if not closed_form:
        return np.column_stack(columns)
    return along_floor(model, dt, record, resting) + np.column_stack(columns) @ directions

def along_floor(model, dt, record, resting):
    """The Jacobian's part along the floor: the part of the position and velocity
    tangent to it moves as in flight, each contact scaling the velocity's by the
    tangential restitution (the normal part's columns are left zero)."""
    forwards = dt >= 0.0
    damping = model.damping if forwards else -model.damping
    e_t = model.tangential_restitution
    if not forwards:
        e_t = 1.0 / e_t if e_t > 0.0 else 0.0
    # dp/dv_tan and dv/dv_tan along the floor, both multiples of the tangent projector
    moved, kept, flown = 0.0, 1.0, 0.0
    for kind, value in record:
        if kind == "fly":
            a, _, decay = flight_coefficients(value, damping)
            moved, kept, flown = moved + a * kept, kept * decay, flown + value
        else:
            kept *= e_t
    if resting:  # the roll after the last contact, for what was left of the step
        a, _, decay = flight_coefficients(abs(dt) - flown, damping)
        moved, kept = moved + a * kept, kept * decay
    d = model.dim
    tangent = np.eye(d) - np.outer(model.up, model.up)
    jac = np.zeros((2 * d, 2 * d))
    jac[:d, :d] = tangent
    jac[:d, d:] = (moved if forwards else -moved) * tangent
    jac[d:, d:] = kept * tangent
    return jac


def bounced(u, n, e, e_t):
    """A contact's map of a vector: its normal part reflected times e, the rest times e_t."""
    un = float(n @ u)
    return e_t * (u - un * n) - e * un * n


def time_flipped(jac, dt):
    """The Jacobian of the time-reversed system (velocity negated), flipped back."""
    if dt < 0.0:
        d = jac.shape[0] // 2
        jac[:d, d:] *= -1.0
        jac[d:, :d] *= -1.0
    return jac

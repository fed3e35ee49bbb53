"""The bouncing ball: gravity, linear damping, quadratic drag and Magnus lift, and event-exact
contact with a (possibly tilted) floor plane, any number of contacts inside a step, rest
and rolling, exact backwards in time. Its Jacobian is the exact derivative (saltation
matrices at the contacts, factors.bounce_jacobian), and its rollout over many times is in closed form from contact
to contact where it has one."""

from __future__ import annotations

import math

import numpy as np

from factors.air import Air, contact_within, cross_matrix, drag_acceleration, rk4_step
from factors.bounce_jacobian import bounced, contact_jacobian, saltation_jacobian, time_flipped
from factors.dynamics import (LinearFlight, flight_coefficients, flight_coefficients_of,
                              time_to_contact)
from factors.floor import FloorGeometry


class Bounce(FloorGeometry):
    """Gravity, linear damping and event-exact contact with the floor plane.

    The floor is the plane at `floor_height` along -gravity; the ball's centre touches it
    at `floor_height + radius`. A contact reflects the normal velocity times
    `restitution`; when the normal speed after a contact falls to `rest_speed` or below,
    the ball stays on the floor and rolls on (damped): on a tilted floor downhill with
    gravity's part along it over 1 + `inertia` (I / (m r^2): 0.4 a solid ball rolling
    without slipping, 2/3 a hollow one, 0 a frictionless slide). Any number of
    contacts may fall inside one step. Backwards in time the same code runs on the
    time-reversed system (velocity negated, damping negated, restitution inverted), which
    is exact through damping and bounces; only a ball at rest cannot be traced back to
    when it landed, so backwards from rest it keeps rolling.
    """

    MAX_EVENTS = 10_000  # a guard, not a physical limit: rest_speed ends bounce chains
    # Drag has no closed form: flight is integrated by RK4 on substeps this long at most,
    # and short enough that drag changes the speed by at most DRAG_SUBSTEP_CHANGE per
    # substep (RK4's error is then about that change to the fifth, 3e-9, per substep).
    MAX_SUBSTEP_S = 0.01
    DRAG_SUBSTEP_CHANGE = 0.02

    def __init__(self, gravity, floor_height: float | None, radius: float, restitution: float,
                 damping: float = 0.0, rest_speed: float = 1e-3, name: str = "bounce",
                 drag: float = 0.0, floor_normal=None, spin=None, magnus: float = 0.0,
                 tangential_restitution: float = 1.0, inertia: float = 0.0):
        self.gravity = np.asarray(gravity, dtype=float)
        self.dim = self.gravity.size
        self.state_dim = 2 * self.dim
        g_norm = float(np.linalg.norm(self.gravity))
        if floor_normal is not None:
            up = np.asarray(floor_normal, dtype=float)
            up = up / np.linalg.norm(up)
        elif g_norm > 0.0:
            up = -self.gravity / g_norm
        elif floor_height is None:
            up = np.eye(self.dim)[-1]  # no floor, no gravity: the axis is never used
        else:
            raise ValueError("the bounce model needs non-zero gravity to know where the floor is")
        self.up = up  # the floor's normal; along -gravity unless the floor is tilted
        # gravity's pull into the floor (> 0) and its part along the floor (rolling downhill)
        self.g_norm = -float(self.gravity @ up)
        if floor_height is not None and self.g_norm <= 0.0:
            raise ValueError("gravity must pull the ball towards the floor")
        self.g_tan = self.gravity + self.g_norm * up
        # resting on the floor, the ball rolls: the floor's friction takes this share of
        # g_tan to spin it up (none if it slides)
        self.inertia = float(inertia)
        self.g_rest = self.g_tan / (1.0 + self.inertia)
        self.floor_height = None if floor_height is None else float(floor_height)
        self.radius = float(radius)
        self.contact_height = (-math.inf if floor_height is None
                               else float(floor_height) + float(radius))
        self.restitution = float(restitution)
        # the velocity along the floor is multiplied by this at a contact: a bounce's
        # friction, without the spin it would trade with (1: frictionless)
        self.tangential_restitution = float(tangential_restitution)
        self.damping = float(damping)
        self.drag = float(drag)  # 1/m: quadratic air drag, acceleration -drag |v| v
        # Magnus lift from a constant spin (rad/s; one number in 2D, about the plane's
        # normal): acceleration magnus * spin x v, linear in v
        lift = None
        if magnus and spin is not None and np.any(np.asarray(spin, dtype=float)):
            lift = float(magnus) * cross_matrix(np.asarray(spin, dtype=float), self.dim)
        self._air = Air(self.drag, lift)
        self.integrated = bool(self.drag) or lift is not None  # no closed form: RK4
        self.rest_speed = float(rest_speed)
        self.name = name
        self._flight = LinearFlight(self.gravity, self.damping)

    # -- the protocol ---------------------------------------------------------------
    def step(self, state: np.ndarray, dt: float) -> np.ndarray:
        return self.step_with_events(state, dt)[0]

    def jacobian(self, state: np.ndarray, dt: float) -> np.ndarray:
        return self.step_and_jacobian(state, dt)[1]

    def step_and_jacobian(self, state, dt):
        record = []
        nominal, events, resting = self.step_with_events(state, dt, record)
        inside = float(self.up @ state[:self.dim]) < self.contact_height
        if not resting and not (inside and events):
            if self.integrated:  # the integrator chained its own transition matrix
                return nominal, time_flipped(record[0], dt)
            return nominal, saltation_jacobian(self, record, dt)
        return nominal, contact_jacobian(self, np.asarray(state, dtype=float), dt, nominal,
                                         events, resting, record)

    def affine_at(self, state, dt, margin=0.0):
        """Free flight's map where the step forwards stays `margin` above the contact
        height for every state within `margin` of this one (see free_steps)."""
        if not self.free_steps(np.asarray(state, dtype=float)[None], [dt], margin)[0]:
            return None
        return self._flight.affine_at(state, dt)

    def free_steps(self, states, dts, margin=0.0) -> np.ndarray:
        """Which steps are free flight within `margin`: the height is concave in time
        (unless falling faster than terminal speed), so its lowest point is an end; a margin
        on the position moves the height by it, on the velocity by a times it."""
        d = self.dim
        dts = np.asarray(dts, dtype=float)
        h0 = states[:, :d] @ self.up
        vn = states[:, d:] @ self.up
        coefficients = {dt: flight_coefficients(dt, self.damping) for dt in set(dts.tolist())}
        a = np.array([coefficients[dt][0] for dt in dts.tolist()])
        b = np.array([coefficients[dt][1] for dt in dts.tolist()])
        h1 = h0 + a * vn - b * self.g_norm
        free = (dts > 0.0) & (np.minimum(h0, h1) - self.contact_height > margin * (1.0 + a))
        if self.integrated:
            free[:] = False  # drag is not affine in the velocity (and lift not closed-form here)
        if self.damping > 0.0:
            free &= vn > -self.g_norm / self.damping
        return free

    # -- the physics ----------------------------------------------------------------
    def propagate(self, state: np.ndarray, t_s: np.ndarray, index: int) -> np.ndarray | None:
        """The states at every time of sorted `t_s` from `state` at t_s[index], forwards and
        backwards: what stepping from time to time gives (to round-off), with the flight
        between contacts in closed form, a Python loop per contact rather than per time.
        None where there is no closed form (drag, lift), no floor, or the state starts
        inside the floor (a step meets the floor where that step starts, which only
        stepping reproduces): factors.rollout.propagate then steps."""
        if self.integrated or not math.isfinite(self.contact_height):
            return None
        t_s = np.asarray(t_s, dtype=float)
        state = np.asarray(state, dtype=float)
        d = self.dim
        p, v = state[:d], state[d:]
        if float(self.up @ p) < self.contact_height:
            return None
        out = np.empty((len(t_s), 2 * d))
        out[index] = state
        e, e_t = self.restitution, self.tangential_restitution
        if index + 1 < len(t_s):
            ahead = self._flights(p, v, t_s[index + 1:] - t_s[index], self.damping, (e, e_t))
            if ahead is None:
                return None
            out[index + 1:] = ahead
        if index > 0:  # the time-reversed system, as step_with_events runs it backwards
            back = tuple(1.0 / c if c > 0.0 else 0.0 for c in (e, e_t))
            behind = self._flights(p, -v, t_s[index] - t_s[:index][::-1], -self.damping, back)
            if behind is None:
                return None
            behind[:, d:] *= -1.0
            out[:index] = behind[::-1]
        return out

    def _flights(self, p, v, taus, damping, bounce):
        """The states at the increasing times `taus` (s, > 0) after (p, v): closed-form
        flight from each contact to the next, the contacts as `_advance` makes them; a
        time that falls on a contact gets the state after it. None past MAX_EVENTS."""
        up, g_n, g_tan = self.up, -self.g_norm, self.g_tan
        out = np.empty((len(taus), 2 * self.dim))
        floor = self.contact_height
        h, vn = float(up @ p), float(up @ v)
        p_tan, v_tan = p - h * up, v - vn * up
        t0, i, events, resting = 0.0, 0, 0, False
        horizon = float(taus[-1])
        while i < len(taus):
            if resting:
                self._roll(out[i:], p_tan, v_tan, taus[i:] - t0, damping, bounce[1])
                break
            t_hit = time_to_contact(h - floor, vn, horizon - t0, damping, self.g_norm)
            end = len(taus) if t_hit is None else int(np.searchsorted(taus, t0 + t_hit, "left"))
            if end > i:
                a, b, decay = flight_coefficients_of(taus[i:end] - t0, damping)
                heights = h + a * vn + b * g_n
                out[i:end, :self.dim] = (p_tan + a[:, None] * v_tan + b[:, None] * g_tan
                                         + heights[:, None] * up)
                out[i:end, self.dim:] = ((decay[:, None] * v_tan + a[:, None] * g_tan)
                                         + (decay * vn + a * g_n)[:, None] * up)
                i = end
            if t_hit is None:
                break
            a, b, decay = flight_coefficients(t_hit, damping)
            vn = decay * vn + a * g_n
            p_tan, v_tan = p_tan + a * v_tan + b * g_tan, decay * v_tan + a * g_tan
            events += 1
            if events >= self.MAX_EVENTS:
                return None
            h = floor
            vn = -bounce[0] * vn
            v_tan = bounce[1] * v_tan
            if vn <= self.rest_speed:
                vn = 0.0
                resting = True
            t0 += t_hit
        return out

    def _roll(self, out, p_tan, v_tan, taus, damping, e_t):
        """States rolling on the floor (downhill if it is tilted) at `taus` after coming
        to rest. A step that starts at rest meets the floor at once, and that contact's
        tangential restitution `e_t` acts once per step: so, unless it is 1, time by time."""
        d, up, g_rest = self.dim, self.up, self.g_rest
        if e_t == 1.0:
            a, b, decay = flight_coefficients_of(taus, damping)
            out[:, :d] = p_tan + a[:, None] * v_tan + b[:, None] * g_rest + self.contact_height * up
            out[:, d:] = decay[:, None] * v_tan + a[:, None] * g_rest
            return
        start = 0.0
        for j, tau in enumerate(taus.tolist()):
            if j:
                v_tan = e_t * v_tan
            a, b, decay = flight_coefficients(tau - start, damping)
            p_tan, v_tan = p_tan + a * v_tan + b * g_rest, decay * v_tan + a * g_rest
            out[j, :d] = p_tan + self.contact_height * up
            out[j, d:] = v_tan
            start = tau

    def step_with_events(self, state: np.ndarray, dt: float,
                         record: list | None = None) -> tuple[np.ndarray, int, bool]:
        """The state after dt, the number of contacts on the way, and whether it ends at
        rest; `record`, if given, receives the flights and contacts (for the Jacobian)."""
        d = self.dim
        p = np.asarray(state[:d], dtype=float)
        v = np.asarray(state[d:], dtype=float)
        if dt == 0.0:  # exactly: the split along the floor's normal would round
            if record is not None and self.integrated:
                record.append(np.eye(2 * d))
            return np.concatenate([p, v]), 0, False
        advance = self._advance_with_drag if self.integrated else self._advance
        if dt >= 0.0:
            bounce = (self.restitution, self.tangential_restitution)
            p, v, events, resting = advance(p, v, dt, self.damping, bounce, record, self._air)
            return np.concatenate([p, v]), events, resting
        back = tuple(1.0 / e if e > 0.0 else 0.0
                     for e in (self.restitution, self.tangential_restitution))
        p, v, events, resting = advance(p, -v, -dt, -self.damping, back, record,
                                        self._air.reversed())
        return np.concatenate([p, -v]), events, resting

    def _advance(self, p, v, duration, damping, bounce, record=None, air=None):
        up, g_n, g_tan = self.up, -self.g_norm, self.g_tan
        h = float(up @ p)
        vn = float(up @ v)
        # A ball found inside the floor (a noisy estimate can be) meets it where it is:
        # snapping it up to the floor would make the step jump with the sign of its speed.
        floor = min(self.contact_height, h)
        p_tan = p - h * up
        v_tan = v - vn * up
        t_left = duration
        events = 0
        resting = False
        while t_left > 0.0:
            if resting:  # rolling on the floor: downhill if it is tilted
                a, b, decay = flight_coefficients(t_left, damping)
                g_rest = self.g_rest
                p_tan, v_tan = p_tan + a * v_tan + b * g_rest, decay * v_tan + a * g_rest
                break
            t_hit = time_to_contact(h - floor, vn, t_left, damping, self.g_norm)
            t_fly = t_left if t_hit is None else t_hit
            a, b, decay = flight_coefficients(t_fly, damping)
            h, vn = h + a * vn + b * g_n, decay * vn + a * g_n
            p_tan, v_tan = p_tan + a * v_tan + b * g_tan, decay * v_tan + a * g_tan
            if record is not None:
                record.append(("fly", t_fly))
            if t_hit is None:
                break
            if record is not None:
                record.append(("contact", (v_tan + vn * up, bounce)))
            events += 1
            h = floor
            vn = -bounce[0] * vn
            v_tan = bounce[1] * v_tan
            if vn <= self.rest_speed or events >= self.MAX_EVENTS:
                vn = 0.0
                resting = True
            t_left -= t_hit
        return p_tan + h * up, v_tan + vn * up, events, resting

    def _advance_with_drag(self, p, v, duration, damping, bounce, record=None, air=None):
        """`_advance` under quadratic drag (and lift): RK4 on substeps (see MAX_SUBSTEP_S), a contact
        located inside its substep by root finding on the partial step's height, so it stays
        event-exact to the integrator's precision. `record`, if given, receives one item:
        the exact derivative of the discrete map (RK4's own chained with a saltation matrix
        at each contact); not kept while the ball rests on the floor."""
        d, up = self.dim, self.up
        floor = min(self.contact_height, float(up @ p))  # inside the floor: meet it there
        jac = np.eye(2 * d) if record is not None else None
        t_left, events, resting = float(duration), 0, False
        while t_left > 0.0:
            if resting:
                p, v = self._slide_with_drag(p, v, t_left, damping, air)
                break
            hit = None
            # on (or in) the floor and not leaving it: a contact now, as the closed form
            # has it (a ball set down at rest rests, rather than sinking a substep first)
            if float(up @ p) - floor <= 0.0 and float(up @ v) <= 0.0:
                hit = 0.0
            while t_left > 0.0 and hit is None:
                h = min(self._substep(v, air), t_left)
                gap0 = float(up @ p) - floor
                p1, v1, m = rk4_step(p, v, h, self.gravity, damping, air, jac is not None)
                # through the floor from above, or from on it (a ball leaving it slower
                # than a substep's fall lands again inside the substep)
                if float(up @ p1) - floor < 0.0 and (gap0 >= 0.0 or float(up @ v) < 0.0):
                    hit = contact_within(p, v, h, self.gravity, damping, air, up, floor)
                    p1, v1, m = rk4_step(p, v, hit, self.gravity, damping, air, jac is not None)
                if jac is not None:
                    jac = m @ jac
                p, v = p1, v1
                t_left -= h if hit is None else hit
            if hit is None:
                break
            events += 1
            vn = float(up @ v)
            p = p + (floor - float(up @ p)) * up  # exactly on the floor
            e, e_t = bounce
            v_plus = bounced(v, up, e, e_t)
            if jac is not None and vn != 0.0:  # the saltation matrix, as in saltation_jacobian
                reflect = np.eye(2 * d)
                reflect[d:, d:] = e_t * np.eye(d) - (e + e_t) * np.outer(up, up)
                field_minus = np.concatenate([v, drag_acceleration(v, self.gravity, damping, air)])
                field_plus = np.concatenate([v_plus, drag_acceleration(v_plus, self.gravity, damping, air)])
                jump = field_plus - reflect @ field_minus
                jac = reflect @ jac + np.outer(jump, up @ jac[:d]) / vn
            v = v_plus
            if -e * vn <= self.rest_speed or events >= self.MAX_EVENTS:
                v = v - float(up @ v) * up
                resting = True
            t_left = max(t_left, 0.0)
        if record is not None:
            record.append(jac)
        return p, v, events, resting

    def _slide_with_drag(self, p, v, duration, damping, air):
        """On the floor: the motion along it under gravity's downhill part and drag (lift
        off: the floor holds the ball)."""
        up = self.up
        air = Air(air.drag, None)
        while duration > 0.0:
            h = min(self._substep(v, air), duration)
            p, v, _ = rk4_step(p, v, h, self.g_rest, damping, air, False)
            v = v - float(up @ v) * up  # rounding only: the field has no normal part
            duration -= h
        return p, v

    def _substep(self, v, air):
        """RK4's substep: at most MAX_SUBSTEP_S, and short enough that drag (and lift)
        change the velocity by at most DRAG_SUBSTEP_CHANGE of itself (backwards in time the
        speed grows)."""
        rate = abs(air.drag) * math.sqrt(float(v @ v)) + air.lift_rate
        return min(self.MAX_SUBSTEP_S, self.DRAG_SUBSTEP_CHANGE / rate) if rate > 0.0 else self.MAX_SUBSTEP_S

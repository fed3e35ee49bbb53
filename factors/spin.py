"""A spinning ball that bounces with friction: the spin is part of the state, [p, v, w]
(3D, rad/s), because a bounce with Coulomb friction trades the ball's spin and its speed
along the floor (a table-tennis ball's topspin grows at the table, its slide slows). In
flight the spin is constant and acts through Magnus lift, with quadratic drag:

    p' = v,   v' = g - damping v - drag |v| v + magnus (w x v),   w' = 0

integrated by classical RK4 (the exact derivative of the discrete map for the Jacobian),
each contact located inside its substep to the integrator's precision. At a contact the
rigid-body impact of a sphere (I = inertia m r^2; a shell's 2/3) with Coulomb friction
(Nakashima et al. 2010, as TT3D's reconstruction has it): the contact point slips at u,
the normal speed is reversed times `restitution`, and the tangential impulse per mass is

    j = -min(friction (1 + e) |v_n|, (1 + tangential_restitution) kappa |u|) u / |u|,

kappa = inertia / (1 + inertia): sliding through the contact where friction runs out
first, rolling at its end where it does not (a positive tangential restitution lets the
slip reverse); the impulse turns the spin by -(n x j) / (inertia r). The Jacobian through a
contact is the saltation matrix of this map. A ball whose bounce dies out rests and rolls
on the floor without slipping. The model runs forwards only (the friction map has no
simple inverse): its rollouts start at the earliest time, and RANSAC's guesses come from
`surrogate`, the frictionless bounce of the same world."""

from __future__ import annotations

import math

import numpy as np

from factors.air import (Air, contact_within, cross_matrix, drag_acceleration,
                         drag_acceleration_jacobian, rk4_floats, rk4_stages)
from factors.bounce import Bounce
from factors.jacobians import DEFAULT_STEP, FactorError

SHELL = 2.0 / 3.0  # I / (m r^2) of a thin spherical shell: a table-tennis ball
# The spin's own noise in a local model's dynamics factor: a random walk of this many rad/s
# per root second (the spin changes at a bounce through the model, and by little otherwise)
SPIN_WALK = 10.0


class SpinningBall:
    MAX_EVENTS = 1_000
    # RK4's substeps: at most MAX_SUBSTEP_S, and short enough that drag and lift change the
    # velocity by at most DRAG_SUBSTEP_CHANGE of itself; its error per substep goes as that
    # change to the fifth, under a micrometre over a table-tennis flight (tests/factors/
    # test_spin.py holds it to solve_ivp at 1e-6 m), and a rollout costs half the 0.01/0.02
    # the frictionless bounce keeps
    MAX_SUBSTEP_S = 0.02
    DRAG_SUBSTEP_CHANGE = 0.05
    fd_step = DEFAULT_STEP  # its map is analytic: parameters' slopes at a small step

    def __init__(self, gravity, floor_height: float | None, radius: float, restitution: float,
                 friction: float, drag: float = 0.0, magnus: float = 0.0, damping: float = 0.0,
                 floor_normal=None, inertia: float = SHELL, tangential_restitution: float = 0.0,
                 spin=(0.0, 0.0, 0.0), rest_speed: float = 1e-3, name: str = "spin"):
        self.gravity = np.asarray(gravity, dtype=float)
        if self.gravity.size != 3:
            raise ValueError("the spinning ball is 3D: gravity needs 3 numbers")
        self.dim, self.state_dim = 3, 9
        self.surrogate = Bounce(gravity, floor_height, radius, restitution, damping, drag=drag,
                                floor_normal=floor_normal)
        self.up = self.surrogate.up
        self.contact_height = self.surrogate.contact_height
        self.g_tan = self.surrogate.g_tan
        self.radius, self.inertia = float(radius), float(inertia)
        self.restitution, self.friction = float(restitution), float(friction)
        self.tangential_restitution = float(tangential_restitution)
        self.drag, self.magnus, self.damping = float(drag), float(magnus), float(damping)
        self.spin = np.asarray(spin, dtype=float)  # what a state without spin starts with
        self.rest_speed = float(rest_speed)
        self.name = name
        self.simulations = 0  # rollouts run

    # -- the protocol ----------------------------------------------------------------
    def step(self, state: np.ndarray, dt: float) -> np.ndarray:
        return self._advance(np.asarray(state, dtype=float), dt, False)[0]

    def jacobian(self, state: np.ndarray, dt: float) -> np.ndarray:
        return self.step_and_jacobian(state, dt)[1]

    def step_and_jacobian(self, state, dt):
        return self._advance(np.asarray(state, dtype=float), dt, True)

    def rollout(self, state: np.ndarray, t_s: np.ndarray, with_jacobians: bool = False):
        """States at every sorted time of `t_s` from `state` at t_s[0], and if asked
        d state_k / d state, chained step by step."""
        state = self.lift(state)
        self.simulations += 1
        states = [state]
        jacobians = [np.eye(9)] if with_jacobians else None
        for dt in np.diff(np.asarray(t_s, dtype=float)).tolist():
            nxt, jac = self._advance(states[-1], dt, with_jacobians)
            states.append(nxt)
            if with_jacobians:
                jacobians.append(jac @ jacobians[-1])
        return np.array(states), None if jacobians is None else np.array(jacobians)

    def lift(self, state: np.ndarray) -> np.ndarray:
        """A state as this model's: one of position and velocity (the surrogate's) gets the
        configured spin."""
        state = np.asarray(state, dtype=float)
        return state if state.size == 9 else np.concatenate([state[:6], self.spin])

    def extra_covariance(self, dt: float, contact_q: float | None = None) -> np.ndarray:
        """The spin's part of a local dynamics factor's covariance over dt (see SPIN_WALK).
        With `contact_q`, a step on the floor with that white-noise intensity: the forces
        the model misses there act at the contact point, and turn the spin as they move the
        ball (a tangential impulse j turns it by n x j / (inertia r)); a velocity noise of
        q dt along the floor is a spin noise of q dt / r^2 about the floor's axes (the
        rolling ball's n x v / r). From SPIN_WALK alone a real soft ball's landing and roll
        held the spin to the rigid model's, and the states on the floor 30 cm off their
        observations (real throw 1 with friction 0.5)."""
        covariance = SPIN_WALK ** 2 * abs(dt) * np.eye(3)
        if contact_q is not None:
            across = np.eye(3) - np.outer(self.up, self.up)
            covariance = covariance + contact_q * abs(dt) / self.radius ** 2 * across
        return covariance

    # -- the physics -----------------------------------------------------------------
    def _advance(self, x: np.ndarray, dt: float, with_jacobian: bool):
        if dt < 0.0:
            raise FactorError(f"the spinning ball runs forwards only (a step of {dt} s)")
        if x.size != 9 or not np.all(np.isfinite(x)):
            raise FactorError(f"{self.name}: a state of 9 finite numbers, not {x}")
        # a ball found inside the floor (a noisy estimate can be) meets it where it is: that
        # floor moves with the state's height (d floor / d x, for the Jacobian)
        up, height = self.up, float(self.up @ x[:3])
        floor = min(self.contact_height, height)
        jac, floor_row = (np.eye(9), np.zeros(9)) if with_jacobian else (None, None)
        if with_jacobian and height < self.contact_height:
            floor_row[:3] = up
        t_left, events = float(dt), 0
        resting = self._resting(x, floor)
        while t_left > 0.0:
            if resting:  # the bounce died out: rolling on the floor for the rest of the step
                return self._roll(x, t_left, floor, jac, floor_row)
            hit = None
            if float(up @ x[:3]) - floor <= 0.0 and float(up @ x[3:6]) < 0.0:
                hit = 0.0
            while t_left > 0.0 and hit is None:
                air = self._air(x[6:])
                h = min(self._substep(x[3:6], air), t_left)
                gap0 = float(up @ x[:3]) - floor
                x1, m = self._rk4(x, h, with_jacobian)
                if float(up @ x1[:3]) - floor < 0.0 and (gap0 >= 0.0 or float(up @ x[3:6]) < 0.0):
                    hit = contact_within(x[:3], x[3:6], h, self.gravity, self.damping, air, up,
                                         floor)
                    x1, m = self._rk4(x, hit, with_jacobian)
                if jac is not None:
                    jac = m @ jac
                x = x1
                t_left -= h if hit is None else hit
            if hit is None:
                break
            events += 1
            x = x.copy()
            x[:3] += (floor - float(up @ x[:3])) * up  # exactly on the floor
            x, jac, resting = self._bounced(x, jac, floor_row)
            resting = resting or events >= self.MAX_EVENTS  # ever smaller hops: at rest
            t_left = max(t_left, 0.0)
        return x, jac

    def _air(self, w) -> Air:
        lift = self.magnus * cross_matrix(w, 3) if self.magnus else None
        return Air(self.drag, lift)

    def _substep(self, v, air) -> float:
        rate = abs(air.drag) * math.sqrt(float(v @ v)) + air.lift_rate
        if rate <= 0.0:
            return self.MAX_SUBSTEP_S
        return min(self.MAX_SUBSTEP_S, self.DRAG_SUBSTEP_CHANGE / rate)

    def _rk4(self, x, h, with_jacobian):
        """One RK4 step of (p, v, w) with w constant, and its 9 x 9 derivative if asked."""
        p, v, w = x[:3], x[3:6], x[6:]
        air, g, d = self._air(w), self.gravity, self.damping
        if not with_jacobian:
            lift = None if air.lift is None else air.lift.ravel().tolist()
            p1, v1 = rk4_floats(p.tolist(), v.tolist(), h, g.tolist(), d, air.drag, lift)
            return np.array(p1 + v1 + w.tolist()), None
        (v2, v3, v4), (k1, k2, k3, k4) = rk4_stages(v, h, g, d, air)
        out = np.concatenate([p + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4),
                              v + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), w])
        eye = np.eye(3)
        # Each stage's velocity u and acceleration k = a(u, w) as 3 x 3 blocks of their
        # derivatives by v and by w: dk/dv = J(u) du/dv, dk/dw = J(u) du/dw + L(u), the lift
        # magnus w x v = -magnus [v]x w making L.
        def stage(u, du_dv, du_dw):
            jac = drag_acceleration_jacobian(u, d, air, eye)
            return jac @ du_dv, jac @ du_dw - self.magnus * cross_matrix(u, 3)
        zero = np.zeros((3, 3))
        a1, b1 = stage(v, eye, zero)
        a2, b2 = stage(v2, eye + 0.5 * h * a1, 0.5 * h * b1)
        a3, b3 = stage(v3, eye + 0.5 * h * a2, 0.5 * h * b2)
        a4, b4 = stage(v4, eye + h * a3, h * b3)
        m = np.eye(9)
        # the position's stage velocities: u1 = v, u2 = v + h/2 k1, u3 = v + h/2 k2, u4 = v + h k3
        m[:3, 3:6] = h * eye + (h * h / 6.0) * (a1 + a2 + a3)
        m[:3, 6:] = (h * h / 6.0) * (b1 + b2 + b3)
        m[3:6, 3:6] = eye + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        m[3:6, 6:] = (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        return out, m

    def rebound(self, v: np.ndarray, w: np.ndarray, with_jacobian: bool = False):
        """(v', w') after a contact with the floor, and if asked d (v', w') / d (v, w)."""
        n, r, alpha = self.up, self.radius, self.inertia
        e, mu, e_t = self.restitution, self.friction, self.tangential_restitution
        kappa = alpha / (1.0 + alpha)
        vn = float(n @ v)
        across = np.eye(3) - np.outer(n, n)
        n_cross = cross_matrix(n, 3)
        u = across @ v + r * (n_cross @ w)  # the contact point's slip (it is at -r n)
        speed = float(np.linalg.norm(u))
        slide, roll = mu * (1.0 + e) * abs(vn), (1.0 + e_t) * kappa * speed
        u_hat = u / speed if speed > 0.0 else np.zeros(3)
        j = -min(slide, roll) * u_hat
        v_out = across @ v + j - e * vn * n
        w_out = w - (n_cross @ j) / (alpha * r)
        if not with_jacobian:
            return v_out, w_out
        du = np.hstack([across, r * n_cross])  # d u / d (v, w)
        if slide < roll:
            turn = (np.eye(3) - np.outer(u_hat, u_hat)) / speed
            dj = -slide * turn @ du
            dj[:, :3] -= mu * (1.0 + e) * math.copysign(1.0, vn) * np.outer(u_hat, n)
        else:
            dj = -(1.0 + e_t) * kappa * du
        dv = np.hstack([across - e * np.outer(n, n), np.zeros((3, 3))]) + dj
        dw = np.hstack([np.zeros((3, 3)), np.eye(3)]) - (n_cross @ dj) / (alpha * r)
        return v_out, w_out, np.vstack([dv, dw])

    def _bounced(self, x, jac, floor_row):
        """The state after a contact (on the floor already), the Jacobian through it (the
        map's, with the saltation term for the contact's timing: the gap to a floor that
        moves by `floor_row` with the start), and whether the bounce died out."""
        v, w = x[3:6], x[6:]
        if jac is None:
            v_out, w_out = self.rebound(v, w)
        else:
            v_out, w_out, d_map = self.rebound(v, w, True)
            M = np.eye(9)
            M[3:, 3:] = d_map
            field = lambda vel, spin: np.concatenate([vel, drag_acceleration(
                vel, self.gravity, self.damping, self._air(spin)), np.zeros(3)])
            vn = float(self.up @ v)
            if vn != 0.0:
                jump = field(v_out, w_out) - M @ field(v, w)
                jac = M @ jac + np.outer(jump, self.up @ jac[:3] - floor_row) / vn
            else:
                jac = M @ jac
        out = np.concatenate([x[:3], v_out, w_out])
        return out, jac, float(self.up @ v_out) <= self.rest_speed  # died out: at rest

    def _resting(self, x, floor: float) -> bool:
        """On the floor with no speed along its normal (as a bounce that died out leaves it)."""
        if not math.isfinite(floor):
            return False
        up, scale = self.up, max(1.0, float(np.abs(x[:3]).max()))
        return (abs(float(up @ x[:3]) - floor) <= 1e-9 * scale
                and abs(float(up @ x[3:6])) <= 1e-12 * max(1.0, float(np.abs(x[3:6]).max())))

    def _roll(self, x, duration, floor, jac, floor_row):
        """Rolling on the floor: downhill with gravity's part along it over 1 + inertia,
        slowed by drag, without slipping; its Jacobian by central differences of the whole
        roll (resting is a kink of the map: a hair higher, the ball drops and bounces), and
        the floor's own move with the start (`floor_row`)."""
        out = self._rolled(x, duration, floor)
        if jac is None:
            return out, None
        columns = []
        for j in range(9):
            h = DEFAULT_STEP * max(1.0, abs(x[j]))
            plus, minus = x.copy(), x.copy()
            plus[j] += h
            minus[j] -= h
            columns.append((self._rolled(plus, duration, floor)
                            - self._rolled(minus, duration, floor)) / (2.0 * h))
        along_floor = np.zeros(9)  # d out / d floor: the position moves with it
        along_floor[:3] = self.up
        return out, np.column_stack(columns) @ jac + np.outer(along_floor, floor_row)

    def _rolled(self, x, duration, floor):
        up, g_roll = self.up, self.g_tan / (1.0 + self.inertia)
        p = x[:3] - (float(up @ x[:3]) - floor) * up
        v = x[3:6] - float(up @ x[3:6]) * up
        air = Air(self.drag, None)
        while duration > 0.0:
            h = min(self._substep(v, air), duration)
            k = lambda u: g_roll - (self.damping + self.drag * math.sqrt(float(u @ u))) * u
            k1 = k(v)
            k2 = k(v + 0.5 * h * k1)
            k3 = k(v + 0.5 * h * k2)
            k4 = k(v + h * k3)
            p = p + h * v + (h * h / 6.0) * (k1 + k2 + k3)
            v = v + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            v = v - float(up @ v) * up
            duration -= h
        return np.concatenate([p, v, np.cross(up, v) / self.radius])  # rolling: no slip

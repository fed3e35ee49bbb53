"""The air: quadratic drag (acceleration -drag |v| v) and Magnus lift from a constant spin
(magnus spin x v, linear in v) have no closed form, so flight under them is integrated by
classical RK4, with the exact derivative of the discrete map for the Jacobians, and a
contact with the floor is located inside its substep by root finding on the partial
step's height (`contact_within`), so that it stays event-exact to the integrator's
precision."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Air(NamedTuple):
    """What the air does: quadratic drag (1/m) and lift, the matrix of the acceleration
    linear in v (Magnus: magnus [spin]x), or None."""

    drag: float
    lift: np.ndarray | None

    def reversed(self) -> "Air":
        """The time-reversed system's (velocity negated): both change sign."""
        return Air(-self.drag, None if self.lift is None else -self.lift)

    @property
    def lift_rate(self) -> float:
        return 0.0 if self.lift is None else float(np.abs(self.lift).max())


def cross_matrix(spin: np.ndarray, dim: int) -> np.ndarray:
    """[spin]x: spin x v as a matrix on v; in 2D spin is about the plane's normal."""
    if dim == 2:
        w = float(np.ravel(spin)[0])
        return np.array([[0.0, -w], [w, 0.0]])
    wx, wy, wz = spin
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def drag_acceleration(v, gravity, damping, air):
    a = gravity - (damping + air.drag * math.sqrt(float(v @ v))) * v
    return a if air.lift is None else a + air.lift @ v


def drag_acceleration_jacobian(v, damping, air, eye):
    speed = math.sqrt(float(v @ v))
    jac = -(damping + air.drag * speed) * eye
    if speed > 0.0:
        jac -= (air.drag / speed) * (v[:, None] * v[None, :])
    return jac if air.lift is None else jac + air.lift


EYES = {2: np.eye(2), 3: np.eye(3)}


def rk4_stages(v, h, gravity, damping, air):
    """RK4's stage velocities after the first, (v2, v3, v4), and its four accelerations."""
    k1 = drag_acceleration(v, gravity, damping, air)
    v2 = v + 0.5 * h * k1
    k2 = drag_acceleration(v2, gravity, damping, air)
    v3 = v + 0.5 * h * k2
    k3 = drag_acceleration(v3, gravity, damping, air)
    v4 = v + h * k3
    k4 = drag_acceleration(v4, gravity, damping, air)
    return (v2, v3, v4), (k1, k2, k3, k4)


def rk4_step(p, v, h, gravity, damping, air, with_jacobian):
    """One classical RK4 step of p' = v, v' = g - damping v - drag |v| v + lift v; with the
    exact derivative of this discrete map if asked (the field does not depend on p)."""
    if not with_jacobian and v.size == 3:
        lift = None if air.lift is None else air.lift.ravel().tolist()
        p1, v1 = rk4_floats(p.tolist(), v.tolist(), h, gravity.tolist(), damping, air.drag, lift)
        return np.array(p1), np.array(v1), None
    (v2, v3, v4), (k1, k2, k3, k4) = rk4_stages(v, h, gravity, damping, air)
    p1 = p + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v1 = v + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if not with_jacobian:
        return p1, v1, None
    d = v.size
    eye = EYES[d] if d in EYES else np.eye(d)
    j1 = drag_acceleration_jacobian(v, damping, air, eye)
    j2 = drag_acceleration_jacobian(v2, damping, air, eye) @ (eye + 0.5 * h * j1)
    j3 = drag_acceleration_jacobian(v3, damping, air, eye) @ (eye + 0.5 * h * j2)
    j4 = drag_acceleration_jacobian(v4, damping, air, eye) @ (eye + h * j3)
    m = np.zeros((2 * d, 2 * d))
    m[:d, :d] = eye
    m[:d, d:] = h * eye + (h * h / 6.0) * (j1 + j2 + j3)
    m[d:, d:] = eye + (h / 6.0) * (j1 + 2.0 * j2 + 2.0 * j3 + j4)
    return p1, v1, m


def _acceleration_floats(v, g, damping, drag, lift):
    vx, vy, vz = v
    s = damping + drag * math.sqrt(vx * vx + vy * vy + vz * vz)
    ax, ay, az = g[0] - s * vx, g[1] - s * vy, g[2] - s * vz
    if lift is not None:
        ax += lift[0] * vx + lift[1] * vy + lift[2] * vz
        ay += lift[3] * vx + lift[4] * vy + lift[5] * vz
        az += lift[6] * vx + lift[7] * vy + lift[8] * vz
    return ax, ay, az


def rk4_floats(p, v, h, g, damping, drag, lift):
    """rk4_step in 3D without the Jacobian, on plain floats (lists of 3; `lift` the 9
    numbers of its matrix, row by row, or None): the same arithmetic, free of numpy's
    per-call cost, for the many steps that shooting and root finding take."""
    k1 = _acceleration_floats(v, g, damping, drag, lift)
    v2 = [v[i] + 0.5 * h * k1[i] for i in range(3)]
    k2 = _acceleration_floats(v2, g, damping, drag, lift)
    v3 = [v[i] + 0.5 * h * k2[i] for i in range(3)]
    k3 = _acceleration_floats(v3, g, damping, drag, lift)
    v4 = [v[i] + h * k3[i] for i in range(3)]
    k4 = _acceleration_floats(v4, g, damping, drag, lift)
    p1 = [p[i] + (h / 6.0) * (v[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]) for i in range(3)]
    v1 = [v[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(3)]
    return p1, v1


def contact_within(p, v, h, gravity, damping, air, up, floor):
    """The length tau in (0, h] of the partial RK4 step that ends on the floor (its height
    crosses it within the step): regula falsi (Illinois) on the partial step's height."""
    def gap(tau):
        return float(up @ rk4_step(p, v, tau, gravity, damping, air, False)[0]) - floor
    lo, hi = 0.0, h
    f_lo, f_hi = float(up @ p) - floor, gap(h)
    if f_lo < 0.0 or (f_lo == 0.0 and float(up @ v) <= 0.0):
        return 0.0  # on the floor and moving into it: contact now
    side = 0
    for _ in range(100):
        tau = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not lo < tau < hi:
            tau = 0.5 * (lo + hi)
        f = gap(tau)
        if f > 0.0:
            lo, f_lo = tau, f
            if side == 1:
                f_hi *= 0.5
            side = 1
        else:
            hi, f_hi = tau, f
            if side == -1:
                f_lo *= 0.5
            side = -1
        if hi - lo <= 4e-16 * max(1.0, hi) or f == 0.0:
            break
    return hi

"""pybullet as the dynamics model (the paper's section III): a ball in a world of a floor
plane and static boxes, simulated forwards only. `BulletSimulator` owns one pybullet world
on its own DIRECT client and does reset + step + read; `BulletDynamics` puts it behind the
`DynamicsModel` protocol (a step, its Jacobian by central differences) and makes it a
`ForwardSimulator` (factors.capabilities), as the global parametrisation needs: a whole
rollout from the earliest time with its Jacobian from perturbed rollouts. 2D worlds run in
pybullet's x-z plane.

The engine settings are chosen so that the simulation is the configured physics, which
pybullet's defaults are not (measured; docs/design.md, "Known traps"): the floor's and
boxes' restitutions are 1 by default because pybullet multiplies them with the ball's; a
zero contact processing threshold and a zero restitution velocity threshold so that every
impact bounces with the configured restitution at every speed (the default threshold
makes a ball thrown at 7 m/s land dead); zero ERP so that penetration is never pushed out
as extra rebound speed (at 1 kHz the default added 6% to the restitution); no warm
starting, so that a step depends only on the state it starts from, never on the calls
before it; maximal coordinates, where pybullet's damping is exponential decay. Velocities
are handed to pybullet half a substep behind (leapfrog), which makes its semi-implicit
Euler exact in free flight instead of off by g h t / 2 (6 cm over 3 s at 240 Hz)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from factors.jacobians import FactorError
from factors.native import native_stderr_silenced

with native_stderr_silenced():  # pybullet prints its build time to stderr on import
    import pybullet

# Substeps are chosen as a variable-step integrator with event detection would: a frame
# whose free-flight sweep (grown by CLEARANCE_M) touches nothing is one substep, exact
# with leapfrog velocities, or substeps of FREE_SUBSTEP_S under damping (pybullet damps
# once per substep; drag is a force each substep); any other frame is checked likewise in chunks of CHUNK_S, and a chunk
# that touches something runs in contact substeps. An impact is found up to one substep h
# late, so the rebound starts up to (1 + e) |v_n| h off: h is chosen per chunk to keep that
# under IMPACT_ERROR_M (v_n the speed toward the floor, or the whole speed near a box),
# between MIN_SUBSTEP_S and REST_SUBSTEP_S. A ball resting on the floor hops by g h^2 every
# substep (every impact bounces), so REST_SUBSTEP_S bounds its speed noise, g h = 5 mm/s.
# Measured: 1.1 us a substep.
IMPACT_ERROR_M = 5e-4
MIN_SUBSTEP_S = 1.0 / 32000.0
REST_SUBSTEP_S = 1.0 / 2000.0
FREE_SUBSTEP_S = 1.0 / 1000.0
CHUNK_S = 1.0 / 240.0
CLEARANCE_M = 1e-3
# The simulated map is smooth only between impacts found at substep boundaries: its slope
# within one substep's cell ignores that an impact comes earlier or later (the saltation
# term; the sign of d height / d height after an elastic bounce comes out wrong). A
# difference step spanning many cells sees the physical slope: 1% of a 4 m coordinate is
# 80 cells of IMPACT_ERROR_M, a slope error of about 1%; free flight is
# affine in the state, so the large step costs nothing there.
FD_STEP = 1e-2
_OUT_OF_PLANE_HALF_EXTENT = 1e3  # a 2D box is a long 3D box across the y axis
_IDENTITY_QUATERNION = (0.0, 0.0, 0.0, 1.0)
_NEAR_FLOOR, _NEAR_BOX = 1, 2
_NO_SPIN = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Obstacle:
    """A static box; its restitution multiplies the ball's at a contact (pybullet's rule)."""

    center: tuple[float, ...]
    half_extents: tuple[float, ...]
    restitution: float = 1.0


@dataclass(frozen=True)
class BulletWorld:
    """Everything a simulator is built from, in the estimator's 2D or 3D world frame."""

    gravity: tuple[float, ...]
    floor_height: float | None  # along -gravity; None: no floor
    radius: float
    mass: float = 1.0
    restitution: float = 1.0
    friction: float = 0.0
    linear_damping: float = 0.0  # 1/s: dv/dt = -linear_damping * v
    drag: float = 0.0  # 1/m: quadratic air drag, dv/dt = -drag |v| v (a force each substep)
    boxes: tuple[Obstacle, ...] = ()
    impact_error_m: float = IMPACT_ERROR_M

    @property
    def dim(self) -> int:
        return len(self.gravity)


class BulletSimulator:
    """One pybullet world on its own DIRECT client (never the global connection). `run`
    resets the ball to a state and simulates it through successive durations. The ball's
    drag and restitution can be given per run: models that differ only in those (a
    parameter's perturbed values) share one world, whose building costs more than a
    rollout (about 50 ms against 15)."""

    def __init__(self, world: BulletWorld):
        self.world = world
        self.dim = world.dim
        self._pb = pybullet
        self._client = pybullet.connect(pybullet.DIRECT)
        self.substeps = 0  # pybullet steps taken: the benchmark's raw-rate unit
        self._h = None
        self._drag = world.drag
        self._restitution = world.restitution
        try:
            self._build()
        except Exception:
            self.close()
            raise

    def _to3(self, x) -> list[float]:
        # tolist: the same Python floats as float() of each entry, without a call per entry
        x = (np.asarray(x, dtype=float).tolist() if isinstance(x, np.ndarray)
             else [float(c) for c in x])
        return [x[0], 0.0, x[1]] if self.dim == 2 else x

    def _build(self):
        pb, c, w = self._pb, self._client, self.world
        self._gravity3 = np.array(self._to3(w.gravity))
        self._gravity_tuple = tuple(float(g) for g in self._gravity3)
        pb.setGravity(*self._gravity3, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSubSteps=0, restitutionVelocityThreshold=0.0, erp=0.0,
                                     contactERP=0.0, frictionERP=0.0, warmStartingFactor=0.0,
                                     contactSlop=0.0, deterministicOverlappingPairs=1,
                                     physicsClientId=c)
        g_norm = float(np.linalg.norm(self._gravity3))
        self._g_norm = g_norm
        self._up3 = -self._gravity3 / g_norm if g_norm > 0 else np.array([0.0, 0.0, 1.0])
        self._up3_tuple = tuple(float(u) for u in self._up3)
        self._floor = w.floor_height
        if w.floor_height is not None:
            shape = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=list(self._up3),
                                            physicsClientId=c)
            floor = pb.createMultiBody(0.0, shape, basePosition=list(w.floor_height * self._up3),
                                       physicsClientId=c)
            self._surface(floor, 1.0)
        self._box_bounds = []
        for box in w.boxes:
            half = np.array(self._to3(box.half_extents))
            if self.dim == 2:
                half[1] = _OUT_OF_PLANE_HALF_EXTENT
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half), physicsClientId=c)
            center = np.array(self._to3(box.center))
            body = pb.createMultiBody(0.0, shape, basePosition=list(center), physicsClientId=c)
            self._surface(body, box.restitution)
            self._box_bounds.append((tuple(center - half), tuple(center + half)))
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=w.radius, physicsClientId=c)
        self._ball = pb.createMultiBody(w.mass, shape, basePosition=[0.0, 0.0, 1e6],
                                        useMaximalCoordinates=True, physicsClientId=c)
        # pybullet decays velocity by (1 - d) per second of simulated time on maximal bodies
        self._surface(self._ball, w.restitution,
                      linearDamping=-math.expm1(-w.linear_damping), angularDamping=0.0)

    def _surface(self, body, restitution, **extra):
        self._pb.changeDynamics(body, -1, restitution=restitution,
                                lateralFriction=self.world.friction, rollingFriction=0.0,
                                spinningFriction=0.0, contactProcessingThreshold=0.0,
                                physicsClientId=self._client, **extra)

    def shares_bodies_with(self, world: BulletWorld) -> bool:
        """Whether `world` is this one but for the ball's drag and restitution."""
        plain = lambda w: replace(w, drag=0.0, restitution=0.0)
        return plain(world) == plain(self.world)

    def run(self, state: np.ndarray, durations, drag: float | None = None,
            restitution: float | None = None) -> np.ndarray:
        """The states after each of the successive `durations` (seconds, >= 0), from
        `state` = [p_world, v_world]; the world's drag and restitution unless given."""
        self._drag = self.world.drag if drag is None else float(drag)
        restitution = self.world.restitution if restitution is None else float(restitution)
        if restitution != self._restitution:
            self._pb.changeDynamics(self._ball, -1, restitution=restitution,
                                    physicsClientId=self._client)
            self._restitution = restitution
        d = self.dim
        p3 = self._to3(state[:d])
        v3 = self._to3(state[d:])
        rows = []
        for dt in durations.tolist() if isinstance(durations, np.ndarray) else durations:
            dt = float(dt)
            if not dt >= 0.0:
                raise FactorError(f"the bullet model runs forwards only (a step of {dt} s)")
            if dt > 0.0:
                p3, v3 = self._frame(p3, v3, dt)
            rows.append((*p3, *v3))
        out = np.array(rows, dtype=float).reshape(len(rows), 6)
        if d == 2:
            out = out[:, [0, 2, 3, 5]]
        if not np.isfinite(out).all():
            raise FactorError("the bullet simulation produced non-finite values")
        return out

    def _frame(self, p3, v3, dt):
        """One frame: whole if its sweep is clear, else in chunks of at most CHUNK_S, each
        whole if clear, else in contact substeps."""
        if not self._touches(p3, v3, dt):
            return self._simulate(p3, v3, dt, self._free_substeps(dt))
        chunks = max(1, math.ceil(dt / CHUNK_S - 1e-9))
        length = dt / chunks
        for _ in range(chunks):
            near = self._touches(p3, v3, length)
            if near:
                h = self._contact_substep(v3, near)
                n = max(1, math.ceil(length / h - 1e-9))
            else:
                n = self._free_substeps(length)
            p3, v3 = self._simulate(p3, v3, length, n)
        return p3, v3

    def _contact_substep(self, v3, near) -> float:
        if near == _NEAR_FLOOR:
            u = self._up3_tuple
            speed = abs(u[0] * v3[0] + u[1] * v3[1] + u[2] * v3[2])
        else:
            speed = math.sqrt(v3[0] ** 2 + v3[1] ** 2 + v3[2] ** 2)
        return self.contact_substep(speed)

    def contact_substep(self, speed: float) -> float:
        """The substep for a chunk that may hold an impact at `speed` (m/s)."""
        rebound = (1.0 + self._restitution) * speed
        h = self.world.impact_error_m / rebound if rebound > 0.0 else REST_SUBSTEP_S
        return min(max(h, MIN_SUBSTEP_S), REST_SUBSTEP_S)

    def _free_substeps(self, dt):
        if self.world.linear_damping > 0.0 or self._drag > 0.0:
            return max(1, math.ceil(dt / FREE_SUBSTEP_S - 1e-9))
        return 1

    def _simulate(self, p3, v3, dt, n):
        """n pybullet steps over dt from (p3, v3), the velocity handed over half a step
        behind and read back half a step ahead (leapfrog)."""
        pb, c, ball = self._pb, self._client, self._ball
        h = dt / n
        if h != self._h:
            pb.setPhysicsEngineParameter(fixedTimeStep=h, physicsClientId=c)
            self._h = h
        gx, gy, gz = self._gravity_tuple
        half = 0.5 * h
        spin = _NO_SPIN if self.world.friction == 0.0 else self._spin(p3, v3)
        pb.resetBasePositionAndOrientation(ball, p3, _IDENTITY_QUATERNION, physicsClientId=c)
        pb.resetBaseVelocity(ball, (v3[0] - half * gx, v3[1] - half * gy, v3[2] - half * gz),
                             spin, physicsClientId=c)
        step = pb.stepSimulation
        if self._drag > 0.0:
            self._drag_steps(n)
        else:
            for _ in range(n):
                step(physicsClientId=c)
        self.substeps += n
        p3 = pb.getBasePositionAndOrientation(ball, physicsClientId=c)[0]
        vx, vy, vz = pb.getBaseVelocity(ball, physicsClientId=c)[0]
        return p3, (vx + half * gx, vy + half * gy, vz + half * gz)

    def _drag_steps(self, n: int):
        """n steps, each with the drag force of the velocity it starts from (pybullet
        clears external forces after every step). The velocity is the leapfrog one, half a
        step behind: the force lags by h/2, a first-order error of drag |v| |a| h per
        unit time."""
        pb, c, ball = self._pb, self._client, self._ball
        k = self.world.mass * self._drag
        for _ in range(n):
            vx, vy, vz = pb.getBaseVelocity(ball, physicsClientId=c)[0]
            scale = -k * math.sqrt(vx * vx + vy * vy + vz * vz)
            position = pb.getBasePositionAndOrientation(ball, physicsClientId=c)[0]
            pb.applyExternalForce(ball, -1, (scale * vx, scale * vy, scale * vz), position,
                                  pb.WORLD_FRAME, physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)

    def _touches(self, p3, v3, dt) -> int:
        """Whether the ball's free-flight sweep over dt, grown by the radius and
        CLEARANCE_M, meets a box's bounding box (_NEAR_BOX) or else the floor
        (_NEAR_FLOOR), or nothing (0). Gravity and the velocity
        alone bound the sweep: damping only shortens it. (Plain floats: this runs once
        per frame or chunk, where numpy's call overhead would cost more than the step.)"""
        reach = self.world.radius + CLEARANCE_M
        if self._floor is not None:
            (ux, uy, uz), floor = self._up3_tuple, self._floor
            h0 = ux * p3[0] + uy * p3[1] + uz * p3[2]
            hv = ux * v3[0] + uy * v3[1] + uz * v3[2]
            lowest = min(h0, h0 + hv * dt - 0.5 * self._g_norm * dt * dt)
            if self._g_norm > 0.0 and 0.0 < hv / self._g_norm < dt:
                lowest = min(lowest, h0 + 0.5 * hv * hv / self._g_norm)
            near = _NEAR_FLOOR if lowest - floor < reach else 0
        else:
            near = 0
        if not self._box_bounds:
            return near
        lo, hi = [], []
        for x, v, g in zip(p3, v3, self._gravity3):
            end = x + v * dt + 0.5 * g * dt * dt
            a, b = min(x, end), max(x, end)
            if g != 0.0 and 0.0 < -v / g < dt:
                top = x - 0.5 * v * v / g
                a, b = min(a, top), max(b, top)
            lo.append(a - reach)
            hi.append(b + reach)
        for box_lo, box_hi in self._box_bounds:
            if all(h > bl for h, bl in zip(hi, box_lo)) and all(l < bh for l, bh in zip(lo, box_hi)):
                return _NEAR_BOX
        return near

    def _spin(self, p3, v3) -> list[float]:
        """The state has no spin: a ball on the floor is taken to roll without slipping
        (what friction would make of it), and a flying one not to spin."""
        w = self.world
        if w.friction == 0.0 or w.floor_height is None or w.radius == 0.0:
            return [0.0, 0.0, 0.0]
        gap = float(self._up3 @ np.asarray(p3)) - (w.floor_height + w.radius)
        if gap > 1e-3 * w.radius:
            return [0.0, 0.0, 0.0]
        return list(np.cross(self._up3, v3) / w.radius)

    def close(self):
        if self._client is not None and self._client >= 0:
            try:
                self._pb.disconnect(physicsClientId=self._client)
            except Exception:  # already gone (interpreter shutdown): nothing to release
                pass
        self._client = None

    def __del__(self):
        self.close()


class BulletDynamics:
    """The `DynamicsModel` protocol over a `BulletSimulator`: forwards only, Jacobians by
    central differences (a relative step), guarded where a perturbation moves an impact to
    another substep (a jump, not a slope: there the smaller one-sided difference is used).
    `surrogate` is an analytic model of the same world without its boxes, used to guess a
    RANSAC sample's state before shooting it with the simulator."""

    def __init__(self, simulator: BulletSimulator, fd_step: float = FD_STEP,
                 surrogate=None, name: str = "bullet", drag: float | None = None,
                 restitution: float | None = None):
        self.simulator = simulator
        # the ball's, where they differ from the simulator's world (see BulletSimulator)
        self.drag = simulator.world.drag if drag is None else float(drag)
        self.restitution = (simulator.world.restitution if restitution is None
                            else float(restitution))
        self.dim = simulator.dim
        self.state_dim = 2 * self.dim
        self.gravity = np.asarray(simulator.world.gravity, dtype=float)
        self.fd_step = float(fd_step)
        self.surrogate = surrogate
        self.name = name
        self.simulations = 0  # simulator runs (each a step or a whole rollout)

    # -- the protocol ---------------------------------------------------------------
    def step(self, state: np.ndarray, dt: float) -> np.ndarray:
        self.simulations += 1
        return self._run(np.asarray(state, dtype=float), [dt])[0]

    def jacobian(self, state: np.ndarray, dt: float) -> np.ndarray:
        return self.step_and_jacobian(state, dt)[1]

    def step_and_jacobian(self, state, dt):
        states, jac = self._differentiated(np.asarray(state, dtype=float), [dt])
        return states[0], jac[0]

    def lift(self, state: np.ndarray) -> np.ndarray:
        """The surrogate's state is this model's already: position and velocity."""
        return np.asarray(state, dtype=float)

    # -- the global parametrisation -------------------------------------------------
    def rollout(self, state: np.ndarray, t_s: np.ndarray, with_jacobians: bool = False):
        """States at every sorted time in `t_s` from `state` at t_s[0], and, if asked,
        d state_k / d state from 2 x state_dim perturbed rollouts."""
        state = np.asarray(state, dtype=float)
        durations = np.diff(np.asarray(t_s, dtype=float))
        if not with_jacobians:
            self.simulations += 1
            return np.vstack([state, self._run(state, durations)]), None
        states, jac = self._differentiated(state, durations)
        return (np.vstack([state, states]),
                np.concatenate([np.eye(self.state_dim)[None], jac]))

    def _differentiated(self, state, durations):
        """Nominal states after each duration and their (guarded) central-difference
        Jacobians with respect to `state`."""
        run = self._run
        nominal = run(state, durations)
        n = state.size
        plus = np.empty((n, len(durations), n))  # [column, time, row]
        minus = np.empty_like(plus)
        for j in range(n):
            h = self.fd_step * max(1.0, abs(state[j]))
            x = state.copy()
            x[j] += h
            plus[j] = (run(x, durations) - nominal) / h
            x[j] = state[j] - h
            minus[j] = (nominal - run(x, durations)) / h
        self.simulations += 1 + 2 * n
        return nominal, _guarded(plus, minus).transpose(1, 2, 0)

    def _run(self, state, durations):
        return self.simulator.run(state, durations, self.drag, self.restitution)


def _guarded(plus: np.ndarray, minus: np.ndarray) -> np.ndarray:
    """Central difference where the one-sided ones agree; where one side jumped (an impact
    moved to another substep: a change of order (1 + e) |v| h over a tiny step) the side
    with the smaller change, row by row."""
    central = 0.5 * (plus + minus)
    p_norm = np.linalg.norm(plus, axis=-1)
    m_norm = np.linalg.norm(minus, axis=-1)
    jumped = np.abs(p_norm - m_norm) > 0.5 * (p_norm + m_norm) + 1.0
    if not np.any(jumped):
        return central
    one_sided = np.where((p_norm <= m_norm)[..., None], plus, minus)
    return np.where(jumped[..., None], one_sided, central)

"""Synthetic tracks for tests, the demo and the benchmarks: a true trajectory simulated
from a scene (exactly with the analytic bounce model, or with quadratic air drag by fine
RK4 steps with bisected floor contacts, or by pybullet where the scene has boxes), then observations with Gaussian or heavy-tailed
noise, uniform outliers, gaps and jittered timestamps, all from one seeded generator; for
poses, orientations of a constant spin with Gaussian rotation noise and uniformly random
outlier orientations."""

from __future__ import annotations

import math

from dataclasses import dataclass, replace

import numpy as np

from factors.bounce import Bounce
from factors.dynamics import LinearFlight
from factors.rotation import canonical, paper_length, quat_exp, quat_multiply, spin_rotations
from fgphys.estimate.models import bullet_dynamics
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene, floor_normal


@dataclass(frozen=True)
class Trajectory:
    t_s: np.ndarray
    p_world: np.ndarray
    v_world: np.ndarray


def simulate(scene: Scene, p0, v0, t_s, drag: float = 0.0, substep: float = 2e-4) -> Trajectory:
    """The true trajectory from (p0, v0) at t_s[0] through sorted t_s."""
    t_s = np.asarray(t_s, dtype=float)
    state = np.concatenate([np.asarray(p0, float), np.asarray(v0, float)])
    if scene.boxes:
        states = bullet_dynamics(replace(scene, drag=drag)).rollout(state, t_s)[0]
    elif drag == 0.0 and not (scene.magnus and any(scene.spin)) and scene.tangential_restitution == 1.0:
        model = _exact_model(scene)
        states = [state]
        for dt in np.diff(t_s):
            states.append(model.step(states[-1], float(dt)))
        states = np.array(states)
    else:
        states = _integrate_with_drag(scene, state, t_s, drag, substep)
    d = len(scene.gravity)
    return Trajectory(t_s, states[:, :d], states[:, d:])


def simulate_with_hits(scene: Scene, p0, v0, t_s, hits: tuple[tuple[float, tuple], ...],
                       drag: float = 0.0) -> Trajectory:
    """As simulate, with impulses the scene does not know (a racket, a kick): at each
    (t_hit, dv) of `hits` the velocity jumps by dv."""
    t_s = np.asarray(t_s, dtype=float)
    d = len(scene.gravity)
    p, v, t0 = np.asarray(p0, float), np.asarray(v0, float), float(t_s[0])
    positions, velocities = [], []
    for t_hit, dv in sorted(hits) + [(math.inf, None)]:
        inside = (t_s >= t0) & (t_s < t_hit)
        segment = simulate(scene, p, v, np.r_[t0, t_s[inside]], drag=drag)
        positions.append(segment.p_world[1:])
        velocities.append(segment.v_world[1:])
        if dv is None:
            break
        at_hit = simulate(scene, p, v, [t0, t_hit], drag=drag)
        p, v, t0 = at_hit.p_world[-1], at_hit.v_world[-1] + np.asarray(dv, float), float(t_hit)
    return Trajectory(t_s, np.concatenate(positions).reshape(-1, d),
                      np.concatenate(velocities).reshape(-1, d))


def _exact_model(scene):
    if scene.floor_height is None:
        return LinearFlight(scene.gravity, scene.linear_damping)
    return Bounce(scene.gravity, scene.floor_height, scene.radius, scene.restitution,
                  scene.linear_damping, floor_normal=floor_normal(scene), inertia=scene.inertia)


def _integrate_with_drag(scene, state, t_s, drag, substep):
    g = np.asarray(scene.gravity, float)
    d = g.size
    up = -g / np.linalg.norm(g)
    contact = None if scene.floor_height is None else scene.floor_height + scene.radius
    c = scene.linear_damping

    spin = np.asarray(scene.spin if scene.spin else [0.0] * (1 if d == 2 else 3), float)

    def lift(v):  # Magnus: magnus * spin x v (2D: spin about the plane's normal)
        if d == 2:
            return scene.magnus * spin[0] * np.array([-v[1], v[0]])
        return scene.magnus * np.cross(spin, v)

    def deriv(x):
        v = x[d:]
        return np.concatenate([v, g - c * v - drag * np.linalg.norm(v) * v + lift(v)])

    def rk4(x, h):
        k1 = deriv(x)
        k2 = deriv(x + 0.5 * h * k1)
        k3 = deriv(x + 0.5 * h * k2)
        k4 = deriv(x + h * k3)
        return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    out = [state.copy()]
    x = state.copy()
    for dt in np.diff(t_s):
        left = float(dt)
        while left > 0:
            h = min(substep, left)
            nxt = rk4(x, h)
            if contact is not None and up @ nxt[:d] < contact and up @ x[d:] < 0:
                lo, hi = 0.0, h  # bisect the contact time inside this substep
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    if up @ rk4(x, mid)[:d] < contact:
                        hi = mid
                    else:
                        lo = mid
                x = rk4(x, lo)
                vn = up @ x[d:]
                x[d:] -= (1.0 + scene.restitution) * vn * up
                x[d:] -= (1.0 - scene.tangential_restitution) * (x[d:] - (up @ x[d:]) * up)
                x[:d] += (contact - up @ x[:d]) * up
                left -= lo
                if abs(up @ x[d:]) < 1e-3:  # rest: roll on the floor
                    x[d:] -= (up @ x[d:]) * up
                continue
            x = nxt
            left -= h
        out.append(x.copy())
    return np.array(out)


def observe(truth: Trajectory, rng: np.random.Generator, sigma: float,
            outlier_rate: float = 0.0, gaps: tuple[tuple[float, float], ...] = (),
            heavy_tail_dof: float | None = None,
            outlier_margin: float = 1.0) -> tuple[Observations, np.ndarray]:
    """Noisy observations of `truth` and which rows are outliers: Gaussian (or Student-t
    scaled to sigma) noise, each time an outlier with probability `outlier_rate` (uniform
    over the track's bounding box grown by `outlier_margin` metres), and times inside
    `gaps` left unobserved."""
    n, d = truth.p_world.shape
    if heavy_tail_dof is None:
        noise = rng.normal(0.0, sigma, size=(n, d))
    else:
        scale = sigma * np.sqrt((heavy_tail_dof - 2.0) / heavy_tail_dof)
        noise = scale * rng.standard_t(heavy_tail_dof, size=(n, d))
    z = truth.p_world + noise
    lo = truth.p_world.min(axis=0) - outlier_margin
    hi = truth.p_world.max(axis=0) + outlier_margin
    outlier = rng.random(n) < outlier_rate
    z[outlier] = rng.uniform(lo, hi, size=(int(outlier.sum()), d))
    for start, end in gaps:
        hidden = (truth.t_s >= start) & (truth.t_s <= end)
        z[hidden] = np.nan
        outlier[hidden] = False
    return Observations(truth.t_s.copy(), z, np.ones(n)), outlier


def with_outliers(p_true: np.ndarray, rng: np.random.Generator, sigma_m: float,
                  outlier_rate: float, low, high, sorted_rows: bool = False) -> np.ndarray:
    """A real recording as a sensor would see it: Gaussian noise per axis, and exactly
    round(outlier_rate n) rows (drawn without replacement, in increasing order where
    `sorted_rows`) replaced by points uniform over [low, high)."""
    z = p_true + rng.normal(0.0, sigma_m, p_true.shape)
    k = int(round(outlier_rate * len(p_true)))
    rows = rng.choice(len(p_true), k, replace=False)
    if sorted_rows:
        rows = np.sort(rows)
    z[rows] = rng.uniform(low, high, (k, p_true.shape[1]))
    return z


def observe_pixels(truth: Trajectory, cameras, rng: np.random.Generator, sigma_px: float,
                   outlier_rate: float = 0.0, which: np.ndarray | None = None
                   ) -> tuple[Observations, np.ndarray]:
    """The truth seen as pixels by calibrated cameras (factors.projection.PinholeCamera):
    each time by the camera `which` names (the first by default), Gaussian noise of
    `sigma_px`, and each time an outlier with probability `outlier_rate`, uniform over the
    image. Returns the observations and which rows are outliers."""
    n = len(truth.t_s)
    which = np.zeros(n, dtype=np.int64) if which is None else np.asarray(which, dtype=np.int64)
    uv = np.empty((n, 2))
    for c, camera in enumerate(cameras):
        mine = which == c
        uv[mine] = camera.project(truth.p_world[mine])
    uv += rng.normal(0.0, sigma_px, size=(n, 2))
    outlier = rng.random(n) < outlier_rate
    sizes = np.array([cameras[c].image_size for c in which[outlier]], dtype=float).reshape(-1, 2)
    uv[outlier] = rng.uniform(0.0, 1.0, size=(int(outlier.sum()), 2)) * sizes
    return Observations(truth.t_s.copy(), None, np.ones(n), uv_px=uv, camera=which), outlier


def jittered_times(n: int, dt: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """n increasing timestamps about dt apart, each off by up to +-jitter*dt."""
    return np.arange(n) * dt + rng.uniform(-jitter, jitter, size=n) * dt


def paper_3d_scene(restitution: float = 1.0) -> Scene:
    """The paper's section IV-A: a sphere of radius 0.5 m over a floor at height 0."""
    return Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.5,
                 restitution=restitution)


def paper_3d_start(rng: np.random.Generator):
    """A throw that stays within about 10 m and bounces one to four times in 3 s."""
    p0 = np.array([rng.uniform(-4, -2), rng.uniform(-1, 1), rng.uniform(1.5, 5.0)])
    v0 = np.array([rng.uniform(1.5, 3.0), rng.uniform(-0.5, 0.5), rng.uniform(-3.0, 3.0)])
    return p0, v0


def spin_trajectory(t_s: np.ndarray, q0: np.ndarray, w_body: np.ndarray) -> np.ndarray:
    """True orientations of a frictionless sphere: R(t) = R0 Exp(w (t - t_0))."""
    t_s = np.asarray(t_s, float)
    return spin_rotations(canonical(q0), np.asarray(w_body, float), t_s - t_s[0])


def paper_rotation_sigma(sigma_t: float, radius: float) -> float:
    """The paper's rotation noise "approximated from" the translation noise: the rotation
    whose rms displacement of the ball's points, sqrt(2/5) r theta, is sigma_t per axis."""
    return sigma_t / paper_length(radius)


def observe_poses(obs: Observations, outlier: np.ndarray, q_true: np.ndarray,
                  rng: np.random.Generator, sigma_r: float,
                  orientation_outlier_rate: float = 0.0) -> tuple[Observations, np.ndarray]:
    """`obs` (from observe) with orientations: the true ones turned by Gaussian rotation
    vectors (sigma_r rad per axis), uniformly random at the rows that are outliers and, with
    probability `orientation_outlier_rate`, at other rows (their positions stay good).
    Returns the pose observations and which rows are outliers either way."""
    n = len(obs.t_s)
    noise = quat_exp(rng.normal(0.0, sigma_r, size=(n, 3)))
    q = canonical(quat_multiply(np.asarray(q_true, float), noise))
    bad = np.asarray(outlier, bool) | (rng.random(n) < orientation_outlier_rate)
    bad &= obs.observed
    q[bad] = canonical(rng.normal(size=(int(bad.sum()), 4)))
    q[~obs.observed] = np.nan
    return replace(obs, q_world=q), bad

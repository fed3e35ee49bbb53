"""RANSAC's minimal sample from pixels alone: the 3D trajectory through three observed pixels
(in one camera or several, at three times). Gravity's known magnitude fixes the depth: a
ball in free flight is at p0 + v0 tau + g tau^2 / 2, linear in the anchor state (p0, v0), and
lying on a pixel's viewing ray is two linear equations (the position's parts across the ray
vanish), so three pixels give six equations in the six unknowns: one least-squares solve.
The model's own trajectory (drag, lift, a bounce between the samples) is then shot through
the three pixels by Gauss-Newton on their reprojection errors, from that guess. A trajectory
behind a camera is not a hypothesis."""

from __future__ import annotations

import numpy as np

from factors.capabilities import Dragged, FloorContact, ForwardSimulator, Gravitating
from factors.dynamics import flight_coefficients
from factors.rollout import propagate

PIXEL_SAMPLE = 3  # pixels fix a state of six numbers
DRAG_ROUNDS = 3  # linear solves at the damping drag gives the speed found by the last
SHOOT_ITERATIONS = 4
# Of the inlier threshold: closer than this, the sample is met (a miss of 1% of the
# threshold changes no inlier decision that matters, as for points)
SHOOT_TOLERANCE = 0.01
# A hypothesis that sinks further than this into the floor is not one (the bounce model
# meets a ball found inside the floor where it is, so it would not come back out)
FLOOR_TOLERANCE_M = 0.01


def free_flight_through(rays, tau_s: np.ndarray, gravity: np.ndarray,
                        damping: float = 0.0) -> np.ndarray | None:
    """The state at tau = 0 whose positions at `tau_s` lie on the viewing rays (origin, unit
    direction), in free flight with linear damping (p0 + a(tau) v0 + b(tau) g, linear in
    the state), by least squares; None where the rays do not fix it."""
    rows, rhs = [], []
    eye = np.eye(3)
    for (origin, direction), tau in zip(rays, tau_s):
        a, b, _ = flight_coefficients(float(tau), damping)
        across = eye - np.outer(direction, direction)  # what is not along the ray
        rows.append(np.hstack([across, a * across]))
        rhs.append(across @ (origin - b * gravity))
    A, rhs = np.vstack(rows), np.concatenate(rhs)
    state, _, rank, _ = np.linalg.lstsq(A, rhs, rcond=None)
    return state if rank == 6 and np.all(np.isfinite(state)) else None


def flight_guess(rays, tau_s, gravity, drag: float) -> np.ndarray | None:
    """free_flight_through with quadratic drag taken as linear damping at the speed found
    (drag |v|: exact at the start, the speed changing little over three frames), found
    again at that damping a few times."""
    state = free_flight_through(rays, tau_s, gravity)
    for _ in range(DRAG_ROUNDS if drag > 0.0 else 0):
        if state is None:
            return None
        state = free_flight_through(rays, tau_s, gravity, drag * float(np.linalg.norm(state[3:])))
    return state


def pixel_hypothesis(problem, sample, threshold: float) -> np.ndarray | None:
    """The model's states at every distinct time through the three sampled pixel rows, or
    None (no solution, or one behind a camera)."""
    obs, dyn, measure = problem.obs, problem.model.dynamics, problem.measure
    times, row_time = problem.times, problem.row_time
    which = problem.which(sample)
    rays = [measure.cameras[c].ray(obs.uv_px[r]) for r, c in zip(sample, which)]
    t_sample = obs.t_s[sample]
    judge = dyn.surrogate if isinstance(dyn, ForwardSimulator) else dyn
    gravity = judge.gravity if isinstance(judge, Gravitating) else np.zeros(3)
    drag = judge.drag if isinstance(judge, Dragged) else 0.0
    guess = flight_guess(rays, t_sample - t_sample[0], gravity, drag)
    if guess is None:
        return None
    try:
        k0, k_last = int(row_time[sample[0]]), int(row_time[sample[-1]])
        if isinstance(dyn, ForwardSimulator):  # forwards only: from the first time
            start = propagate(judge, guess, times[:k0 + 1], k0)[0][0]
            state = _shoot(problem, sample, start, times[:k_last + 1], 0, threshold, dyn)
            states = None if state is None else dyn.rollout(state, times)[0]
        else:  # over the sample's span only, from its first time
            state = _shoot(problem, sample, guess, times[k0:k_last + 1], k0, threshold, dyn)
            states = None if state is None else propagate(dyn, state, times, k0)[0]
    except Exception:  # a wild sample can overflow a model: just a bad hypothesis
        return None
    if states is None or not np.all(np.isfinite(states)):
        return None
    if np.any(measure.depths(states[row_time[sample], :3], which) <= 0.0):
        return None  # behind a camera
    if isinstance(judge, FloorContact) and np.any(
            states[:, :3] @ judge.up < judge.contact_height - FLOOR_TOLERANCE_M):
        return None  # through the floor: a ray meets the floor's far side too
    return states


def _shoot(problem, sample, state, span, first, threshold, dyn):
    """Gauss-Newton on the three reprojection errors of the model's trajectory from `state`
    at span[0], the times from index `first` on; None if it does not meet them."""
    obs, measure = problem.obs, problem.measure
    ks = problem.row_time[sample] - first
    which = problem.which(sample)
    z = obs.uv_px[sample]
    for _ in range(SHOOT_ITERATIONS):
        states = (dyn.rollout(state, span)[0] if isinstance(dyn, ForwardSimulator)
                  else propagate(dyn, state, span, 0)[0])
        p = states[ks, :3]
        miss = (measure.predict(p, which) - z).ravel()
        if not np.all(np.isfinite(miss)):
            return None
        if np.linalg.norm(miss) <= SHOOT_TOLERANCE * threshold:
            return state
        if isinstance(dyn, ForwardSimulator):
            _, jac = dyn.rollout(state, span, True)
        else:
            _, jac = propagate(dyn, state, span, 0, True)
        J = np.einsum("kij,kjl->kil", measure.jacobians(p, which),
                      jac[ks, :3, :]).reshape(-1, state.size)
        step = np.linalg.lstsq(J, -miss, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            return None
        state = state + step
    states = (dyn.rollout(state, span)[0] if isinstance(dyn, ForwardSimulator)
              else propagate(dyn, state, span, 0)[0])
    miss = measure.predict(states[ks, :3], which) - z
    return state if np.linalg.norm(miss) <= threshold else None

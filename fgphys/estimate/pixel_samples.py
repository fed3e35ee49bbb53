"""RANSAC's minimal sample from pixels alone: the 3D trajectory through three observed pixels
(in one camera or several, at three times). Gravity's known magnitude fixes the depth: a
ball in free flight is at p0 + v0 tau + g tau^2 / 2, linear in the anchor state (p0, v0), and
lying on a pixel's viewing ray is two linear equations (the position's parts across the ray
vanish), so three pixels give six equations in the six unknowns: one least-squares solve.
With the floor, the guess may also bounce between the samples: for a given bounce time that
is still linear (the bounce on a viewing ray's intersection with the contact plane where a
sample is near it), and several bounce times are tried. The model's trajectory (drag,
lift, a bounce) is then shot through the three pixels by Gauss-Newton on their
reprojection errors, from each guess; a model that runs forwards only is stood in for by its
surrogate here (LO-RANSAC fits its own to the best few). A trajectory behind a camera or
through the floor is not a hypothesis."""

from __future__ import annotations

import numpy as np

from factors.capabilities import Dragged, FloorContact, ForwardSimulator, Gravitating
from factors.dynamics import flight_coefficients
from factors.rollout import propagate

PIXEL_SAMPLE = 3  # pixels fix a state of six numbers
DRAG_ROUNDS = 3  # linear solves at the damping drag gives the speed found by the last
BOUNCE_TIMES = 34  # bounce times tried between the first and last sample (32 inside)
FLOOR_WEIGHT = 10.0  # the bounce on the contact plane, against the rays' misses (m)
BOUNCE_MISS_M = 0.05  # a bounce guess missing the rays by more is not one
SHOOT_ITERATIONS = 4
SHOOT_DAMPING = 1e-3  # Marquardt's, relative to the normal equations' diagonal
SHOOT_RETRIES = 4  # damping raised tenfold each time a step misses by more
# Of the inlier threshold: closer than this, the sample is met (a miss of 1% of the
# threshold changes no inlier decision that matters, as for points)
SHOOT_TOLERANCE = 0.01
# A hypothesis that sinks further than this into the floor is not one (the bounce model
# meets a ball found inside the floor where it is, so it would not come back out)
FLOOR_TOLERANCE_M = 0.01


def free_flight_through(rays, tau_s: np.ndarray, gravity: np.ndarray,
                        damping: float = 0.0) -> tuple[np.ndarray, float] | None:
    """The state at tau = 0 whose positions at `tau_s` lie on the viewing rays (origin, unit
    direction), in free flight with linear damping (p0 + a(tau) v0 + b(tau) g, linear in
    the state), by least squares: (state, the rays' misses in metres), or None where the
    rays do not fix it."""
    rows, rhs = [], []
    eye = np.eye(3)
    for (origin, direction), tau in zip(rays, tau_s):
        a, b, _ = flight_coefficients(float(tau), damping)
        across = eye - np.outer(direction, direction)  # what is not along the ray
        rows.append(np.hstack([across, a * across]))
        rhs.append(across @ (origin - b * gravity))
    A, rhs = np.vstack(rows), np.concatenate(rhs)
    state, _, rank, _ = np.linalg.lstsq(A, rhs, rcond=None)
    if rank < 6 or not np.all(np.isfinite(state)):
        return None
    return state, float(np.linalg.norm(A @ state - rhs))


def flight_guess(rays, tau_s, gravity, drag: float):
    """free_flight_through with quadratic drag taken as linear damping at the speed found
    (drag |v|: exact at the start, the speed changing little over three frames), found
    again at that damping a few times."""
    found = free_flight_through(rays, tau_s, gravity)
    for _ in range(DRAG_ROUNDS if drag > 0.0 else 0):
        if found is None:
            return None
        found = free_flight_through(rays, tau_s, gravity, drag * float(np.linalg.norm(found[0][3:])))
    return found


def bounce_through(rays, tau_s: np.ndarray, gravity: np.ndarray, floor, tau_b: float):
    """The state at tau = 0 whose free flight meets the floor at tau_b (its centre on the
    contact plane: the bounce on a viewing ray's intersection with it, where a sample is
    near it), bounces there (the floor's `up`, contact height and restitutions) and passes
    through the rays: still linear in the state for a given tau_b. (state, the rays' misses
    in metres), or None."""
    up, height, e, e_t = floor
    across_floor = np.eye(3) - np.outer(up, up)
    reflect = e_t * across_floor - e * np.outer(up, up)  # the velocity's map at the bounce
    eye = np.eye(3)
    rows, rhs = [], []
    for (origin, direction), tau in zip(rays, tau_s):
        across = eye - np.outer(direction, direction)
        if tau <= tau_b:
            v_coefficient, constant = tau * eye, 0.5 * tau * tau * gravity
        else:
            after = tau - tau_b
            v_coefficient = tau_b * eye + after * reflect
            constant = 0.5 * (tau_b ** 2 + after ** 2) * gravity + after * tau_b * (reflect @ gravity)
        rows.append(np.hstack([across, across @ v_coefficient]))
        rhs.append(across @ (origin - constant))
    # the centre on the contact plane at tau_b, weighed as a ray is
    rows.append(FLOOR_WEIGHT * np.hstack([up, tau_b * up])[None])
    rhs.append(FLOOR_WEIGHT * np.array([height - 0.5 * tau_b ** 2 * float(up @ gravity)]))
    A, b = np.vstack(rows), np.concatenate(rhs)
    state, _, rank, _ = np.linalg.lstsq(A, b, rcond=None)
    if rank < 6 or not np.all(np.isfinite(state)):
        return None
    falling = float(up @ (state[3:] + tau_b * gravity)) < 0.0
    return (state, float(np.linalg.norm(A @ state - b))) if falling else None


def bounce_guesses(rays, tau_s, gravity, floor) -> list[np.ndarray]:
    """The states whose trajectories bounce between the first and last sample and pass
    through the rays: of bounces at BOUNCE_TIMES times between them, those where the rays'
    misses are least among their neighbours' and small (three pixels fix six numbers, and
    a bounce time makes a seventh: there can be several; RANSAC's other rows decide)."""
    taus = np.linspace(0.0, float(tau_s[-1]), BOUNCE_TIMES)[1:-1]
    found = [bounce_through(rays, tau_s, gravity, floor, float(tau_b)) for tau_b in taus]
    miss = np.array([np.inf if f is None else f[1] for f in found])
    out = []
    for i, m in enumerate(miss):
        neighbours = miss[max(i - 1, 0):i + 2]
        if np.isfinite(m) and m <= neighbours.min() and m < BOUNCE_MISS_M:
            out.append(found[i][0])
    return out


def _plausible(state, rays, tau_s, gravity, floor) -> bool:
    """A free-flight guess neither behind a camera nor sunk in the floor at the samples."""
    positions = state[:3] + np.outer(tau_s, state[3:]) + 0.5 * np.outer(tau_s ** 2, gravity)
    ahead = all(float((p - origin) @ direction) > 0.0
                for p, (origin, direction) in zip(positions, rays))
    if floor is None:
        return ahead
    up, height = floor[0], floor[1]
    return ahead and bool(np.all(positions @ up > height - FLOOR_TOLERANCE_M))


def pixel_hypotheses(problem, sample, threshold: float) -> list[np.ndarray]:
    """The model's states at every distinct time through the three sampled pixel rows: from
    a free-flight guess, and for a model with a floor from a guess with a bounce between
    them (none of either that has no solution, or one behind a camera)."""
    obs, dyn, measure = problem.obs, problem.model.dynamics, problem.measure
    which = problem.which(sample)
    rays = [measure.cameras[c].ray(obs.uv_px[r]) for r, c in zip(sample, which)]
    t_sample = obs.t_s[sample]
    judge = dyn.surrogate if isinstance(dyn, ForwardSimulator) else dyn
    gravity = judge.gravity if isinstance(judge, Gravitating) else np.zeros(3)
    drag = judge.drag if isinstance(judge, Dragged) else 0.0
    tau_s = t_sample - t_sample[0]
    floor = None
    if isinstance(judge, FloorContact) and np.isfinite(judge.contact_height):
        floor = (judge.up, judge.contact_height, judge.restitution, judge.tangential_restitution)
    flight = flight_guess(rays, tau_s, gravity, drag)
    guesses = [] if flight is None or not _plausible(flight[0], rays, tau_s, gravity, floor) \
        else [flight[0]]
    if floor is not None:
        guesses += bounce_guesses(rays, tau_s, gravity, floor)
    out = [_hypothesis(problem, sample, guess, threshold, judge, which) for guess in guesses]
    return [states for states in out if states is not None]


def _hypothesis(problem, sample, guess, threshold, judge, which) -> np.ndarray | None:
    """The trajectory of `judge` (the model, or a forward-only model's surrogate: the
    model's own exact trajectory is fitted to RANSAC's best few, LO-RANSAC) shot through
    the sample from `guess` (its state at the first sample's time), at every time; None
    where it misses, or is behind a camera or through the floor."""
    measure, times, row_time = problem.measure, problem.times, problem.row_time
    try:  # over the sample's span only, from its first time
        k0, k_last = int(row_time[sample[0]]), int(row_time[sample[-1]])
        state = _shoot(problem, sample, guess, times[k0:k_last + 1], k0, threshold, judge)
        states = None if state is None else propagate(judge, state, times, k0)[0]
    except Exception:  # a wild sample can overflow a model: just a bad hypothesis
        return None
    if states is None or not np.all(np.isfinite(states)):
        return None
    if np.any(measure.depths(states[row_time[sample], :3], which) <= 0.0):
        return None  # behind a camera
    return None if under_floor(problem, states, judge, row_time[sample]) else states


def under_floor(problem, states: np.ndarray, dyn, seen: np.ndarray) -> bool:
    """Whether a trajectory from pixels goes through the floor (a ray meets its far side
    too; a ball below it moving up, or resting there, is not bounced back out), or is seen
    under the scene's floor at the times `seen` (a model that knows no floor)."""
    floor = dyn.surrogate if isinstance(dyn, ForwardSimulator) else dyn
    if isinstance(floor, FloorContact) and np.any(
            states[:, :3] @ floor.up < floor.contact_height - FLOOR_TOLERANCE_M):
        return True
    measure = problem.measure
    return measure.floor is not None and bool(np.any(
        states[seen, :3] @ measure.floor[0] < measure.floor[1] - FLOOR_TOLERANCE_M))


def _shoot(problem, sample, state, span, first, threshold, dyn):
    """Levenberg-Marquardt on the three reprojection errors of the model's trajectory from
    `state` at span[0], the times from index `first` on; None if it does not meet them.
    Damped, and a step that misses by more is never taken: where depth is weakly seen (a far
    camera with a long lens) the undamped Gauss-Newton step from a guess a few pixels off can
    be a hundred metres along the rays, and the good guess is lost."""
    obs, measure = problem.obs, problem.measure
    ks = problem.row_time[sample] - first
    which = problem.which(sample)
    z = obs.uv_px[sample]

    def miss_of(candidate):
        miss = (measure.predict(propagate(dyn, candidate, span, 0)[0][ks, :3], which) - z).ravel()
        return miss if np.all(np.isfinite(miss)) else None

    miss = miss_of(state)
    if miss is None:
        return None
    damping = SHOOT_DAMPING
    for _ in range(SHOOT_ITERATIONS):
        if np.linalg.norm(miss) <= SHOOT_TOLERANCE * threshold:
            return state
        states, jac = propagate(dyn, state, span, 0, True)
        J = np.einsum("kij,kjl->kil", measure.jacobians(states[ks, :3], which),
                      jac[ks, :3, :]).reshape(-1, state.size)
        normal, gradient = J.T @ J, J.T @ miss
        scale = np.diag(np.maximum(np.diag(normal), 1e-12))
        for _ in range(SHOOT_RETRIES):
            try:
                step = np.linalg.solve(normal + damping * scale, -gradient)
            except np.linalg.LinAlgError:
                step = np.full(state.size, np.nan)
            candidate = state + step
            found = miss_of(candidate) if np.all(np.isfinite(step)) else None
            if found is not None and np.linalg.norm(found) < np.linalg.norm(miss):
                state, miss, damping = candidate, found, damping / 10.0
                break
            damping *= 10.0
        else:
            break  # no step helps: the state found is where this sample leads
    return state if np.linalg.norm(miss) <= threshold else None

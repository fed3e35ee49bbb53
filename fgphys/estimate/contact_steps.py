"""The steps a local model spends on the floor, and their own process noise. A real ball's
misfit is of two kinds: in flight the model is good to millimetres (gravity and drag), in
contact it is not (a soft ball compresses, skids, rolls against resistance, rocks at rest).
One white-noise intensity for both, estimated over the whole sequence, is inflated by the
contacts and turns the flight into a constant-velocity smoother (on the real mocap throws
the flight's error doubled). So the steps in contact get an intensity of their own,
`Noise.q_contact`, estimated by the same variance component estimation as the flight's, on
the contact steps' own residuals and redundancy.

A step is in contact where the ball, by the states at its ends and free flight from the
first, comes within a band of the floor's contact height: bounces, rolls and rest. The
contact group's redundancy needs each step's joint marginal; the flight's is what is left
of the dynamics' redundancy."""

from __future__ import annotations

import gtsam
import numpy as np
import scipy.stats

from factors.capabilities import Gravitating
from fgphys.estimate import graph as graphs

CONTACT_BAND_SIGMAS = 3.0  # a state this many observation sigmas from the floor touches it
# Each contact step's share of the redundancy costs a joint marginal: over more steps than
# this, that many evenly spaced stand for all (a long recording lies on the floor for
# thousands of steps; summing every one made a 6,282-frame run several times slower)
MAX_REDUNDANCY_STEPS = 200
# bounces_misfit: the right scene's bounces are 0.3-2.7 times the flight's (rendered clips
# "a" and "b"; 0.7-2.0 on the paper's cases and on 300-3,000 steps of bounces), a
# restitution 20% high 10-30 times (rendered clips)
MISFIT_RATIO = 6.0


def contact_band(sigma_m: float) -> float:
    """How near the floor (m) a state is in contact, for observations of noise sigma_m."""
    return CONTACT_BAND_SIGMAS * sigma_m


def has_floor(dyn) -> bool:
    """A model with a floor under gravity and a velocity in its state: the bounce models,
    and the spinning ball (whose floor is its frictionless surrogate's)."""
    floor = getattr(dyn, "contact_height", None)
    return (isinstance(dyn, Gravitating) and hasattr(dyn, "up") and floor is not None
            and np.isfinite(floor) and dyn.state_dim >= 2 * dyn.dim)


def contact_steps(dyn, times: np.ndarray, states: np.ndarray, band_m: float) -> np.ndarray:
    """Per step, whether it touches the floor within `band_m` metres (see the module's note);
    all False for a model without a floor."""
    dts = np.asarray(graphs.step_lengths(times))
    if not has_floor(dyn) or len(dts) == 0:
        return np.zeros(len(dts), dtype=bool)
    d, up = dyn.dim, np.asarray(dyn.up, dtype=float)
    height = states[:, :d] @ up - dyn.contact_height
    vn = states[:-1, d:2 * d] @ up
    g_into_floor = -float(np.asarray(dyn.gravity, dtype=float) @ up)
    flown = height[:-1] + vn * dts - 0.5 * g_into_floor * dts ** 2
    return np.minimum(np.minimum(height[:-1], height[1:]), flown) < band_m


def step_residuals(dyn, times, states) -> np.ndarray:
    """Each step's dynamics residual, the model's prediction from the earlier state less
    the later state; free flight's steps through their shared affine maps, a few matrix
    products in all."""
    dts = np.asarray(graphs.step_lengths(times))
    predicted = np.empty_like(states[1:])
    groups = {}
    for k, step in enumerate(graphs.affine_steps(dyn, times, states, 0.0)):
        if step is None:
            predicted[k] = dyn.step(states[k], dts[k])
        else:
            groups.setdefault(id(step), (step, []))[1].append(k)
    for (A, b), ks in groups.values():
        predicted[ks] = states[ks] @ A.T + b
    return predicted - states[1:]


def step_squares(dyn, times, states, dynamics: graphs.DynamicsNoise,
                 contact_dynamics: graphs.DynamicsNoise | None, contact: tuple[int, ...],
                 skip: tuple[int, ...] = (), coordinates: int | None = None,
                 residuals: np.ndarray | None = None) -> np.ndarray:
    """Each step's dynamics residual squared, whitened by the noise its factor had (the
    contact steps' by `contact_dynamics`, if any); 0 for the `skip`ped (broken) steps.
    With `coordinates`, only the state's first that many (the covariance is block diagonal
    there: position and velocity apart from a spin). `residuals`: step_residuals' at
    `states`, where the caller has them (the model is not stepped again)."""
    dts = np.asarray(graphs.step_lengths(times))
    if contact_dynamics is None:
        contact = ()
    if residuals is None:
        residuals = step_residuals(dyn, times, states)
    residuals = residuals[:, :coordinates]
    in_contact = np.zeros(len(dts), dtype=bool)
    in_contact[list(contact)] = True
    squares = np.zeros(len(dts))
    for dt in np.unique(dts).tolist():
        for noise, mine in ((dynamics, ~in_contact), (contact_dynamics, in_contact)):
            ks = np.flatnonzero((dts == dt) & mine)
            if len(ks) == 0:
                continue
            r = residuals[ks]
            Q = noise.covariance(dt)[:coordinates, :coordinates]
            squares[ks] = np.sum(r * np.linalg.solve(Q, r.T).T, axis=1)
    squares[list(skip)] = 0.0
    return squares


def contact_redundancy(dyn, times, states, contact_dynamics: graphs.DynamicsNoise,
                       steps, marginals, rows: slice = slice(None)) -> float | None:
    """The contact steps' share of the redundancy: per step n - tr(Q^-1 J S J^T), J the
    step's residual Jacobian [F, -I] and S the joint marginal of its two states (the
    parameters' own uncertainty left out), over MAX_REDUNDANCY_STEPS of them at most, scaled
    to all. With `rows`, the share of those rows of the residual only (the covariance is
    block diagonal between them and the rest). None where GTSAM cannot give a marginal."""
    dts = graphs.step_lengths(times)
    n = len(range(*rows.indices(dyn.state_dim)))
    steps = np.asarray(list(steps), dtype=int)
    picked = steps
    if len(steps) > MAX_REDUNDANCY_STEPS:
        picked = steps[np.linspace(0, len(steps) - 1, MAX_REDUNDANCY_STEPS).round().astype(int)]
    total = 0.0
    for k in picked.tolist():
        try:
            joint = marginals.jointMarginalCovariance(
                gtsam.KeyVector([graphs.state_key(k), graphs.state_key(k + 1)])).fullMatrix()
        except RuntimeError:
            return None
        J = np.hstack([dyn.jacobian(states[k], dts[k]), -np.eye(dyn.state_dim)])[rows]
        Q = contact_dynamics.covariance(dts[k])[rows, rows]
        total += n - float(np.trace(np.linalg.solve(Q, J @ joint @ J.T)))
    return total * len(steps) / max(len(picked), 1)


def bounces_misfit(dyn, times, states, dynamics: graphs.DynamicsNoise, band_m: float) -> bool:
    """Whether the contact steps' dynamics residuals, whitened by the one intensity of a
    solve, are larger than the flight's by more than MISFIT_RATIO: their mean square over
    the flight's median (robust to a broken step) scaled to a chi-square mean. A fit's
    residuals are no chi-square sample (an F test's 0.999 quantile, 1.2 over 91 contact
    steps, passed the right scene's 1.6), so the ratio is set between what was measured."""
    contact = contact_steps(dyn, times, states, band_m)
    flight = ~contact
    if not contact.any() or np.count_nonzero(flight) < 2:
        return False
    squares = step_squares(dyn, times, states, dynamics, None, ())
    n = dyn.state_dim
    scale = float(np.median(squares[flight])) * n / float(scipy.stats.chi2.median(n))
    return bool(float(np.mean(squares[contact])) > MISFIT_RATIO * scale)

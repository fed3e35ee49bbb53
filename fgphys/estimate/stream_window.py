"""The fixed-lag smoother's window as GTSAM holds it: a new smoother (iSAM2 or batch) with
the stream's settings, the window's graph (its marginal prior included) and its solve to
convergence by Levenberg-Marquardt, the checks that an incremental update is one a
Kalman update could have made (a Gauss-Newton step on a bounce can land on the contact's
other branch: the newest state jumps, the ball goes under its floor, or an older contact
step no longer fits), the window's contact steps frozen at an estimate; and the small
bounded caches of the step's maps and noises."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import scipy.stats

from factors.capabilities import FloorContact
from fgphys.io.settings import EstimatorSettings

RELINEARIZE_SIGMAS = 0.1  # iSAM2's relinearisation threshold, in observation sigmas
STEP_CACHE = 16  # step lengths (and scores) whose maps and noises are kept


def new_smoother(backend: str, lag_s: float, sigma: float):
    if backend == "isam2":
        params = gtsam.ISAM2Params()
        # Gauss-Newton (iSAM2's Dogleg was seen to return wild steps after a contact); a
        # step that lands on another branch of a bounce is caught by the checks below
        params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams())
        # relinearise a state only when it moved by a tenth of the noise or more
        params.setRelinearizeThreshold(RELINEARIZE_SIGMAS * sigma)
        # reuse the slots of marginalised factors: without it iSAM2's factor array grows by
        # a slot per step for ever (measured: 89,912 slots after 30,000 steps)
        params.findUnusedFactorSlots = True
        params.relinearizeSkip = 1
        return gtsam.IncrementalFixedLagSmoother(lag_s, params)
    return gtsam.BatchFixedLagSmoother(lag_s)


def window_graph(smoother) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    factors = smoother.getFactors()
    for i in range(factors.size()):
        if factors.at(i) is not None:  # slots of removed factors are empty
            graph.add(factors.at(i))
    return graph


def solve_window(graph, initial: gtsam.Values, settings: EstimatorSettings) -> gtsam.Values:
    """`graph` solved to convergence by Levenberg-Marquardt from `initial`."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(settings.max_iterations)
    params.setRelativeErrorTol(settings.relative_tolerance)
    params.setAbsoluteErrorTol(0.0)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


def check_update(x_new, x_pred, cov_pred, used, gate: float, sigma: float, dim: int) -> None:
    """RuntimeError unless the update from the prediction (x_pred, cov_pred) to x_new is one
    a Kalman update could have made: it moves the state, in the prediction's metric, by no
    more than the innovation that passed the gate (re-smoothing the window may add a
    little: twice the gate is a failure), and brings it nearer the observation it used
    (`used`: (z, w), or None). A non-finite state fails too."""
    shift = x_new - x_pred
    if not np.isfinite(shift).all():
        raise RuntimeError("non-finite state after the update")
    try:  # the dynamics noise makes it positive definite; lstsq only if round-off did not
        m2 = float(shift @ np.linalg.solve(cov_pred, shift))
    except np.linalg.LinAlgError:
        m2 = float(shift @ np.linalg.lstsq(cov_pred, shift, rcond=None)[0])
    if m2 > 4.0 * gate ** 2:
        raise RuntimeError(f"the update moved the state {np.sqrt(m2):.0f} sigmas")
    if used is not None:
        z, w = used
        before = float(np.linalg.norm(x_pred[:dim] - z))
        after = float(np.linalg.norm(x_new[:dim] - z))
        if after > max(before, gate * sigma / np.sqrt(w)):
            raise RuntimeError("the update moved the state away from its observation")


def check_above_floor(dyn, x_new, tolerance_m: float) -> None:
    """RuntimeError if a ball that bounces is under its floor by more than `tolerance_m`
    after the update: a step through it is the other branch of the contact."""
    if isinstance(dyn, FloorContact) and math.isfinite(dyn.contact_height):
        if float(x_new[:dyn.dim] @ dyn.up) < dyn.contact_height - tolerance_m:
            raise RuntimeError("the update put the ball under the floor")


def contact_chi2(state_dim: int) -> float:
    """The chi-square 0.999 quantile of a dynamics factor's whitened residual (`state_dim`
    degrees of freedom)."""
    return float(scipy.stats.chi2.ppf(0.999, state_dim))


def contact_slots(factors: gtsam.NonlinearFactorGraph) -> list[int]:
    """The slots of a window's factors (`smoother.getFactors()`, or its graph) holding the
    model's own dynamics factor (a Python CustomFactor over two states: a contact step);
    free flight and frozen steps are GTSAM's linear factors, observations GTSAM's priors."""
    return [k for k in range(factors.size()) if isinstance(factors.at(k), gtsam.CustomFactor)
            and len(factors.at(k).keys()) == 2]


def check_contacts(bounces, after: gtsam.Values, before: gtsam.Values, chi2: float) -> None:
    """RuntimeError if an update (`before` to `after`) raised the whitened squared residual
    of one of the window's older contact steps (`bounces`: the model's factors) by more
    than twice the gate (4 chi2): an observation that passed the gate cannot ask that of a
    step it is not on. One Gauss-Newton step linearises a contact on one side of its
    bounce; the step it takes can put the states on the other, where the model bounces
    before the later time and the state still falls (measured: a rise from 20 to 4e6),
    while the newest state, all that check_update sees, still looks right."""
    for factor in bounces:
        if 2.0 * (factor.error(after) - factor.error(before)) > 4.0 * chi2:
            raise RuntimeError("a contact step no longer fits the window's estimate")


def frozen_contacts(graph: gtsam.NonlinearFactorGraph,
                    values: gtsam.Values) -> gtsam.NonlinearFactorGraph:
    """`graph` with each contact step replaced by its linearisation at `values` (the
    estimate before a failed update, or the window's solve from it): a bounce that falls
    on a sample time leaves the solution on the contact's kink, where a Gauss-Newton step
    from it (iSAM2's next update, even the one that takes the solution in) crosses to the
    other branch again."""
    contacts = set(contact_slots(graph))
    out = gtsam.NonlinearFactorGraph()
    for k in range(graph.size()):
        factor = graph.at(k)
        if k in contacts:
            factor = gtsam.LinearContainerFactor(factor.linearize(values), values)
        out.add(factor)
    return out


def cached(cache: dict, key, make):
    """cache[key], made if missing; the cache is emptied when it holds STEP_CACHE entries,
    so that the stream's memory stays bounded whatever its times and scores."""
    if key not in cache:
        if len(cache) >= STEP_CACHE:
            cache.clear()
        cache[key] = make()
    return cache[key]

"""The fixed-lag smoother's window as GTSAM holds it: a new smoother (iSAM2 or batch) with
the stream's settings, the window's graph (its marginal prior included) and its solve to
convergence by Levenberg-Marquardt, and the check that an incremental update is one a
Kalman update could have made (a Gauss-Newton step on a bounce can land on the contact's
other branch); and the small bounded caches of the step's maps and noises."""

from __future__ import annotations

import gtsam
import numpy as np

from fgphys.io.settings import EstimatorSettings

RELINEARIZE_SIGMAS = 0.1  # iSAM2's relinearisation threshold, in observation sigmas
STEP_CACHE = 16  # step lengths (and scores) whose maps and noises are kept


def new_smoother(backend: str, lag_s: float, sigma: float):
    if backend == "isam2":
        params = gtsam.ISAM2Params()
        # Gauss-Newton (iSAM2's Dogleg was seen to return wild steps after a contact); a
        # step that lands on another branch of a bounce is caught by check_update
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


def cached(cache: dict, key, make):
    """cache[key], made if missing; the cache is emptied when it holds STEP_CACHE entries,
    so that the stream's memory stays bounded whatever its times and scores."""
    if key not in cache:
        if len(cache) >= STEP_CACHE:
            cache.clear()
        cache[key] = make()
    return cache[key]

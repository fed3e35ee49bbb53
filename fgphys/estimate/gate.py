"""The inlier gate and the uncertainty of a solve. GTSAM's marginals give each state's
covariance (a global model's through its rollout's Jacobians from the anchor's, and the
parameters', covariance); the gate picks, per time, the candidate nearest the trajectory
and keeps it where its studentized residual passes the chi-square 0.999 quantile."""

from __future__ import annotations

import gtsam
import numpy as np

from factors.rollout import Rollout
from fgphys.estimate import graph as graphs
from fgphys.estimate.solve import Solve
from fgphys.io.observations import cheapest_per_time

# sqrt of the chi-square 0.999 quantile for 2 and 3 degrees of freedom (a measurement's
# coordinates): the final gate
CHI_GATE = {2: 3.7169, 3: 4.0331}


def gate(problem, states, cov, sigma, threshold, in_graph):
    """(per time the row nearest the trajectory or -1, the sorted rows that pass): a
    candidate passes on its studentized residual, whose variance is sigma^2/w minus the
    estimate's (its measured part's) variance for a row the fit used, plus it for a row the
    fit left out; `threshold` in sigmas."""
    obs, row_time = problem.obs, problem.row_time
    rows = np.flatnonzero(obs.observed)
    k_rows = row_time[rows]
    sq = np.sum(problem.residuals(states, rows) ** 2, axis=1)
    best = cheapest_per_time(sq, k_rows)
    chosen = np.full(len(problem.times), -1)
    chosen[k_rows[best]] = rows[best]
    obs_var = sigma ** 2 / obs.score[rows[best]]
    est_var = (0.0 if cov is None else
               problem.measured_traces(states, cov, rows[best]) / problem.measure.size)
    used = np.isin(rows[best], in_graph)
    resid_var = np.where(used, np.maximum(obs_var - est_var, 0.05 * obs_var), obs_var + est_var)
    keep = best[sq[best] / resid_var < threshold ** 2]
    return chosen, np.sort(rows[keep])


def marginals(solve: Solve):
    """GTSAM's marginals at the solution, or None where it finds the system too poorly
    conditioned to factor (a stiff dynamics at its floor next to a contact can be)."""
    try:
        return gtsam.Marginals(solve.graph, solve.values)
    except RuntimeError:
        return None


def covariances(solve: Solve, marginals) -> np.ndarray | None:
    """Marginal state covariances (None without marginals): a global model's from its
    anchor's (and parameters') through the rollout's Jacobians."""
    if marginals is None:
        return None
    if solve.segments:
        return np.concatenate([_segment_covariances(solve, marginals, i, rollout)
                               for i, (_, rollout) in enumerate(solve.segments)])
    return np.array([marginals.marginalCovariance(graphs.state_key(k))
                     for k in range(len(solve.states))])


def theta_covariance(marginals) -> np.ndarray | None:
    """The estimated parameters' marginal covariance, or None where GTSAM cannot say."""
    if marginals is None:
        return None
    try:
        return marginals.marginalCovariance(graphs.THETA_KEY)
    except RuntimeError:
        return None  # reported as no sigma


def _segment_covariances(solve: Solve, marginals, i: int, rollout: Rollout) -> np.ndarray:
    key = graphs.anchor_key(i)
    anchor = solve.values.atVector(key)
    _, jacobians = rollout.at(anchor, solve.theta)
    if solve.theta is None:
        joint = marginals.marginalCovariance(key)
    else:
        joint = marginals.jointMarginalCovariance(gtsam.KeyVector([key, graphs.THETA_KEY])).fullMatrix()
        jacobians = np.concatenate([jacobians, rollout.theta_jacobians(anchor, solve.theta)], axis=2)
    return np.einsum("kij,jl,kml->kim", jacobians, joint, jacobians)

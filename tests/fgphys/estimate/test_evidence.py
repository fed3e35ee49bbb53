"""fgphys.estimate.evidence on a linear-Gaussian chain, where Laplace's approximation is
exact: a prior on the first state, constant-velocity steps (one a CustomFactor with its
noise model, one a linear factor already whitened, as the smoother's affine steps are) and
observations of the position only (a prior with an infinite sigma on the velocity, as the
smoother's linear observations are; one behind a robust kernel that does not bite). The
evidence must equal -log N(y; mean, covariance) of the observations, computed directly."""

from functools import partial

import gtsam
import numpy as np
import pytest

from fgphys.estimate.evidence import neg_log_evidence

DT = 0.1
A = np.array([[1.0, DT], [0.0, 1.0]])
Q = 0.3 * np.array([[DT ** 3 / 3, DT ** 2 / 2], [DT ** 2 / 2, DT]])
P0, M0 = np.diag([0.5, 2.0]), np.array([0.2, -1.0])
SIGMA = 0.05


def _step_error(this, values, H):
    i, j = this.keys()
    if H is not None:
        H[0], H[1] = A, -np.eye(2)
    return A @ values.atVector(i) - values.atVector(j)


def _graph(y):
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorVector(0, M0, gtsam.noiseModel.Gaussian.Covariance(P0)))
    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(Q), [0, 1],
                                 partial(_step_error)))
    R = np.linalg.cholesky(np.linalg.inv(Q)).T  # whitened, as GTSAM's linear steps are
    linear = gtsam.GaussianFactorGraph()
    linear.add(gtsam.JacobianFactor(1, R @ A, 2, -R, np.zeros(2),
                                    gtsam.noiseModel.Unit.Create(2)))
    zero = gtsam.Values()
    for k in range(3):
        zero.insert(k, np.zeros(2))
    graph.push_back(gtsam.LinearContainerFactor.ConvertLinearGraph(linear, zero))
    position_only = gtsam.noiseModel.Diagonal.Sigmas(np.array([SIGMA, np.inf]))
    for k, value in enumerate(y):
        noise = position_only
        if k == 2:  # a kernel far wider than any residual here: its weight is 1
            noise = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(1e6), position_only)
        graph.add(gtsam.PriorFactorVector(k, np.array([value, 0.0]), noise))
    return graph


def _exact(y):
    """-log N(y; C m, C S C^T + sigma^2 I) of the chain's positions."""
    means, covariances = [M0], [P0]
    for _ in range(2):
        means.append(A @ means[-1])
        covariances.append(A @ covariances[-1] @ A.T + Q)
    # the positions' joint covariance: cov(x_i, x_j) = A^(j-i) S_i for j >= i
    S = np.zeros((3, 3))
    for i in range(3):
        for j in range(i, 3):
            S[i, j] = S[j, i] = (np.linalg.matrix_power(A, j - i) @ covariances[i])[0, 0]
    S += SIGMA ** 2 * np.eye(3)
    r = np.asarray(y) - np.array([m[0] for m in means])
    return 0.5 * (r @ np.linalg.solve(S, r) + np.linalg.slogdet(2 * np.pi * S)[1])


@pytest.mark.parametrize("y", [(0.2, 0.1, -0.05), (0.5, -0.3, 0.4)])
def test_the_evidence_of_a_linear_gaussian_chain_is_exact(y):
    graph = _graph(y)
    start = gtsam.Values()
    for k in range(3):
        start.insert(k, np.zeros(2))
    solution = gtsam.LevenbergMarquardtOptimizer(graph, start).optimize()
    assert neg_log_evidence(graph, solution) == pytest.approx(_exact(y), abs=1e-6)
    # away from the optimum the approximation is not the evidence: the cost is higher
    assert neg_log_evidence(graph, start) > _exact(y) + 1.0

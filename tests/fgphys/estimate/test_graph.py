"""fgphys.estimate.graph: the state keys it computes itself are GTSAM's own symbols."""

import gtsam
import numpy as np
import pytest

from fgphys.estimate.graph import extra_state_prior_redundancy, state_key


def test_state_keys_are_gtsams_symbols():
    for k in (0, 1, 299, 3000, 2 ** 40):
        assert state_key(k) == gtsam.symbol("x", k)
    assert gtsam.Symbol(state_key(77)).string() == "x77"


@pytest.mark.parametrize("spin_sigma, expected", [
    (500.0, 1.5), (5.0, 3.0 * 500.0 ** 2 / (500.0 ** 2 + 25.0)), (None, 0.0)])
def test_the_spin_priors_redundancy_is_its_share_of_what_fixes_the_spin(spin_sigma, expected):
    """One state, its spin under the wide prior and (where spin_sigma) measured: each axis's
    prior row has the redundancy P / (P + M), P and M the prior's and the measurement's
    variances, 0 where nothing else says what the spin is."""
    prior_sigma = 500.0
    key = state_key(0)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorVector(key, np.zeros(9), gtsam.noiseModel.Diagonal.Sigmas(
        np.r_[np.full(6, 0.01), np.full(3, prior_sigma)])))
    if spin_sigma is not None:
        graph.add(gtsam.PriorFactorVector(key, np.zeros(9), gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[np.full(6, 1e9), np.full(3, spin_sigma)])))
    values = gtsam.Values()
    values.insert(key, np.zeros(9))
    marginals = gtsam.Marginals(graph, values)
    assert extra_state_prior_redundancy(np.zeros(9), 3, prior_sigma, marginals) == \
        pytest.approx(expected, rel=1e-6, abs=1e-9)
    # a state without a spin has no such rows
    assert extra_state_prior_redundancy(np.zeros(6), 3, prior_sigma, None) == 0.0

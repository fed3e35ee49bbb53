"""A solved graph's evidence: how likely its observations are under its noise levels, the
states integrated out, not maximised over. Comparing fits by their cost plus their noise's
log-determinants alone (the states held at their optimum) rewards a rigid fit without bound:
as a white-noise intensity q falls, the dynamics' log-determinant falls with it, while the
cost hardly moves. The evidence has the states' information matrix H as well, whose
log-determinant rises by as much, so it stays finite, and it is flat in q where q is about
right: a noise estimate left a little unsettled moves it little (fgphys.video.rolling_shutter
compares readouts by it).

Laplace's approximation about the solution x*, each factor f a density over its last
variable (a dynamics step's later state, an observation's or a prior's own), in the units
the graph's residuals have:

    -log p(z) = E(x*) + sum_f 1/2 log|2 pi Sigma_f| + 1/2 log|H| - d/2 log(2 pi)

with Sigma_f over the components f constrains (an observation of position only says
nothing of the velocity), H = J^T J of the whitened Jacobian (robust weights at x*), and d
the variables' dimension."""

from __future__ import annotations

import gtsam
import numpy as np

RANK_TOLERANCE = 1e-12  # a whitening's singular value below this times its largest is none


def neg_log_evidence(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> float:
    """-log p(z) by Laplace's approximation at `values` (see the module's note)."""
    total = graph.error(values)
    for i in range(graph.size()):
        factor = graph.at(i)
        if factor is not None:
            total += _half_log_det(_whitening(factor, values))
    information = graph.linearize(values).eliminateSequential()
    total += information.logDeterminant() - 0.5 * values.dim() * np.log(2.0 * np.pi)
    return float(total)


def _whitening(factor, values: gtsam.Values) -> np.ndarray:
    """The square-root information of the factor's density over its last variable: its noise
    model's whitening, or for a linear factor (already whitened) its Jacobian's block there."""
    if isinstance(factor, gtsam.LinearContainerFactor):
        linear = factor.linearize(values)
        keys = list(linear.keys())
        before = sum(values.atVector(key).size for key in keys[:-1])
        return linear.jacobian()[0][:, before:]
    noise = factor.noiseModel()
    if isinstance(noise, gtsam.noiseModel.Robust):
        noise = noise.noise()
    return noise.Whiten(np.eye(noise.dim()))


def _half_log_det(whitening: np.ndarray) -> float:
    """1/2 log|2 pi Sigma| over the components the whitening constrains."""
    singular = np.linalg.svd(whitening, compute_uv=False)
    singular = singular[singular > RANK_TOLERANCE * max(float(np.max(singular, initial=0.0)),
                                                        np.finfo(float).tiny)]
    return float(-np.sum(np.log(singular)) + 0.5 * len(singular) * np.log(2.0 * np.pi))

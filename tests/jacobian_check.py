"""The one shared helper that checks a factor's Jacobians against numerical derivatives
(gtsam.utils.numerical_derivative), for factors built with a unit noise model so that the
linearised Jacobian is the raw one. Vector and Rot3 variables alike: the numerical derivative
perturbs a Rot3 through its retract, the chart GTSAM linearises in."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11


def assert_factor_jacobians(factor, values: gtsam.Values, delta: float = 1e-6,
                            rtol: float = 1e-6, atol: float = 1e-7) -> None:
    A, _ = factor.linearize(values).jacobian()
    col = 0
    for key in factor.keys():
        x0 = _value(values, key)

        def error_at(x, key=key):
            moved = gtsam.Values(values)
            moved.update(key, x)
            return factor.unwhitenedError(moved)

        numeric = numericalDerivative11(error_at, x0, delta)
        analytic = A[:, col:col + numeric.shape[1]]
        np.testing.assert_allclose(analytic, numeric, rtol=rtol, atol=atol,
                                   err_msg=f"Jacobian of key {gtsam.DefaultKeyFormatter(key)}")
        col += numeric.shape[1]
    assert col == A.shape[1]


def _value(values: gtsam.Values, key: int):
    try:
        return values.atVector(key)
    except RuntimeError:  # GTSAM names the stored type; the factors here use Rot3 otherwise
        return values.atRot3(key)


def assert_model_jacobian(model, state, dt, delta=1e-6, rtol=1e-6, atol=1e-7) -> None:
    numeric = numericalDerivative11(lambda x: model.step(x, dt), np.asarray(state, float), delta)
    np.testing.assert_allclose(model.jacobian(np.asarray(state, float), dt), numeric,
                               rtol=rtol, atol=atol)

"""Observation factors: a state's position against an observed point, with a weight (the
observation's score) and a robust kernel chosen by name. The kernel's scale is in units of
the observation sigma, so one setting serves any scene's units."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from factors.jacobians import checked

# Scales (in sigmas) at which each kernel starts to give way; the M-estimators' usual 95%
# efficiency values, and for DCS the residual below which it keeps full weight.
DEFAULT_KERNEL_SCALE = {
    "none": 0.0, "huber": 1.345, "cauchy": 2.3849, "tukey": 4.6851,
    "geman_mcclure": 2.5, "dcs": 3.0,
}


def observation_noise(dim: int, sigma: float, score: float = 1.0, kernel: str = "none",
                      scale: float | None = None) -> gtsam.noiseModel.Base:
    """Isotropic noise sigma/sqrt(score), wrapped in the named robust kernel."""
    base = gtsam.noiseModel.Isotropic.Sigma(dim, sigma / np.sqrt(score))
    if kernel == "none":
        return base
    k = DEFAULT_KERNEL_SCALE[kernel] if scale is None else scale
    m = gtsam.noiseModel.mEstimator
    estimator = {
        "huber": lambda: m.Huber.Create(k),
        "cauchy": lambda: m.Cauchy.Create(k),
        "tukey": lambda: m.Tukey.Create(k),
        "geman_mcclure": lambda: m.GemanMcClure.Create(k),
        "dcs": lambda: m.DCS.Create(k * k),
    }[kernel]()
    return gtsam.noiseModel.Robust.Create(estimator, base)


def point_error(z_world: np.ndarray, selector: np.ndarray, this: gtsam.CustomFactor,
                values: gtsam.Values, H: list | None) -> np.ndarray:
    """Position part of the state minus the observed point; `selector` picks the position."""
    state = values.atVector(this.keys()[0])
    if H is not None:
        H[0] = selector
    return selector @ state - z_world


def point_factor(key: int, z_world: np.ndarray, state_dim: int,
                 noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    dim = len(z_world)
    selector = checked(np.eye(dim, state_dim), dim, state_dim, "point factor Jacobian")
    return gtsam.CustomFactor(noise, [key],
                              partial(point_error, np.asarray(z_world, dtype=float), selector))

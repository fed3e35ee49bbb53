"""Observation factors: a state's position against an observed point, with a weight (the
observation's score) and a robust kernel chosen by name. The kernel's scale is in units of
the observation sigma, so one setting serves any scene's units. The factor is GTSAM's own
prior on the whole state with no weight on the velocity rows: native code, no Python call
per evaluation (a CustomFactor costs tens of microseconds through pybind)."""

from __future__ import annotations

import gtsam
import numpy as np

# Scales (in sigmas) at which each kernel starts to give way; the M-estimators' usual 95%
# efficiency values, and for DCS the residual below which it keeps full weight.
DEFAULT_KERNEL_SCALE = {
    "none": 0.0, "huber": 1.345, "cauchy": 2.3849, "tukey": 4.6851,
    "geman_mcclure": 2.5, "dcs": 3.0,
}


def observation_noise(dim: int, sigma: float, score: float = 1.0, kernel: str = "none",
                      scale: float | None = None, state_dim: int | None = None
                      ) -> gtsam.noiseModel.Base:
    """Isotropic noise sigma/sqrt(score) on a position of `dim`, wrapped in the named robust
    kernel. With `state_dim` (a state of position then velocity), rows for the whole state:
    the velocity rows weigh nothing, so the kernel sees the position residual alone."""
    if state_dim is None or state_dim == dim:
        base = gtsam.noiseModel.Isotropic.Sigma(dim, sigma / np.sqrt(score))
    else:
        precisions = np.r_[np.full(dim, score / sigma ** 2), np.zeros(state_dim - dim)]
        base = gtsam.noiseModel.Diagonal.Precisions(precisions)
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


def point_factor(key: int, z_world: np.ndarray, state_dim: int,
                 noise: gtsam.noiseModel.Base) -> gtsam.NonlinearFactor:
    """The state's position against z_world; `noise` from observation_noise(..., state_dim)."""
    z_world = np.asarray(z_world, dtype=float)
    if noise.dim() != state_dim:
        raise ValueError(f"point factor: a noise model of {noise.dim()} rows for a state of "
                         f"{state_dim}; build it with observation_noise(..., state_dim)")
    prior = np.zeros(state_dim)
    prior[:z_world.size] = z_world
    return gtsam.PriorFactorVector(key, prior, noise)

"""The estimator's settings: one frozen dataclass with the paper's Table I as defaults,
overridable from a scene file's `[estimator]` table. `None` means "derive from the data"."""

from __future__ import annotations

from dataclasses import dataclass, fields

KERNELS = ("none", "huber", "cauchy", "tukey", "geman_mcclure", "dcs")


@dataclass(frozen=True)
class EstimatorSettings:
    # observation noise (m); None: estimated from the data (third differences of inliers)
    obs_sigma: float | None = None
    # dynamics weights of the local factors; None: the paper's rule, K1 = 1/obs_sigma^2
    # (displacement weighted like an observation) and K2 = K1 * (1/(2 dt))^2
    k1: float | None = None
    k2: float | None = None
    kernel: str = "huber"  # robust kernel of the observation factors
    kernel_scale: float | None = None  # in units of obs_sigma; None: the kernel's 95% value
    # RANSAC (Table I(c)): iterations, inlier threshold (m), minimum inliers
    ransac_iterations: int = 100
    ransac_threshold: float | None = None  # None: 0.14 x the extent of the observations
    ransac_min_inliers: int | None = None  # None: (t_f - t_i) / (5 t_s)
    seed: int = 0
    gate_sigmas: float | None = None  # final inlier gate (in obs_sigma); None: chi2 0.999
    # Levenberg-Marquardt (Table I(b))
    max_iterations: int = 100
    relative_tolerance: float = 1e-7
    fd_step: float = 1e-6  # central-difference step, relative
    estimate: tuple[str, ...] = ()  # physical parameters to estimate (a later issue)


def settings_keys() -> set[str]:
    return {f.name for f in fields(EstimatorSettings)}

"""The estimator's settings: one frozen dataclass with the paper's Table I as defaults,
overridable from a scene file's `[estimator]` table. `None` means "derive from the data"."""

from __future__ import annotations

from dataclasses import dataclass, fields

KERNELS = ("none", "huber", "cauchy", "tukey", "geman_mcclure", "dcs")
DYNAMICS_NOISE = ("adaptive", "paper")
# what `estimate` may name (see fgphys.estimate.physical)
PARAMETERS = ("restitution", "drag", "floor_height", "floor_tilt", "px_per_m",
              "gravity_direction", "spin", "tangential_restitution", "friction", "magnus",
              "gravity_magnitude", "linear_damping")
# What `detect` may name: (the parameters freed on both sides of its test, those tested).
# A tilt turns the floor about the point under the world's origin, so a floor tilted about
# any other point is a tilt and a height; the tilt is tested with the height free on both
# sides, so that a floor merely a little higher or lower (or a detector's bias at the
# bounces) is not taken for a tilt.
DETECTABLE = {"restitution": ((), ("restitution",)), "drag": ((), ("drag",)),
              "linear_damping": ((), ("linear_damping",)),
              "floor_tilt": (("floor_height",), ("floor_tilt",))}
HELD_MODELS = ("none", "cd", "cv")  # the model-free models (fgphys.estimate.models)
POSE_COSTS = ("geodesic", "paper")  # as factors.rotation.POSE_COSTS


@dataclass(frozen=True)
class EstimatorSettings:
    # observation noise (m); None: estimated from the data (third differences of the
    # inliers to start, then variance component estimation against the fit)
    obs_sigma: float | None = None
    # Local dynamics noise. "adaptive": white-noise acceleration (the unmodelled part of
    # the motion), covariance q [[dt^3/3, dt^2/2], [dt^2/2, dt]] per step, intensity q
    # estimated from the data with the observation noise (variance component estimation)
    # unless `process_noise` (sqrt q, m s^-1.5) fixes it. "paper": the paper's diagonal
    # weights, K1 = 1/obs_sigma^2 (displacement weighted like an observation) and
    # K2 = K1 (1/(2 dt))^2, each overridable by `k1` (m^-2) and `k2` ((m/s)^-2).
    dynamics_noise: str = "adaptive"
    process_noise: float | None = None
    # adaptive: the steps on the floor (a bounce, a roll, rest) get an intensity of their
    # own, estimated apart from the flight's (fgphys.estimate.contact_steps); points only,
    # and where the seed touches the floor. Off by default: docs/estimator.md says why.
    contact_noise: bool = False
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
    # central-difference step of the simulator's Jacobians, relative (x max(1, |x|)); None:
    # the bullet model's own, which spans many contact substeps (see factors/bullet.py)
    fd_step: float | None = None
    # unmodelled impulses (a hit, a kick): sequential RANSAC finds where one trajectory
    # ends and another begins, and each side is solved with its own (fgphys.estimate.impulses)
    detect_impulses: bool = True
    # a recording with a hand in it: cut into flight, floor and held segments, the held
    # ones smoothed by this model-free model (HELD_MODELS), the rest each on its own with
    # the physics (fgphys.estimate.recording); None: the whole input is one free motion
    held_model: str | None = None
    # what the scene may have wrong: a global model tests whether freeing each of these
    # (DETECTABLE) explains the data significantly better, and if so estimates it
    # (fgphys.estimate.smoother); those in `estimate` are estimated anyway
    detect: tuple[str, ...] = ("restitution", "drag", "linear_damping", "floor_tilt")
    # physical parameters to estimate (PARAMETERS, see fgphys.estimate.physical), each with a prior: the
    # configured value, and a standard deviation from `prior_sigma` (a table by name) or
    # the default (fgphys.physical.DEFAULT_PRIOR_SIGMA)
    estimate: tuple[str, ...] = ()
    prior_sigma: tuple[tuple[str, float], ...] = ()
    # The orientation residual of a pose observation: "geodesic", the rotation angle of
    # R_obs^-1 R (radians); "paper", the paper's rotational pose error of the ball, the
    # rms displacement of its points sqrt(2 (1 - cos theta) w^T I w / V) (metres). Its noise
    # level is estimated from the orientations either way.
    pose_cost: str = "geodesic"

    def prior_sigma_of(self, name: str, default: float) -> float:
        return dict(self.prior_sigma).get(name, default)


def settings_keys() -> set[str]:
    return {f.name for f in fields(EstimatorSettings)}

"""The physical parameters a scene can ask the estimator to estimate (`[estimator]
estimate`): which ones each model has, their configured values (the prior's mean), the
prior's widths, and the scene a value of theta stands for, from which the model is built
as for any scene. `px_per_m` is the camera's scale: a wrong scale makes the observed
world a scaled copy of the true one, so it is estimated as that scale acting on the
dynamics (gravity, the floor, drag in observed units), and the estimate is mapped back to
metres at the end (`metres_per_observed_unit`)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from factors.capabilities import DynamicsModel, ForwardSimulator
from factors.parameters import THETA_STEP, ParameterSpace
from fgphys.errors import InputError
from fgphys.io.scene import Scene, rotated

# The prior's standard deviation when `[estimator] prior_sigma` does not set it: wide, so
# that the data decide; px_per_m's is relative to its configured value.
DEFAULT_PRIOR_SIGMA = {"restitution": 0.3, "drag": 0.5, "floor_height": 0.5,
                       "floor_tilt": 0.1, "px_per_m": 0.3, "gravity_direction": 0.1,
                       "spin": 500.0, "tangential_restitution": 0.2, "friction": 0.3,
                       "magnus": 0.01, "gravity_magnitude": 0.5, "linear_damping": 0.5}
UNITS = {"restitution": "", "drag": "1/m", "floor_height": "m", "floor_tilt": "rad",
         "px_per_m": "px/m", "gravity_direction": "rad", "spin": "rad/s",
         "tangential_restitution": "", "friction": "", "magnus": "", "gravity_magnitude": "m/s^2",
         "linear_damping": "1/s"}
# What scene_at clips theta to (px_per_m in units of its configured value)
# friction is held above zero: at zero a bounce has no friction and the ball no spin state
BOUNDS = {"restitution": (0.0, 1.5), "tangential_restitution": (0.0, 1.5), "drag": (0.0, np.inf),
          "px_per_m": (1e-3, np.inf), "friction": (1e-6, np.inf), "magnus": (0.0, np.inf),
          "gravity_magnitude": (1e-3, np.inf), "linear_damping": (0.0, np.inf)}
_NEEDS_FLOOR = {"restitution", "floor_height", "floor_tilt", "tangential_restitution", "friction"}
# Parameters that only act at a contact: a free-flight step does not depend on them, so it
# can stay a native linear factor while they are estimated.
CONTACT_ONLY = frozenset({"restitution", "floor_height", "floor_tilt", "tangential_restitution",
                          "friction"})


@dataclass(frozen=True)
class ParameterEstimate:
    name: str
    value: tuple[float, ...]  # one number, or one per angle
    sigma: tuple[float, ...] | None  # marginal standard deviations; None if not computed
    unit: str

    def as_json(self) -> dict:
        scalar = len(self.value) == 1
        sigma = None if self.sigma is None else (self.sigma[0] if scalar else list(self.sigma))
        return {"value": self.value[0] if scalar else list(self.value), "sigma": sigma}


def parameter_layout(scene: Scene) -> list[tuple[str, int]]:
    """(name, size) of each parameter asked for, in theta's order. A ball that bounces with
    friction has its spin in its state (factors.spin), estimated with the trajectory: no
    parameter of its own."""
    sizes = {"floor_tilt": scene.dim - 1, "gravity_direction": scene.dim - 1,
             "spin": 1 if scene.dim == 2 else 3}
    spin_in_state = scene.friction > 0.0
    return [(name, sizes.get(name, 1)) for name in scene.estimator.estimate
            if not (name == "spin" and spin_in_state)]


def parameter_space(spec, scene: Scene, dynamics: DynamicsModel,
                    dynamics_of: Callable[[Scene], DynamicsModel]) -> ParameterSpace:
    """The parameters `scene` asks the model of `spec` (a fgphys.estimate.models.ModelSpec)
    to estimate; `dynamics` is the model at the configured values, `dynamics_of(scene)`
    builds it for any scene."""
    if not spec.physical:
        raise InputError(f"estimator.estimate: model '{spec.name}' has no physical parameters; "
                         "use ballistic, a bounce or a bullet model")
    layout = parameter_layout(scene)
    asked = {n for n, _ in layout}
    if scene.floor_height is None and asked & _NEEDS_FLOOR:
        raise InputError(f"estimator.estimate: {sorted(asked & _NEEDS_FLOOR)[0]} needs a floor "
                         "(world.floor_height)")
    if not spec.floor and asked & _NEEDS_FLOOR:
        raise InputError(f"estimator.estimate: model '{spec.name}' has no floor to estimate "
                         f"{sorted(asked & _NEEDS_FLOOR)[0]} of; use a bounce model")
    if "friction" in asked and scene.friction <= 0.0:
        raise InputError("estimator.estimate: friction starts from ball.friction; give it a "
                         "value above 0 (a bounce with friction tracks the ball's spin)")
    if "spin" in scene.estimator.estimate and scene.magnus <= 0.0:
        raise InputError("estimator.estimate: spin acts through Magnus lift; set ball.magnus "
                         "(acceleration = magnus * spin x v)")
    px_cfg = _camera_scale(scene) if "px_per_m" in asked else None
    theta0, sigmas, names, lower, upper = [], [], [], [], []
    for param, size in layout:
        value = _configured(scene, param, px_cfg)
        sigma = scene.estimator.prior_sigma_of(param, DEFAULT_PRIOR_SIGMA[param] * (
            px_cfg if param == "px_per_m" else 1.0))
        theta0 += list(value)
        sigmas += [sigma] * size
        names += [param] if size == 1 else [f"{param}[{i}]" for i in range(size)]
        low, high = BOUNDS.get(param, (-np.inf, np.inf))
        scale = px_cfg if param == "px_per_m" else 1.0
        lower += [low * scale] * size
        upper += [high * scale] * size

    def build(theta: np.ndarray):
        return dynamics_of(scene_at(scene, theta, px_cfg))

    # a simulator's slope needs the step its own Jacobians take (see factors/bullet.py)
    step = dynamics.fd_step if isinstance(dynamics, ForwardSimulator) else THETA_STEP
    return ParameterSpace(tuple(names), np.array(theta0, dtype=float),
                          np.array(sigmas, dtype=float), build, step,
                          np.array(lower, dtype=float), np.array(upper, dtype=float))


def _configured(scene: Scene, param: str, px_cfg: float | None) -> tuple[float, ...]:
    if param == "restitution":
        return (scene.restitution,)
    if param == "tangential_restitution":
        return (scene.tangential_restitution,)
    if param == "drag":
        return (scene.drag,)
    if param == "floor_height":
        return (scene.floor_height,)
    if param == "floor_tilt":
        return tuple(scene.floor_tilt) or (0.0,) * (scene.dim - 1)
    if param == "gravity_direction":
        return (0.0,) * (scene.dim - 1)
    if param == "spin":
        return tuple(scene.spin) or (0.0,) * (1 if scene.dim == 2 else 3)
    if param == "friction":
        return (scene.friction,)
    if param == "magnus":
        return (scene.magnus,)
    if param == "gravity_magnitude":
        return (float(np.linalg.norm(scene.gravity)),)
    if param == "linear_damping":
        return (scene.linear_damping,)
    return (px_cfg,)


def _camera_scale(scene: Scene) -> float:
    px = None if scene.camera is None else scene.camera.px_per_m
    if px is None:
        raise InputError("estimator.estimate: px_per_m is the camera's scale; set camera.px_per_m "
                         "(fgphys track sets it from the ball's size when it is missing)")
    return float(px)


def scene_at(scene: Scene, theta: np.ndarray, px_cfg: float | None = None) -> Scene:
    """The scene theta stands for, in observed units (see the module's note on px_per_m).
    Values the physics cannot take (a negative restitution or drag, which LM may try on
    the way) are held at the nearest it can."""
    values = unpack(scene, theta)
    changes = {}
    if "restitution" in values:
        changes["restitution"] = float(np.clip(values["restitution"][0], *BOUNDS["restitution"]))
    if "tangential_restitution" in values:
        changes["tangential_restitution"] = float(np.clip(values["tangential_restitution"][0],
                                                          *BOUNDS["tangential_restitution"]))
    for name in ("drag", "friction", "magnus", "linear_damping"):
        if name in values:
            changes[name] = max(float(values[name][0]), BOUNDS[name][0])
    if "floor_height" in values:
        changes["floor_height"] = float(values["floor_height"][0])
    if "floor_tilt" in values:
        changes["floor_tilt"] = tuple(float(a) for a in values["floor_tilt"])
    if "spin" in values:
        changes["spin"] = tuple(float(w) for w in values["spin"])
    if "gravity_direction" in values:
        # floor_tilt is relative to gravity's direction: the floor turns with it
        angles = tuple(float(a) for a in values["gravity_direction"])
        changes["gravity"] = tuple(rotated(scene.gravity, angles))
    if "gravity_magnitude" in values:
        # the acceleration of free flight as measured (a recording's scale, drag's mean
        # effect), along gravity's direction (turned, if that is estimated too)
        g = np.asarray(changes.get("gravity", scene.gravity), dtype=float)
        magnitude = max(float(values["gravity_magnitude"][0]), BOUNDS["gravity_magnitude"][0])
        changes["gravity"] = tuple(g * (magnitude / np.linalg.norm(g)))
    out = replace(scene, **changes)
    if "px_per_m" in values:
        scale = float(values["px_per_m"][0]) / px_cfg  # observed units per true metre
        scale = max(scale, BOUNDS["px_per_m"][0])
        out = replace(out, gravity=tuple(scale * np.asarray(out.gravity)),
                      floor_height=None if out.floor_height is None else scale * out.floor_height,
                      radius=None if out.radius is None else scale * out.radius,
                      drag=out.drag / scale)
    return out


def unpack(scene: Scene, theta: np.ndarray) -> dict[str, np.ndarray]:
    """theta split by parameter name."""
    out, i = {}, 0
    for name, size in parameter_layout(scene):
        out[name] = np.asarray(theta[i:i + size], dtype=float)
        i += size
    return out


def metres_per_observed_unit(scene: Scene, theta: np.ndarray) -> float:
    """1 where the camera's scale is not estimated; else configured / estimated px_per_m."""
    values = unpack(scene, theta)
    if "px_per_m" not in values:
        return 1.0
    return _camera_scale(scene) / float(values["px_per_m"][0])


def estimates(scene: Scene, theta: np.ndarray, covariance: np.ndarray | None
              ) -> tuple[ParameterEstimate, ...]:
    """Each parameter's estimate as the physics took it (held within BOUNDS, as scene_at
    holds it: LM's theta may sit past a bound it cannot feel), with its marginal sigma."""
    out, i = [], 0
    sigma = None if covariance is None else np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    for name, size in parameter_layout(scene):
        low, high = BOUNDS.get(name, (-np.inf, np.inf)) if name != "px_per_m" else (0.0, np.inf)
        out.append(ParameterEstimate(
            name, tuple(float(np.clip(x, low, high)) for x in theta[i:i + size]),
            None if sigma is None else tuple(float(x) for x in sigma[i:i + size]), UNITS[name]))
        i += size
    return tuple(out)

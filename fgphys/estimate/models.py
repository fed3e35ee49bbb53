"""The model registry: every model name the command line takes (its MODEL), what the
model is, and how its dynamics are built from a scene. The CLI, the demo and the smoother
all read `MODELS`; nothing else lists model names. A model is a dynamics (or none) and a
parametrisation: `none` (no dynamics), `local` (a state per time, dynamics factors between
them) or `global` (one anchor state, rollout factors). Scenes a model cannot represent
are refused here, with the reason; a scene without a floor makes the bounce and bullet
models free flight."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cache, partial
from typing import Callable

import numpy as np

from factors.bullet import FD_STEP, BulletDynamics, BulletSimulator, BulletWorld, Obstacle
from factors.capabilities import DynamicsModel
from factors.bounce import Bounce
from factors.dynamics import ConstantDisplacement, LinearFlight, constant_velocity
from factors.spin import SpinningBall
from factors.parameters import ParameterSpace
from fgphys.errors import InputError
from fgphys.estimate.physical import parameter_space
from fgphys.io.scene import Scene, ball_radius, floor_normal

# of fgphys.io.settings.DETECTABLE, what the bullet models can estimate (their floor is level)
BULLET_DETECTABLE = ("drag",)
# a ball in a world with no floor and no boxes touches nothing: its radius is a formality
NOMINAL_RADIUS_M = 0.05


@dataclass(frozen=True)
class ModelSpec:
    """A model the command line offers: its name, parametrisation, what it is (the help's
    and the README's words), `build(scene, name)` (its dynamics for a scene), RANSAC's
    minimal sample, whether it has physics (unmodelled impulses searched for, physical
    parameters to estimate), whether it uses the scene's floor, whether it is a simulator,
    and its analytic twin (on which the tests of `[estimator] detect` run)."""

    name: str
    parametrisation: str  # "none", "local" or "global"
    summary: str
    build: Callable[[Scene, str], DynamicsModel | None] = field(repr=False)
    min_sample: int = 2
    physical: bool = True
    floor: bool = False
    simulator: bool = False
    analytic_twin: str | None = None


@dataclass(frozen=True)
class ModelChoice:
    spec: ModelSpec
    dynamics: DynamicsModel | None
    # as the spec says, but a local model's dynamics may be solved globally (a seed's refit)
    parametrisation: str
    parameters: ParameterSpace | None = None  # what `[estimator] estimate` asks for
    # What the smoother tests for (`[estimator] detect`, fgphys.estimate.selection) and
    # `extended(params)`: the same model with those parameters estimated as well, built when
    # first asked for (a simulator's is a pybullet world). Global models only.
    detectable: tuple[str, ...] = ()
    extended: Callable[[tuple[str, ...]], "ModelChoice"] | None = field(
        default=None, compare=False, repr=False)
    # a simulator's analytic twin (bounce-global of the same world), on which the tests
    # run: the same physics where the world has no boxes, at a fraction of the cost
    analytic_twin: "ModelChoice | None" = None

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def min_sample(self) -> int:
        """Observations that fix a trajectory: RANSAC's minimal sample."""
        return self.spec.min_sample


def make_model(name: str, scene: Scene) -> ModelChoice:
    spec = MODELS.get(name)
    if spec is None:
        raise InputError(f"unknown model '{name}' (one of: {', '.join(MODEL_NAMES)})")
    choice = ModelChoice(spec, spec.build(scene, name), spec.parametrisation)
    if scene.estimator.estimate and spec.parametrisation != "none":
        if spec.simulator:  # perturbed drag and restitution share its world
            dynamics_of = partial(bullet_dynamics, share=choice.dynamics.simulator)
        else:
            dynamics_of = partial(spec.build, name=name)
        space = parameter_space(spec, scene, choice.dynamics, dynamics_of)
        if space.names:  # none where `spin` alone was asked of a ball whose state holds it
            choice = replace(choice, parameters=space)
    detectable = tuple(p for p in scene.estimator.detect if p not in scene.estimator.estimate)
    if spec.simulator:
        detectable = tuple(p for p in detectable if p in BULLET_DETECTABLE)
    if scene.floor_height is None or not spec.floor:  # nothing to tilt or bounce on
        detectable = tuple(p for p in detectable if p not in ("floor_tilt", "restitution"))
    if spec.parametrisation != "global" or not detectable:
        return choice
    twin = None
    if spec.analytic_twin is not None:
        try:
            twin = make_model(spec.analytic_twin, scene)
        except InputError:  # boxes, friction: no analytic twin, no tests
            return choice
    return replace(choice, detectable=detectable, analytic_twin=twin,
                   extended=cache(partial(_extended, name, scene)))


def _extended(name: str, scene: Scene, params: tuple[str, ...]) -> ModelChoice:
    return make_model(name, extended_scene(scene, params))


def extended_scene(scene: Scene, params: tuple[str, ...]) -> Scene:
    """The scene with `params` estimated as well."""
    settings = scene.estimator
    added = tuple(p for p in params if p not in settings.estimate)
    return replace(scene, estimator=replace(settings, estimate=settings.estimate + added))


def _constant_displacement(scene: Scene, name: str) -> DynamicsModel:
    return ConstantDisplacement(scene.dim)


def _constant_velocity(scene: Scene, name: str) -> DynamicsModel:
    return constant_velocity(scene.dim)


def _flight(scene: Scene, name: str) -> DynamicsModel:
    """Free flight: gravity and linear damping in closed form, integrated where drag or
    Magnus lift act (no floor, whatever the scene says; friction acts only at a contact)."""
    if scene.drag or _lifted(scene):
        return Bounce(scene.gravity, None, scene.radius or 0.0, 1.0, scene.linear_damping,
                      drag=scene.drag, name=name, spin=scene.spin, magnus=scene.magnus)
    return LinearFlight(scene.gravity, scene.linear_damping, name=name)


def _bounce(scene: Scene, name: str) -> DynamicsModel:
    """Flight and event-exact contact with the floor; free flight where there is none; with
    friction at the floor, a ball whose spin is part of its state (factors.spin)."""
    if scene.floor_height is None:
        return _flight(scene, name)
    if scene.boxes:
        raise InputError(f"model '{name}' knows only the floor; world.box obstacles need a "
                         "bullet model")
    if np.linalg.norm(scene.gravity) == 0.0:
        raise InputError(f"model '{name}' needs non-zero world.gravity")
    radius = ball_radius(scene, f"model '{name}' (its centre bounces at floor_height + radius)")
    if scene.friction > 0.0:
        return _spinning(scene, name, radius)
    return Bounce(scene.gravity, scene.floor_height, radius, scene.restitution,
                  scene.linear_damping, name="bounce", drag=scene.drag,
                  floor_normal=floor_normal(scene), spin=scene.spin, magnus=scene.magnus,
                  tangential_restitution=scene.tangential_restitution, inertia=scene.inertia)


def bullet_dynamics(scene: Scene, name: str = "bullet",
                    share: BulletSimulator | None = None) -> BulletDynamics:
    """The pybullet model of the scene (floor, boxes, ball, air drag), with the analytic
    model of the same world without its boxes as the surrogate that guesses RANSAC's
    samples (the simulator's shooting then corrects the guess)."""
    touches = scene.floor_height is not None or scene.boxes
    radius = (ball_radius(scene, f"model '{name}' (it simulates a sphere)") if touches
              else scene.radius or NOMINAL_RADIUS_M)
    if radius <= 0.0:
        raise InputError("ball.radius: the bullet models simulate a sphere; give it a radius > 0")
    if scene.tangential_restitution != 1.0 or "tangential_restitution" in scene.estimator.estimate:
        raise InputError("ball.tangential_restitution: the bullet models take friction "
                         "(ball.friction) instead; use a bounce model")
    if _lifted(scene) or "spin" in scene.estimator.estimate:
        raise InputError("ball.magnus: the bullet models have no Magnus lift; use a bounce model")
    if any(scene.floor_tilt) or "floor_tilt" in scene.estimator.estimate:
        raise InputError("world.floor_tilt: the bullet models keep the floor level (along "
                         "-gravity); use a bounce model")
    boxes = tuple(Obstacle(b.center, b.half_extents, 1.0 if b.restitution is None else b.restitution)
                  for b in scene.boxes)
    world = BulletWorld(scene.gravity, scene.floor_height, radius, scene.mass,
                        scene.restitution, scene.friction, scene.linear_damping, scene.drag, boxes)
    if scene.floor_height is not None and np.linalg.norm(scene.gravity) > 0.0:
        surrogate = Bounce(scene.gravity, scene.floor_height, radius, scene.restitution,
                           scene.linear_damping, drag=scene.drag)
    elif scene.drag:
        surrogate = Bounce(scene.gravity, None, radius, 1.0, scene.linear_damping,
                           drag=scene.drag)
    else:
        surrogate = LinearFlight(scene.gravity, scene.linear_damping)
    fd_step = scene.estimator.fd_step or FD_STEP
    simulator = share if share is not None and share.shares_bodies_with(world) else None
    return BulletDynamics(simulator or BulletSimulator(world), fd_step, surrogate,
                          drag=world.drag, restitution=world.restitution)


def _spinning(scene: Scene, name: str, radius: float) -> SpinningBall:
    """The bounce with Coulomb friction, which trades the ball's spin and its speed along
    the floor: the spin (`[ball] spin`, where the state starts) is part of the state."""
    if scene.dim != 3:
        raise InputError(f"ball.friction: model '{name}' with friction tracks the ball's spin, "
                         "a 3D vector; the scene is 2D")
    if scene.tangential_restitution != 1.0 or "tangential_restitution" in scene.estimator.estimate:
        raise InputError("ball.tangential_restitution: with ball.friction the bounce's effect "
                         "along the floor is the friction's; leave tangential_restitution out")
    return SpinningBall(scene.gravity, scene.floor_height, radius, scene.restitution,
                        scene.friction, drag=scene.drag, magnus=scene.magnus,
                        damping=scene.linear_damping, floor_normal=floor_normal(scene),
                        inertia=scene.inertia, spin=tuple(scene.spin) or (0.0, 0.0, 0.0),
                        name=name)


def _lifted(scene: Scene) -> bool:
    return scene.magnus > 0.0 and (any(scene.spin) or "spin" in scene.estimator.estimate)


_BOUNCE = ("gravity, linear damping, quadratic air drag, Magnus lift and event-exact contact "
           "with a (possibly tilted) floor: restitution, friction that trades spin and speed, "
           "rest and rolling; free flight without a floor")
_BULLET = ("a pybullet world: the floor, static boxes, the ball with its restitution, "
           "friction, linear damping and quadratic air drag; forwards only")

MODELS: dict[str, ModelSpec] = {spec.name: spec for spec in (
    ModelSpec("none", "none", "no dynamics: the best-scored observation at each time as it is",
              lambda scene, name: None, physical=False),
    ModelSpec("cd", "local", "constant displacement (the paper's baseline)",
              _constant_displacement, min_sample=1, physical=False),
    ModelSpec("cv", "local", "constant velocity (the paper's baseline)", _constant_velocity,
              physical=False),
    ModelSpec("ballistic", "local", "gravity, linear damping, quadratic air drag and Magnus "
              "lift, no floor", _flight),
    ModelSpec("bounce-local", "local", _BOUNCE, _bounce, floor=True),
    ModelSpec("bounce-global", "global", _BOUNCE, _bounce, floor=True),
    ModelSpec("bullet-local", "local", _BULLET, bullet_dynamics, floor=True, simulator=True),
    ModelSpec("bullet-global", "global", _BULLET + "; anchored at the first time",
              bullet_dynamics, floor=True, simulator=True, analytic_twin="bounce-global"),
)}
MODEL_NAMES = tuple(MODELS)

"""What a dynamics model can do, as `typing.Protocol`s. Every model is a `DynamicsModel`
(a step and its Jacobian); the other protocols are optional abilities that the layers
above check with `isinstance` and use where a model has them: an affine map for free
flight (GTSAM's own linear factors), a closed-form rollout, a floor to rest and roll on,
gravity (RANSAC's two-point guess), or being a simulator that runs forwards only and
rolls whole trajectories itself. A new model declares nothing: having the methods is
having the ability."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class DynamicsModel(Protocol):
    """What the factors, RANSAC and the smoothers need of every dynamics model."""

    name: str
    dim: int  # spatial dimension: 2 or 3
    state_dim: int  # dim (position only) or 2 * dim (position and velocity)

    def step(self, state: np.ndarray, dt: float) -> np.ndarray: ...

    def jacobian(self, state: np.ndarray, dt: float) -> np.ndarray: ...

    def step_and_jacobian(self, state: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Both at once: what a linearisation needs, without solving the step twice."""
        ...


@runtime_checkable
class AffineSteps(Protocol):
    """A model whose free flight is affine in the state: such steps become GTSAM's own
    linear factors, with no Python call per evaluation."""

    def affine_at(self, state: np.ndarray, dt: float, margin: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray] | None:
        """The step's map x -> A x + b where it is affine for every state within `margin`
        (m) of `state`; None elsewhere."""
        ...

    def free_steps(self, states: np.ndarray, dts, margin: float = 0.0) -> np.ndarray:
        """Per step from each of `states` over its `dts`, whether affine_at has a map."""
        ...


@runtime_checkable
class ClosedFormRollout(Protocol):
    """A model that rolls a state out over many times faster than step by step."""

    def propagate(self, state: np.ndarray, t_s: np.ndarray, index: int) -> np.ndarray | None:
        """The states at every time of sorted `t_s` from `state` at t_s[index]; None where
        the model has no closed form for this state (stepping is used then)."""
        ...


@runtime_checkable
class Gravitating(Protocol):
    """A model with a constant gravitational acceleration (RANSAC's free-flight guess)."""

    gravity: np.ndarray


@runtime_checkable
class Dragged(Protocol):
    """A model with quadratic air drag: acceleration -drag |v| v (1/m)."""

    drag: float


@runtime_checkable
class FloorContact(Protocol):
    """A model with a floor to bounce, rest and roll on: the floor's unit normal `up`, the
    height of the ball's centre in contact along it (-inf without a floor), and the share
    of the normal and the tangential velocity a bounce keeps."""

    up: np.ndarray
    contact_height: float
    restitution: float
    tangential_restitution: float

    def rests(self, state: np.ndarray) -> bool:
        """Whether `state` is at rest on the floor."""
        ...

    def rest_embedding(self) -> tuple[np.ndarray, np.ndarray]:
        """(E, offset): a state at rest on the floor from its coordinates along it."""
        ...

    def rolling_through(self, z_a: np.ndarray, z_b: np.ndarray, dt: float,
                        tolerance: float) -> np.ndarray | None:
        """The state at z_a resting on the floor that rolls to z_b after dt, or None."""
        ...

    def floor_carry(self, reference) -> tuple[np.ndarray, np.ndarray] | None:
        """(M, offset) moving a state from `reference`'s floor to this model's."""
        ...


@runtime_checkable
class ForwardSimulator(Protocol):
    """A model that runs forwards in time only (a simulator; a bounce with friction): whole
    rollouts from the earliest time with their Jacobians, a count of its runs, the
    central-difference step its map needs, an analytic `surrogate` of the same world that
    guesses RANSAC's samples (None where there is none), and `lift` taking a state of the
    surrogate to one of its own."""

    surrogate: DynamicsModel | None
    simulations: int
    fd_step: float

    def rollout(self, state: np.ndarray, t_s: np.ndarray, with_jacobians: bool = False
                ) -> tuple[np.ndarray, np.ndarray | None]: ...

    def lift(self, state: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class ExtraState(Protocol):
    """A model whose state holds more than position and velocity (the spin of a ball that
    bounces with friction): the covariance of that part's change over dt in a local
    dynamics factor."""

    def extra_covariance(self, dt: float, contact_q: float | None = None) -> np.ndarray: ...

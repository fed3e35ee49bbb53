"""Global (rollout) parametrisation: the whole trajectory is a function of the state at one
anchor time. A `Rollout` propagates the anchor through every time once per anchor value
(with the chained Jacobians d state_k / d anchor), and every observation factor reads the
same cached rollout, so a linearisation costs one rollout, not one per factor."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from factors.dynamics import DynamicsModel
from factors.jacobians import FactorError, checked


def propagate(model: DynamicsModel, state: np.ndarray, t_s: np.ndarray, index: int,
              with_jacobians: bool = False):
    """States at every time in sorted `t_s` from `state` at `t_s[index]`, chained step by
    step forwards and backwards; with the Jacobians d state_k / d state if asked."""
    n = model.state_dim
    count = len(t_s)
    states = np.empty((count, n))
    jacobians = np.empty((count, n, n)) if with_jacobians else None
    states[index] = state
    if with_jacobians:
        jacobians[index] = np.eye(n)
    for direction in (1, -1):
        k = index + direction
        while 0 <= k < count:
            prev = k - direction
            dt = float(t_s[k] - t_s[prev])
            if with_jacobians:
                states[k], jac = model.step_and_jacobian(states[prev], dt)
                jacobians[k] = jac @ jacobians[prev]
            else:
                states[k] = model.step(states[prev], dt)
            k += direction
    if not np.all(np.isfinite(states)) or (with_jacobians and not np.all(np.isfinite(jacobians))):
        raise FactorError(f"{model.name} rollout produced non-finite values")
    return states, jacobians


class Rollout:
    """The trajectory as a function of the anchor state, cached on the anchor's value:
    states alone for an error evaluation, states and Jacobians for a linearisation. A
    model with its own `rollout` (a simulator: forwards only, its Jacobian from perturbed
    rollouts) is anchored at the earliest time and rolled out by it."""

    def __init__(self, model: DynamicsModel, t_s: np.ndarray, anchor_index: int = 0):
        self.model = model
        self.t_s = np.asarray(t_s, dtype=float)
        if not getattr(model, "reversible", True) and anchor_index != 0:
            raise ValueError(f"{model.name} runs forwards only: anchor it at the earliest time")
        self.anchor_index = anchor_index
        self.rollouts = 0  # distinct anchors propagated: reported per solve
        self.linearizations = 0  # of them, with Jacobians
        self.linearization_simulations = 0  # a simulator's runs for those (nominal + perturbed)
        self._states = (None, None)
        self._full = (None, None)

    def _propagate(self, anchor, with_jacobians):
        if hasattr(self.model, "rollout"):
            return self.model.rollout(anchor, self.t_s, with_jacobians)
        return propagate(self.model, anchor, self.t_s, self.anchor_index, with_jacobians)

    def states(self, anchor: np.ndarray) -> np.ndarray:
        key = anchor.tobytes()
        if key == self._full[0]:
            return self._full[1][0]
        if key != self._states[0]:
            self._states = (key, self._propagate(anchor, False)[0])
            self.rollouts += 1
        return self._states[1]

    def at(self, anchor: np.ndarray):
        """(states, Jacobians d state_k / d anchor) at this anchor."""
        key = anchor.tobytes()
        if key != self._full[0]:
            counted = getattr(self.model, "simulations", None)  # a simulator counts its runs
            self._full = (key, self._propagate(anchor, True))
            self.linearizations += 1
            self.linearization_simulations += (1 if counted is None
                                               else self.model.simulations - counted)
            if key != self._states[0]:
                self.rollouts += 1
        return self._full[1]

    @property
    def simulations_per_linearization(self) -> float | None:
        """Whole-trajectory runs per linearisation: 1 + 2 x state_dim for a simulator
        (one nominal rollout and its perturbed ones, shared by every factor), 1 for an
        analytic model (its Jacobians chain along the one propagation)."""
        if not self.linearizations:
            return None
        return self.linearization_simulations / self.linearizations


def rollout_point_error(rollout: Rollout, k: int, z_world: np.ndarray, this: gtsam.CustomFactor,
                        values: gtsam.Values, H: list | None) -> np.ndarray:
    """Rolled-out position at time k minus the observed point."""
    anchor = values.atVector(this.keys()[0])
    d = z_world.size
    if H is None:
        return rollout.states(anchor)[k, :d] - z_world
    states, jacobians = rollout.at(anchor)
    H[0] = checked(jacobians[k, :d, :], d, rollout.model.state_dim, "rollout Jacobian")
    return states[k, :d] - z_world


def rollout_point_factor(rollout: Rollout, anchor_key: int, k: int, z_world: np.ndarray,
                         noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    return gtsam.CustomFactor(noise, [anchor_key],
                              partial(rollout_point_error, rollout, k, np.asarray(z_world, float)))

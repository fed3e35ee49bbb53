"""A trajectory as a model's states: positions only, positions and velocities, or those and
more (a spinning ball's spin), from whatever a seed or another model gives."""

from __future__ import annotations

import numpy as np

from factors.capabilities import ForwardSimulator


def states_for(model, states: np.ndarray, times, dim: int) -> np.ndarray:
    """`states` as `model`'s (a fgphys.estimate.models.ModelChoice): positions only, or
    positions and velocities (the seed's own, or differentiated where the seed had none),
    and for a state with more (a spin) the model's own start for it."""
    n = model.dynamics.state_dim
    if states.shape[1] == n:
        return states
    if n == dim:
        return states[:, :dim]
    if states.shape[1] < 2 * dim:  # positions only: velocities differentiated
        states = np.hstack([states[:, :dim], gradient(times, states[:, :dim])])
    states = states[:, :2 * dim]
    if n > 2 * dim and isinstance(model.dynamics, ForwardSimulator):
        return np.array([model.dynamics.lift(s) for s in states])
    return states


def gradient(times, positions):
    if len(times) < 2:
        return np.zeros_like(positions)
    return np.gradient(positions, times, axis=0)

"""Contacts within a hair of a step's end. A bounce model's step is exact physics, and its
prediction jumps by the whole impact as the step's first contact crosses the step's end: a
real throw's landing step ended within 0.6 mm of the contact height at 6.4 m/s down, a trial
step of 2 mm moved the contact past the end, that factor's cost went from 0.3 to 744, and
Levenberg-Marquardt rejected every trial from there. The factors stay as they are; this
module finds such steps at a solution and solves again from a start with the contact on the
step's other side, keeping whichever solution has the lower cost. A factor that chose
between the two sides itself (the lower of two continuous costs) let the impact fall up to
half a step from the floor, and from one camera that freedom became depth (docs/estimator.md)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from factors.dynamics import time_to_contact
from fgphys.estimate.contact_steps import has_floor

# A contact this share of a step from the step's end sits at the jump: LM's trial steps cross
# it. About 0.8 ms at 60 Hz (5 mm of a 6.4 m/s landing), 2 ms at 25 fps.
CROSSING_SHARE = 0.05
MIN_ACROSS_M = 1e-3  # the start's end height at least this far on the contact's other side
# The other side is kept where it lowers the cost (GTSAM's: half the whitened squares) by more
# than this, a likelihood ratio of e. Closer, the two are one fit's two near-equal minima
# (a real flight's bounce 1.5 mm from a 25 fps frame, on noise-free pixels: 10.99 and 10.68),
# and taking the lower in every pass swung the inliers from 12 to 5 and to 2, then failed; the
# stall it is for gained 30 (111.8 to 81.9).
MIN_COST_GAIN = 1.0


def near_crossings(dyn, times: np.ndarray, states: np.ndarray) -> list[tuple[int, float]]:
    """(k, the height above the contact height at step k's end) of each step whose free
    flight, falling under gravity alone, reaches the floor within CROSSING_SHARE of a step
    of its end; none for a model without a floor."""
    if not has_floor(dyn):
        return []
    up = np.asarray(dyn.up, dtype=float)
    dim = len(up)
    g = float(-(up @ np.asarray(dyn.gravity, dtype=float)))
    if g <= 0.0:
        return []
    found = []
    for k, dt in enumerate(np.diff(times)):
        height = float(up @ states[k, :dim]) - dyn.contact_height
        speed = float(up @ states[k, dim:2 * dim])
        if height < 0.0 or speed >= 0.0:
            continue
        reached = time_to_contact(height, speed, (1.0 + CROSSING_SHARE) * dt, 0.0, g)
        if reached is not None and reached >= (1.0 - CROSSING_SHARE) * dt:
            found.append((k, height + speed * dt - 0.5 * g * dt * dt))
    return found


def across(dyn, times: np.ndarray, states: np.ndarray, k: int, height_at_end: float
           ) -> np.ndarray:
    """States with step k's contact moved to its other side: state k shifted along the
    floor's normal so that its end height is mirrored about the contact height (at least
    MIN_ACROSS_M across), state k + 1 its prediction from there."""
    up = np.asarray(dyn.up, dtype=float)
    target = -np.sign(height_at_end or 1.0) * max(abs(height_at_end), MIN_ACROSS_M)
    moved = np.array(states, dtype=float)
    moved[k, :len(up)] += (target - height_at_end) * up
    moved[k + 1] = dyn.step(moved[k], float(times[k + 1] - times[k]))
    return moved


def across_crossings(dyn, times: np.ndarray, states: np.ndarray, solution, cost: float,
                     resolve: Callable, skip: frozenset = frozenset()
                     ) -> tuple[object, float, tuple[int, ...]]:
    """(solution, cost, the steps tried and not kept): the given solution, or the
    lowest-cost of LM again from each near crossing's other side (but the steps in `skip`)
    where it is lower by more than MIN_COST_GAIN. `resolve(start_states)` solves from a
    start and gives (solution, cost), or None where that solve fails."""
    best, best_cost, rejected = solution, cost, []
    for k, height_at_end in near_crossings(dyn, times, states):
        if k in skip:
            continue
        candidate = resolve(across(dyn, times, states, k, height_at_end))
        if candidate is not None and candidate[1] < best_cost - MIN_COST_GAIN:
            best, best_cost = candidate
        else:
            rejected.append(k)
    return best, best_cost, tuple(rejected)

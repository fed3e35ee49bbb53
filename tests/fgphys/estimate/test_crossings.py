"""fgphys.estimate.crossings: a contact within a hair of a step's end is found, and moved to
the step's other side; the lower-cost solve is kept."""

from pathlib import Path

import numpy as np
import pytest

from factors.bounce import Bounce
from factors.spin import SpinningBall
from fgphys.estimate import passes
from fgphys.estimate.crossings import (CROSSING_SHARE, MIN_COST_GAIN, across, across_crossings,
                                      near_crossings)
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.study.metrics import rms
from tests.fgphys.helpers import load_script, real_recording

G3 = (0.0, 0.0, -9.81)
R = 0.0447
DT = 1.0 / 60.0
MODELS = {"frictionless": lambda: Bounce(G3, 0.0, R, 0.4),
          "spinning": lambda: SpinningBall(G3, 0.0, R, 0.4, 0.5)}


def _landing(model, offset_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Two steps of DT; the ball falls at 6.4 m/s and reaches the floor offset_s after the
    first step's end (before it, where negative)."""
    t = DT + offset_s
    z0 = R + 6.4 * t + 0.5 * 9.81 * t * t
    state = np.zeros(model.state_dim)
    state[:6] = [0.0, 0.0, z0, 0.5, 0.0, -6.4]
    states = [state]
    for _ in range(2):
        states.append(model.step(states[-1], DT))
    return np.array([0.0, DT, 2 * DT]), np.array(states)


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("offset_s", [-0.3e-3, -0.05e-3, 0.05e-3, 0.3e-3])
def test_a_contact_at_a_steps_end_is_found_and_moved_across(name, offset_s):
    model = MODELS[name]()
    times, states = _landing(model, offset_s)
    found = near_crossings(model, times, states)
    assert [k for k, _ in found] == [0]
    height_at_end = found[0][1]
    # falling at 6.4 m/s: the end's height is the flight still to go, to a few per cent
    assert height_at_end == pytest.approx(6.4 * offset_s, rel=0.05)
    moved = across(model, times, states, 0, height_at_end)
    shift = moved[0, 2] - states[0, 2]
    assert shift == pytest.approx(-2.0 * height_at_end if abs(height_at_end) > 1e-3
                                  else -np.sign(height_at_end) * 1e-3 - height_at_end)
    # on the other side the step's end velocity is the other mode's: the impact by the end
    # where there was none, or none where there was one
    bounced_before = states[1, 5] > 0.0
    bounced_now = moved[1, 5] > 0.0
    assert bounced_before != bounced_now
    np.testing.assert_allclose(moved[1], model.step(moved[0], DT))


@pytest.mark.parametrize("name", MODELS)
def test_a_contact_far_from_a_steps_end_or_no_floor_is_no_crossing(name):
    model = MODELS[name]()
    times, states = _landing(model, 3.0 * CROSSING_SHARE * DT)
    assert near_crossings(model, times, states) == []
    times, states = _landing(model, -3.0 * CROSSING_SHARE * DT)
    assert [k for k, _ in near_crossings(model, times, states)] == []
    no_floor = Bounce(G3, None, R, 0.4)
    times, states = _landing(no_floor, 0.0)
    assert near_crossings(no_floor, times, states) == []


def _solving_to(cost: float):
    """A resolve that records its starts and lands at `cost`, and the starts it saw."""
    starts = []

    def resolve(start):
        starts.append(start)
        return "across", cost
    return resolve, starts


def test_the_lower_cost_solve_is_kept_and_a_failed_one_skipped():
    model = MODELS["frictionless"]()
    times, states = _landing(model, 0.05e-3)
    lower, starts = _solving_to(1.0)
    higher = 1.0 + 1.5 * MIN_COST_GAIN
    assert across_crossings(model, times, states, "here", higher, lower) == ("across", 1.0, ())
    assert starts and starts[0][0, 2] < states[0, 2]  # moved down: the contact within the step
    assert across_crossings(model, times, states, "here", 0.5, lower) == ("here", 0.5, (0,))
    # lower by less than the margin: the two sides are one fit's near-equal minima
    barely = 1.0 + 0.5 * MIN_COST_GAIN
    assert across_crossings(model, times, states, "here", barely, lower) == ("here", barely, (0,))
    assert across_crossings(model, times, states, "here", higher, lambda s: None) == \
        ("here", higher, (0,))


def test_a_step_not_kept_before_is_not_tried_again():
    model = MODELS["frictionless"]()
    times, states = _landing(model, 0.05e-3)
    lower, starts = _solving_to(0.0)
    assert across_crossings(model, times, states, "here", 5.0, lower, frozenset({0})) == \
        ("here", 5.0, ())
    assert starts == []
    assert across_crossings(model, times, states, "here", 5.0, lower, frozenset({1}))[0] == \
        "across"


MOCAP_THROWS = Path(__file__).resolve().parents[3] / "scripts" / "evaluate_mocap_throws.py"


@pytest.mark.slow  # throw 1 smoothed twice: about 40 s
def test_a_real_landing_at_a_steps_end_is_solved_from_its_other_side(monkeypatch):
    """Issue 21: real throw 1 as the sensor sees it (60 Hz, 1 cm noise, 10% outliers, seed
    offset 0) lands within a hair of a frame's end; the second pass stalls at a cost of 111.8
    where the contact's other side reaches 81.9. With the passes solving across from the
    second on: 5.5 mm RMS against the mocap; without: 8.4 mm (the tuned RTS: 9.3)."""
    study = load_script(MOCAP_THROWS, monkeypatch)
    real_recording(study.DATA.name)
    t_s, truth, z = study.sensor_view(1, *study.load(), seed_offset=0)
    obs = Observations(t_s=t_s, p_world=z, score=np.ones(len(t_s)))
    scene = study.scene_for(0.5)
    across = rms(smooth(obs, scene, "bounce-local").p_world, truth)
    monkeypatch.setattr(passes, "FIRST_ACROSS_PASS", passes.MAX_PASSES + 1)
    stalled = rms(smooth(obs, scene, "bounce-local").p_world, truth)
    # the noise is 1 cm an axis: a smoother of 109 times that keeps the bounce's physics is
    # well under it; the stalled solve is no better than its starting point
    assert across < 0.8 * stalled and across < 0.7 * study.NOISE_M, (across, stalled)

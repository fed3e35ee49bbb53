import numpy as np

from fgphys.estimate.gaps import bridged
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import decode_scene

SIGMA_M = 0.005
SCENE = decode_scene(b"[world]\ngravity = [0.0, 0.0, -9.81]\n")


def _flight(hidden, seed=0, hand=False):
    """60 Hz, 1 s: a ball thrown up (apex at 0.35 s), unseen where `hidden`; with `hand`,
    pushed sideways at 20 m/s^2 through the hidden stretch (no free flight)."""
    t = np.arange(60) / 60.0
    p = np.column_stack([0.4 * t, 0.1 * t, 1.0 + 3.5 * t - 0.5 * 9.81 * t ** 2])
    if hand:
        push = np.clip(t - 0.25, 0.0, None)
        p[:, 0] += 0.5 * 20.0 * push ** 2
    rng = np.random.default_rng(seed)
    seen = p + rng.normal(0.0, SIGMA_M, p.shape)
    seen[hidden(t)] = np.nan
    return t, p, Observations(t, seen, np.ones(len(t)))


def test_a_gap_near_the_apex_is_the_flight_not_a_straight_line():
    hidden = lambda t: (t > 0.2) & (t < 0.55)
    t, truth, obs = _flight(hidden)
    cv = smooth(obs, SCENE, "cv")
    out = bridged(obs, cv, SCENE)
    gap = hidden(t)
    error = lambda r: float(np.sqrt(np.mean(np.sum((r.p_world[gap] - truth[gap]) ** 2, axis=1))))
    # the free flight through n detections around the gap (its start, velocity and
    # acceleration: 9 numbers) is known to about sigma sqrt(9 / n) at the seen times and
    # somewhat worse inside the gap: twice that bounds it; cv, which knows no gravity,
    # bends across the apex too little
    note, = [note for note in out.notes if "bridged" in note]
    n = int(note.split("flight of ")[1].split()[0])
    assert n >= 25
    assert error(out) < 2.0 * SIGMA_M * np.sqrt(9.0 / n) < error(cv)
    assert np.array_equal(out.p_world[~gap], cv.p_world[~gap])


def test_a_gap_where_a_hand_pushes_is_left_as_it_was():
    hidden = lambda t: (t > 0.22) & (t < 0.5)
    _, _, obs = _flight(hidden, hand=True)
    cv = smooth(obs, SCENE, "cv")
    out = bridged(obs, cv, SCENE)
    assert np.array_equal(out.p_world, cv.p_world)
    assert not any("bridged" in note for note in out.notes)

import numpy as np
import pytest

from fgphys.study.gospa import Track, gospa, score_tracks, tracks_at

C = 0.1  # m, the cut-off of every case below; p = 2


def test_identical_sets_give_zero():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    terms = gospa(x, x.copy(), c=C)
    assert terms.value == 0.0
    assert (terms.missed, terms.false) == (0, 0)
    assert sorted(terms.pairs) == [(0, 0), (1, 1)]


def test_one_truth_no_estimate_is_c_over_root_two():
    # one missed object: (c^2 / 2)^(1/2) = c / sqrt(2) = 0.0707107 m
    terms = gospa(np.zeros((1, 3)), np.zeros((0, 3)), c=C)
    assert terms.value == pytest.approx(C / np.sqrt(2.0), rel=1e-12)
    assert (terms.missed, terms.false, terms.pairs) == (1, 0, ())
    # and one false estimate alone costs the same
    assert gospa(np.zeros((0, 3)), np.zeros((1, 3)), c=C).value == pytest.approx(C / np.sqrt(2.0))
    assert gospa(np.zeros((0, 3)), np.zeros((0, 3)), c=C).value == 0.0


def test_a_pair_closer_than_c_costs_its_distance():
    # (0.03^2)^(1/2) = 0.03 m, all of it localisation
    terms = gospa(np.zeros((1, 3)), np.array([[0.0, 0.03, 0.0]]), c=C)
    assert terms.value == pytest.approx(0.03, rel=1e-12)
    assert terms.localisation == pytest.approx(0.03, rel=1e-12)
    assert terms.pairs == ((0, 0),)


def test_a_pair_beyond_c_is_one_missed_and_one_false():
    # (c^2 / 2 + c^2 / 2)^(1/2) = c = 0.1 m, not 0.25
    terms = gospa(np.zeros((1, 3)), np.array([[0.25, 0.0, 0.0]]), c=C)
    assert terms.value == pytest.approx(C, rel=1e-12)
    assert (terms.missed, terms.false, terms.pairs) == (1, 1, ())
    assert terms.localisation == 0.0


def test_the_optimal_pairing_beats_the_greedy_one():
    # truths at x = 0 and 0.05, estimates at x = 0.04 and 0.09. Greedy takes the closest
    # pair first (truth 1 - estimate 0, 0.01) and is left with truth 0 - estimate 1 (0.09):
    # 0.01^2 + 0.09^2 = 0.0082. The optimum pairs 0-0 and 1-1 at 0.04 each:
    # 2 * 0.04^2 = 0.0032, d = sqrt(0.0032) = 0.0565685 m.
    truth = np.array([[0.0, 0, 0], [0.05, 0, 0]])
    est = np.array([[0.04, 0, 0], [0.09, 0, 0]])
    terms = gospa(truth, est, c=C)
    assert terms.value == pytest.approx(np.sqrt(0.0032), rel=1e-9)
    assert sorted(terms.pairs) == [(0, 0), (1, 1)]


def test_the_count_mismatch_is_charged_per_object():
    # two truths, one estimate 0.02 m from the second: the pair 0.02 m and one missed,
    # (0.02^2 + 0.1^2 / 2)^(1/2) = sqrt(0.0054) = 0.0734847 m
    terms = gospa(np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([[1.02, 0, 0]]), c=C)
    assert terms.value == pytest.approx(np.sqrt(0.0054), rel=1e-9)
    assert terms.pairs == ((1, 0),)
    assert (terms.missed, terms.false) == (1, 0)


def test_alpha_other_than_two_is_refused():
    with pytest.raises(ValueError, match="alpha"):
        gospa(np.zeros((1, 3)), np.zeros((1, 3)), alpha=1.0)


def test_tracks_at_matches_times_within_a_nanosecond():
    track = Track(7, np.array([0.0, 0.1, 0.2]), np.arange(9.0).reshape(3, 3))
    ids, p = tracks_at([track], 0.1 + 1e-10)
    assert ids == [7]
    np.testing.assert_array_equal(p, [[3.0, 4.0, 5.0]])
    assert tracks_at([track], 0.1 + 1e-6)[0] == []
    assert tracks_at([track], 0.3)[0] == []


def _crossing(swap: bool):
    """Two balls crossing along x (ball 0 left to right, ball 1 right to left, y 0.02 m
    apart so they never coincide); two tracks, 1 mm off each ball. With `swap` each track
    follows its ball up to the crossing and the other ball after it."""
    times = np.arange(11) * 0.1
    x = times  # ball 0: 0 -> 1; ball 1: 1 -> 0, they meet at t = 0.5
    truth = np.stack([np.column_stack([x, np.zeros(11), np.zeros(11)]),
                      np.column_stack([1.0 - x, np.full(11, 0.02), np.zeros(11)])], axis=1)
    follow_a = truth[:, 0].copy()
    follow_b = truth[:, 1].copy()
    if swap:
        follow_a[6:], follow_b[6:] = truth[6:, 1], truth[6:, 0]
    tracks = [Track(0, times, follow_a + 0.001), Track(1, times, follow_b + 0.001)]
    return times, truth, tracks


def test_a_swap_at_a_crossing_is_one_switch_per_ball():
    times, truth, tracks = _crossing(swap=True)
    summary = score_tracks(times, truth, tracks, c=C)
    assert summary.identity_switches == 2
    # every time: two pairs at 1 mm * sqrt(3) each, sqrt(2 * 3e-6) = 2.449 mm
    np.testing.assert_allclose(summary.per_time, np.sqrt(6e-6), rtol=1e-9)
    assert (summary.missed, summary.false) == (0, 0)


def test_no_swap_is_no_switch():
    times, truth, tracks = _crossing(swap=False)
    assert score_tracks(times, truth, tracks, c=C).identity_switches == 0


def test_an_unpaired_gap_does_not_reset_the_identity():
    times, truth, tracks = _crossing(swap=True)
    # the tracks vanish at times 4-7 and then come back swapped: still a switch per ball
    gap = (times < 0.35) | (times > 0.75)
    tracks = [Track(t.id, t.t_s[gap], t.p_world[gap]) for t in tracks]
    summary = score_tracks(times, truth, tracks, c=C)
    assert summary.identity_switches == 2
    assert (summary.missed, summary.false) == (8, 0)


def test_absent_balls_are_not_missed():
    times, truth, tracks = _crossing(swap=False)
    truth = truth.copy()
    truth[:3, 1] = np.nan  # ball 1 not there yet; track 1 there is a false estimate
    summary = score_tracks(times, truth, tracks, c=C)
    assert (summary.missed, summary.false) == (0, 3)
    # those times: one pair at sqrt(3) mm plus one false: sqrt(3e-6 + 0.005)
    np.testing.assert_allclose(summary.per_time[:3], np.sqrt(3e-6 + 0.005), rtol=1e-9)

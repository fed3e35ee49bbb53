"""Cutting a recording into flight, floor and held segments (fgphys.estimate.segmentation)."""

import numpy as np
import pytest

from fgphys.estimate.segmentation import (HELD_SHARE_OF_G, Floor, _cleaned, find_segments,
                                          gross_outliers, window_fits, window_times)
from tests.fgphys.estimate.recording_case import G, RADIUS, throw_recording


def _segments(rec, sigma):
    floor = Floor(np.array([0.0, 0.0, 1.0]), RADIUS, max(RADIUS / 4, 3 * sigma))
    return find_segments(rec.t_s, rec.p_obs, G, floor, sigma)


@pytest.mark.parametrize("rate_hz", [60.0, 100.0, 300.0])
def test_held_flight_floor_held_with_the_release_and_pickup_within_3_times(rate_hz):
    sigma = 0.0002  # motion capture's
    rec = throw_recording(seed=3, sigma_m=sigma, rate_hz=rate_hz)
    segs = _segments(rec, sigma)
    assert [s.kind for s in segs] == ["held", "flight", "floor", "held"]
    assert abs(segs[1].first - rec.release) <= 3
    # the flight holds the first impact and the hop (the bounce models' business) and
    # ends where the ball settles to roll
    assert abs(segs[2].first - rec.settle) <= 3
    # the pickup is seen once the ball leaves the floor's band: lifted at 15 m/s^2, a
    # quarter radius takes sqrt(2 band / 15) s
    late = int(np.ceil(np.sqrt(2 * RADIUS / 4 / 15.0) * rate_hz))
    assert -3 <= segs[3].first - rec.pickup <= late + 3
    assert segs[0].first == 0 and segs[-1].last == len(rec.t_s) - 1
    assert all(a.last + 1 == b.first for a, b in zip(segs, segs[1:]))


def test_a_gap_in_the_tracking_belongs_to_the_segment_before_it():
    sigma = 0.0002
    rec = throw_recording(seed=4, sigma_m=sigma, rate_hz=100.0)
    p = rec.p_obs.copy()
    p[100:110] = np.nan  # lost for 0.1 s in flight
    segs = find_segments(rec.t_s, p, G, Floor(np.array([0.0, 0.0, 1.0]), RADIUS, RADIUS / 4),
                         sigma)
    assert [s.kind for s in segs] == ["held", "flight", "floor", "held"]
    assert segs[1].first <= 100 and segs[1].last >= 110


def test_without_a_floor_the_roll_is_held():
    sigma = 0.0002
    rec = throw_recording(seed=5, sigma_m=sigma, rate_hz=100.0)
    segs = find_segments(rec.t_s, rec.p_obs, G, None, sigma)
    assert [s.kind for s in segs][:2] == ["held", "flight"]
    assert "floor" not in [s.kind for s in segs]


def test_window_acceleration_of_free_fall_is_gravity_within_its_standard_error():
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 1.0, 0.01)
    sigma = 0.001
    p = np.array([0.0, 0.0, 2.0]) + np.outer(t, [1.0, 0.5, 3.0]) + 0.5 * np.outer(t ** 2, G)
    a, sd, _ = window_fits(t, p + rng.normal(0.0, sigma, p.shape), sigma)
    z = np.linalg.norm(a - G, axis=1) / sd
    # |a - g| / sd is chi with 3 degrees of freedom: its 0.999 quantile is 4.03
    assert np.mean(z < 4.03) > 0.98
    # the predicted standard error (window_times' formula) is the fit's, within 20%
    w = 15
    predicted = 2 * sigma * np.sqrt(180 / (w * (w ** 2 - 1) * (w ** 2 - 4))) / 0.01 ** 2
    assert np.median(sd) == pytest.approx(predicted, rel=0.2)


def test_the_window_grows_with_the_noise_so_a_hand_stays_distinguishable():
    t = np.arange(0.0, 20.0, 1 / 300)
    tolerance = HELD_SHARE_OF_G * 9.81
    assert window_times(t, 0.0001, tolerance) == 15
    small, large = window_times(t, 0.001, tolerance), window_times(t, 0.01, tolerance)
    assert 15 < small < large and small % 2 == 1 and large % 2 == 1


def test_an_isolated_wild_point_is_a_gross_outlier_and_a_push_is_not():
    t = np.arange(0.0, 1.0, 0.01)
    p = np.column_stack([t, 0 * t, 1.0 + 2.0 * t ** 2])
    p[30:] += np.column_stack([0 * t[30:], 0 * t[30:], 15.0 * (t[30:] - t[30]) ** 2])
    p[60, 2] += 0.05
    wild = gross_outliers(t, p, 0.001)
    assert np.flatnonzero(wild).tolist() == [60]


def test_short_runs_join_their_neighbours_and_a_catch_at_the_end_stays():
    # flight, a short hold (a soft ball's ringing), flight, a short floor run (the window over
    # a bounce) between flight and floor, floor, then a short hold at the end (a catch)
    runs = [(0, 0, 39), (2, 40, 44), (0, 45, 99), (2, 100, 103), (1, 104, 199), (2, 200, 205)]
    assert _cleaned(runs, 15) == [(0, 0, 103), (1, 104, 199), (2, 200, 205)]
    # a flight too short to tell from a hand moving the ball at nearly free fall is held
    assert _cleaned([(2, 0, 99), (0, 100, 120), (2, 121, 200)], 15) == [(2, 0, 200)]

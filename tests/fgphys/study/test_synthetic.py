"""The sensor views of the real recordings (fgphys.study.synthetic.with_outliers)."""

import numpy as np

from fgphys.study.synthetic import with_outliers


def test_exactly_the_share_of_rows_is_replaced_and_the_rest_is_gaussian():
    p_true = np.zeros((1000, 3))
    z = with_outliers(p_true, np.random.default_rng(0), 0.01, 0.1, 10.0, 20.0)
    wild = np.all(z >= 10.0, axis=1)  # outliers far from any Gaussian draw
    assert wild.sum() == 100 and np.all(z[wild] < 20.0)
    # the rest: 2,700 draws, so the sample sd is within 1.4% of sigma (1 sd): 5% is 3.6 sd
    assert np.all(np.abs(z[~wild]) < 1.0)
    assert abs(np.std(z[~wild]) / 0.01 - 1.0) < 0.05


def test_the_order_of_the_rows_changes_which_draw_goes_where_not_what_is_drawn():
    p_true = np.zeros((200, 2))
    plain = with_outliers(p_true, np.random.default_rng(1), 0.01, 0.1, 10.0, 20.0)
    ordered = with_outliers(p_true, np.random.default_rng(1), 0.01, 0.1, 10.0, 20.0,
                            sorted_rows=True)
    wild = np.all(plain >= 10.0, axis=1)
    np.testing.assert_array_equal(wild, np.all(ordered >= 10.0, axis=1))
    np.testing.assert_array_equal(np.sort(plain[wild], axis=0), np.sort(ordered[wild], axis=0))

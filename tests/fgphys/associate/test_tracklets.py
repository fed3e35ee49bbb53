import numpy as np

from fgphys.associate.identities import chains, kept
from fgphys.associate.tracklets import AssociationSettings, Tracklet, link, predict
from tests.fgphys.associate.cases import G, detections, five_balls, flights


def test_predict_is_exact_on_a_parabola():
    t, truth = flights([[0.0, 0.0, 1.0]], [[0.5, -0.2, 3.0]], 0.2)
    for k in (2, 4, 8):
        p = predict(t[:k], truth[:k, 0], 0.5, G)
        exact = truth[0, 0] + 0.5 * np.array([0.5, -0.2, 3.0]) + 0.5 * 0.25 * G
        assert np.allclose(p, exact, atol=1e-12)


def test_one_point_stays_put():
    assert np.array_equal(predict(np.array([1.0]), np.array([[1.0, 2.0, 3.0]]), 2.0, G),
                          [1.0, 2.0, 3.0])


def _purity(rows, truth_id):
    """The share of an object's rows that come from its most common ball."""
    ids = truth_id[rows]
    return np.bincount(ids[ids >= 0]).max() / len(ids)


def test_crossing_paths_keep_their_identities():
    # two balls thrown towards each other through one point at one time (t = 0.5 s)
    t, truth = flights([[-1.0, 0.0, 1.0], [1.0, 0.02, 1.0]],
                       [[2.0, 0.0, 3.0], [-2.0, -0.04, 3.0]], 1.0)
    assert np.linalg.norm(truth[30, 0] - truth[30, 1]) < 0.02
    t_s, p, truth_id = detections(t, truth, seed=3, clutter_per_frame=0.5)
    objects = kept(chains(link(t_s, p, G), p, G), 2, 10)
    assert len(objects) == 2
    # where the two are closer than a few noise sigmas their detections are the same
    # point; everywhere else each object has one ball's
    apart = np.linalg.norm(truth[:, 0] - truth[:, 1], axis=1) > 0.03
    for rows in objects:
        k = np.searchsorted(t, t_s[rows])
        ids = truth_id[rows][apart[k]]
        assert len(set(ids[:5])) == 1 and np.all(ids == ids[0])
    assert {truth_id[rows[0]] for rows in objects} == {0, 1}
    assert sum(len(rows) for rows in objects) == (truth_id >= 0).sum()


def test_five_balls_in_clutter_are_five_pure_objects():
    for seed in (1, 2, 3):
        t, truth = five_balls(seed)
        t_s, p, truth_id = detections(t, truth, seed)
        objects = kept(chains(link(t_s, p, G), p, G), None, AssociationSettings().min_detections)
        assert len(objects) == 5, seed  # auto: the number found
        for rows in objects:
            assert _purity(rows, truth_id) == 1.0
            ball = truth_id[rows[0]]
            assert len(rows) == (truth_id == ball).sum()  # all of its detections


def test_a_tracklet_ends_after_coasting_and_is_joined_across_the_gap():
    t, truth = flights([[0.0, 0.0, 1.0]], [[0.3, 0.0, 3.0]], 1.0)
    t_s, p, truth_id = detections(t, truth, seed=5, drop=0.0, clutter_per_frame=0.0)
    hidden = (t_s > 0.3) & (t_s < 0.55)  # 0.25 s unseen near the apex
    t_s, p = t_s[~hidden], p[~hidden]
    tracklets = link(t_s, p, G)
    assert len(tracklets) == 2
    objects = chains(tracklets, p, G)
    assert len(objects) == 1 and len(objects[0]) == len(t_s)


def test_kept_takes_the_largest_in_time_order():
    objects = [[0, 1], [2, 3, 4], [5], [6, 7, 8, 9]]
    assert kept(objects, 2, 10) == [[2, 3, 4], [6, 7, 8, 9]]
    assert kept(objects, None, 3) == [[2, 3, 4], [6, 7, 8, 9]]


def test_clutter_alone_makes_no_tracklet():
    rng = np.random.default_rng(0)
    t_s = np.repeat(np.arange(120) / 60.0, 2)
    p = rng.uniform(0.0, 1.0, (len(t_s), 3))
    assert link(t_s, p, G) == []


def test_an_end_that_ran_past_the_next_start_is_trimmed_and_joined():
    t, truth = flights([[0.0, 0.0, 1.0]], [[0.3, 0.0, 3.0]], 1.0)
    t_s, p, _ = detections(t, truth, seed=7, drop=0.0, clutter_per_frame=0.0)
    first = Tracklet(list(range(0, 31)), list(t_s[:31]))  # one point past the start below
    clutter = len(p)
    p = np.vstack([p, [[5.0, 5.0, 5.0]]])
    first.rows[-1] = clutter  # its last point a clutter point taken while coasting
    second = Tracklet(list(range(30, 60)), list(t_s[30:60]))
    objects = chains([first, second], p, G)
    assert objects == [list(range(0, 60))]
    # six points past the start (more than the two either side may drop): not one ball
    longer = Tracklet(list(range(0, 36)), list(t_s[:36]))
    assert len(chains([longer, second], p, G, AssociationSettings(max_overlap_points=2))) == 2

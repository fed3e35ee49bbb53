import numpy as np
import pytest

from fgphys.errors import InputError
from fgphys.estimate.objects import smooth_objects
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene, decode_scene, parse_objects
from tests.fgphys.associate.cases import detections, five_balls

SIGMA_M = 0.005


def _scene() -> Scene:
    return decode_scene(b"[world]\ngravity = [0.0, 0.0, -9.81]\n\n[ball]\nradius = 0.03\n")


def test_five_balls_in_clutter_each_within_its_bound():
    t, truth = five_balls(4)
    t_s, p, truth_id = detections(t, truth, seed=4, sigma_m=SIGMA_M)
    obs = Observations(t_s, p, np.ones(len(t_s)))
    result = smooth_objects(obs, _scene(), "bounce-global", 5)
    assert [o.id for o in result.objects] == [0, 1, 2, 3, 4]
    for obj in result.objects:
        ball = truth_id[obj.rows[0]]
        assert np.all(truth_id[obj.rows] == ball)
        k = np.searchsorted(t, obj.estimate.t_s)
        error = obj.estimate.p_world - truth[k, ball]
        rms = np.sqrt(np.mean(np.sum(error ** 2, axis=1)))
        # With gravity known a free flight is a straight line per axis once gravity's drift
        # is taken out: two coefficients per axis fitted to n detections at sigma, whose
        # Cramer-Rao bound on the mean squared error over the flight's times is sigma^2 2/n
        # per axis, 6 sigma^2 / n in all. The error's square is then about chi^2 with 6
        # degrees of freedom over its mean: twice the bound's root (4x the mean square) is
        # passed by chance once in 2,000; the raw detections (sqrt(3) sigma) are 5x it.
        n = len(obj.rows)
        assert rms < 2.0 * SIGMA_M * np.sqrt(6.0 / n), (ball, rms)
        assert np.sum(obj.estimate.inlier == 1.0) >= n - 2
    assert set(truth_id[result.clutter_rows]) <= {-1}


def test_auto_finds_the_number():
    t, truth = five_balls(6)
    t_s, p, _ = detections(t, truth, seed=6)
    result = smooth_objects(Observations(t_s, p, np.ones(len(t_s))), _scene(), "cv", None)
    assert len(result.objects) == 5


@pytest.mark.parametrize("value", [0, -1, "x", "2.5", True, 1.5])
def test_objects_must_be_a_positive_whole_number_or_auto(value):
    with pytest.raises(InputError):
        parse_objects(value)


def test_objects_parsed():
    assert parse_objects("auto") is None and parse_objects("3") == 3 and parse_objects(2) == 2


def test_two_balls_in_2d_and_their_csv(tmp_path):
    from fgphys.io.estimate_csv import write_objects_estimate

    t = np.arange(60) / 60.0
    g = np.array([0.0, -9.81])
    truth = np.stack([np.array(p0) + np.outer(t, v0) + 0.5 * np.outer(t ** 2, g)
                      for p0, v0 in (([0.0, 1.0], [1.0, 3.0]), ([1.5, 1.0], [-1.0, 3.2]))], axis=1)
    rng = np.random.default_rng(2)
    t_s = np.repeat(t, 2)
    p = truth.reshape(-1, 2) + rng.normal(0.0, SIGMA_M, (len(t_s), 2))
    scene = decode_scene(b"[world]\ngravity = [0.0, -9.81]\n")
    result = smooth_objects(Observations(t_s, p, np.ones(len(t_s))), scene, "cv", 2)
    assert len(result.objects) == 2
    write_objects_estimate(tmp_path / "est.csv", result)
    lines = (tmp_path / "est.csv").read_text().splitlines()
    assert lines[0] == "t,id,x,y,sd_x,sd_y,vx,vy,inlier"
    assert len(lines) == 1 + 2 * 60
    # by time, then id: the two objects alternate
    assert [line.split(",")[1] for line in lines[1:5]] == ["0", "1", "0", "1"]


def test_a_ball_that_enters_late_and_one_that_leaves_early():
    t, truth = five_balls(9)
    t_s, p, truth_id = detections(t, truth, seed=9, clutter_per_frame=0.5)
    late = (truth_id == 1) & (t_s < 0.4)  # ball 1 enters at 0.4 s
    early = (truth_id == 3) & (t_s > 0.6)  # ball 3 leaves at 0.6 s
    keep = ~(late | early)
    t_s, p, truth_id = t_s[keep], p[keep], truth_id[keep]
    result = smooth_objects(Observations(t_s, p, np.ones(len(t_s))), _scene(), "cv", None)
    assert len(result.objects) == 5
    lives = {int(truth_id[o.rows[0]]): (o.estimate.t_s[0], o.estimate.t_s[-1])
             for o in result.objects}
    step = 1.0 / 60.0
    assert lives[1][0] >= 0.4 - 1e-9 and lives[1][0] < 0.4 + 3 * step  # born when it enters
    assert lives[3][1] <= 0.6 + 1e-9 and lives[3][1] > 0.6 - 3 * step  # dies when it leaves
    assert lives[0] == (0.0, t[-1]) or lives[0][1] > t[-1] - 3 * step

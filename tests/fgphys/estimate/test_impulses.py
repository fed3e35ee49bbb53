"""Unmodelled impulses (fgphys.estimate.impulses): a hit the scene does not know is found in the
step it falls in, and the trajectory on each side is as good as the same model's on that
side alone; ordinary throws show no break; the detection can be turned off."""

from dataclasses import replace

import numpy as np
import pytest

from fgphys.io.observations import Observations
from fgphys.io.settings import EstimatorSettings
from fgphys.estimate.smoother import smooth
from fgphys.study.synthetic import observe, paper_3d_scene, paper_3d_start, simulate_with_hits

SIGMA, T_HIT = 0.03, 1.52
TIMES = np.arange(60) * 0.05  # the hit falls between 1.50 and 1.55


def _hit_case(seed):
    """3 s at 20 Hz in the paper's 3D setting, 10% outliers, and at T_HIT a racket-like hit
    the scene does not know: the horizontal velocity reversed, 4 m/s upwards."""
    rng = np.random.default_rng(seed)
    scene = paper_3d_scene(restitution=0.9)
    p0, v0 = paper_3d_start(rng)
    dv = (-2.0 * v0[0], rng.uniform(-1.0, 1.0), 4.0)
    truth = simulate_with_hits(scene, p0, v0, TIMES, ((T_HIT, dv),))
    obs, outlier = observe(truth, rng, SIGMA, 0.1)
    return scene, truth, obs, outlier


def _side_rms(p_world, truth, side):
    return float(np.sqrt(np.mean(np.sum((p_world[side] - truth.p_world[side]) ** 2, axis=1))))


def _alone_rms(scene, obs, truth, side, model):
    """RMS of the same model on one side of the hit alone: what the estimator does where
    there is no hit to find."""
    keep = np.isin(obs.t_s, TIMES[side])
    one_side = Observations(obs.t_s[keep], obs.p_world[keep], obs.score[keep])
    p_world = smooth(one_side, scene, model).p_world
    return float(np.sqrt(np.mean(np.sum((p_world - truth.p_world[side]) ** 2, axis=1))))


def test_simulated_hit_changes_the_velocity_at_its_time():
    scene, truth, _, _ = _hit_case(0)
    k = int(np.searchsorted(TIMES, T_HIT))
    jump = truth.v_world[k] - truth.v_world[k - 1]
    assert jump[2] > 3.0  # 4 m/s up, less gravity over the step


# The local model's white-noise acceleration has one intensity for the whole sequence:
# after this hit the ball hops in small bounces its model follows less well, the intensity
# grows, and the smooth flight before the hit is smoothed less (3.4 cm against 1.5 alone).
LOCAL_SHORTFALL = pytest.mark.xfail(strict=True, reason="one dynamics noise level for both sides")


@pytest.mark.slow  # seven seeds, both models
@pytest.mark.parametrize("model, seed", [
    ("bounce-local", 11), pytest.param("bounce-local", 12, marks=LOCAL_SHORTFALL),
    ("bounce-local", 13), ("bounce-global", 11), ("bounce-global", 12), ("bounce-global", 13)])
def test_a_hit_is_found_and_each_side_stays_right(model, seed):
    scene, truth, obs, outlier = _hit_case(seed)
    result = smooth(obs, scene, model)
    # in the step of the hit, or as near as the data can tell: between the last sound
    # observation before it and the first after it
    sound = TIMES[~outlier & np.isfinite(obs.p_world[:, 0])]
    last_before, first_after = sound[sound < T_HIT].max(), sound[sound > T_HIT].min()
    ((before_s, after_s),) = result.breaks
    assert last_before <= before_s and after_s <= first_after, (result.breaks, last_before, first_after)
    before, after = TIMES < T_HIT, TIMES > T_HIT
    for side in (before, after):
        # as good as the side alone (1.5x, or within half a sigma where both are tiny)
        alone = _alone_rms(scene, obs, truth, side, model)
        assert _side_rms(result.p_world, truth, side) < max(1.5 * alone, 0.5 * SIGMA)
    # and the hit's observations are used, not thrown away as outliers
    assert np.nansum(result.inlier) >= (~outlier).sum() - 2


def test_without_detection_the_hit_drags_the_estimate():
    scene, truth, obs, _ = _hit_case(11)
    off = replace(scene, estimator=EstimatorSettings(detect_impulses=False))
    result = smooth(obs, off, "bounce-global")
    assert result.breaks == ()
    assert _side_rms(result.p_world, truth, TIMES > T_HIT) > 10 * SIGMA


@pytest.mark.parametrize("case", ["bounces", "outliers-25", "heavy-tails", "gap-over-bounce",
                                  "inelastic", "jittered"])
def test_no_break_on_throws_the_model_explains(case):
    from fgphys.study.cases import synthetic_case

    for seed in (600, 601):
        c = synthetic_case(case, np.random.default_rng(seed))
        for model in ("bounce-local", "bounce-global"):
            assert smooth(c.obs, c.scene, model).breaks == (), (case, seed, model)

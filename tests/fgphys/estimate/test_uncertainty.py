"""The estimate's standard deviations (`SmootherResult.sd_world`, EST.csv's `sd_x,sd_y,sd_z`)
against the errors they stand for, over independent noise draws, at an observed time and at
extrapolated ones: a global model's are calibrated (the error over the standard deviation
has unit variance); a local model's are conservative where the physics is exact, because
its process noise, estimated from the data, stays above the truth's zero (docs/formats.md
says so)."""

from dataclasses import replace

import numpy as np
import pytest

from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene
from fgphys.study.synthetic import simulate

SEEDS = 60
SIGMA_M = 0.01
SCENES = {
    "ballistic": Scene(gravity=(0.0, 0.0, -9.81)),
    "bounce-local": Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.1,
                          restitution=0.7),
    "bounce-global": Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.1,
                           restitution=0.7),
}


@pytest.mark.parametrize("model", sorted(SCENES))
def test_errors_over_standard_deviations_have_unit_variance(model):
    scene = SCENES[model]
    t_s = np.arange(40) / 30.0
    truth = simulate(scene, [0.0, 0.0, 1.5], [1.0, 0.5, 1.0], t_s)
    seen = np.ones(40, dtype=bool)
    seen[:4] = seen[-4:] = False  # extrapolated before the first and after the last
    # an observed time mid-flight, an extrapolated one at each end
    probes = [0, 20, 39]
    z = []
    for seed in range(SEEDS):
        rng = np.random.default_rng(9000 + seed)
        p_obs = np.where(seen[:, None], truth.p_world + rng.normal(0.0, SIGMA_M, (40, 3)),
                         np.nan)
        result = smooth(Observations(t_s, p_obs, np.ones(40)), scene, model, covariances=True)
        sd = result.sd_world
        assert np.all(sd > 0.0)
        assert np.all(sd[0] > sd[20]) and np.all(sd[39] > sd[20])
        z.append((result.p_world[probes] - truth.p_world[probes]) / sd[probes])
    z = np.asarray(z)  # (seeds, probes, axes)
    # z^2 has mean 1 and variance 2 per draw if the sds are right: over SEEDS x 3 axes
    # independent draws per probe the mean is within 4 of its standard errors of 1
    bound = 4.0 * np.sqrt(2.0 / (SEEDS * 3))
    mean_square = np.mean(z ** 2, axis=(0, 2))
    if model.endswith("global"):
        assert np.all(np.abs(mean_square - 1.0) < bound), mean_square
    else:  # never overconfident; not more than twice too wide
        assert np.all((mean_square > 0.25) & (mean_square < 1.0 + bound)), mean_square


def test_a_spin_nothing_observes_leaves_the_flight_as_without_it():
    """The spinning ball (a local model with `ball.friction`: the spin is in the state) on a
    free flight that never comes down, without lift: nothing observes the spin. Its wide
    prior keeps GTSAM's marginals, and with them the process noise's estimate and the
    standard deviations; the spin's rows are no part of that estimate, so the flight is the
    frictionless ball's, whose state has no spin (a real caught throw had kept the loose
    starting noise: 14.1 mm against 6.5)."""
    plain = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, radius=0.05, restitution=0.7)
    spinning = replace(plain, friction=0.5)
    t_s = np.arange(30) / 30.0
    truth = simulate(plain, [0.0, 0.0, 1.5], [1.0, 0.5, 4.0], t_s)
    assert truth.p_world[:, 2].min() > 0.5  # never near the floor
    rng = np.random.default_rng(9100)
    obs = Observations(t_s, truth.p_world + rng.normal(0.0, SIGMA_M, (30, 3)), np.ones(30))
    without = smooth(obs, plain, "bounce-local", covariances=True)
    with_spin = smooth(obs, spinning, "bounce-local", covariances=True)
    assert with_spin.w_world is not None and without.w_world is None
    assert np.all(np.isfinite(with_spin.sd_world)) and np.all(with_spin.sd_world > 0.0)
    assert with_spin.process_noise == pytest.approx(without.process_noise, rel=1e-3)
    # within a hundredth of the noise: the same estimate
    assert np.max(np.abs(with_spin.p_world - without.p_world)) < SIGMA_M / 100
    assert np.max(np.abs(with_spin.sd_world - without.sd_world)) < SIGMA_M / 100

"""The estimate's standard deviations (`SmootherResult.sd_world`, EST.csv's `sd_x,sd_y,sd_z`)
against the errors they stand for, over independent noise draws, at an observed time and at
extrapolated ones: a global model's are calibrated (the error over the standard deviation
has unit variance); a local model's are conservative where the physics is exact, because
its process noise, estimated from the data, stays above the truth's zero (docs/formats.md
says so)."""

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

"""fgphys.estimate.positions: when a local model's result looks like one fighting a wrong
scene, so that its global twin is asked what the scene has wrong."""

import numpy as np
import pytest

from fgphys.estimate.models import make_model
from fgphys.estimate.positions import RESCUE_ABOVE_SIGMA_RATIO, fights_its_scene, with_found
from fgphys.estimate.result import SmootherResult
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene

SIGMA_M = 0.001
Q_FLOOR = 1e-7


def _case(obs_sigma: float, q: float | None, left_out: int = 0, q_contact=None):
    """A thrown ball seen at 60 Hz with SIGMA_M of noise, and a result that used every
    observation but `left_out` of them, ending at `obs_sigma` and intensity `q`."""
    rng = np.random.default_rng(3)
    t_s = np.arange(60) / 60.0
    truth = np.stack([2.0 * t_s, 0.0 * t_s, 1.0 + 4.0 * t_s - 4.905 * t_s ** 2], axis=1)
    obs = Observations(t_s=t_s, p_world=truth + rng.normal(0.0, SIGMA_M, truth.shape),
                       score=np.ones(len(t_s)))
    inlier = np.ones(len(t_s))
    inlier[rng.choice(len(t_s), left_out, replace=False)] = 0.0
    result = SmootherResult(model="bounce-local", t_s=t_s, p_world=truth,
                            v_world=np.zeros_like(truth), inlier=inlier,
                            chosen_row=np.arange(len(t_s)), obs_sigma=obs_sigma,
                            process_noise=q, process_noise_contact=q_contact,
                            process_noise_floor=None if q is None else Q_FLOOR)
    return obs, Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0), result


@pytest.mark.parametrize("obs_sigma, q, left_out, fights", [
    (SIGMA_M, Q_FLOOR, 0, False),  # rigid and at the data's own sigma: the scene holds
    (2.0 * RESCUE_ABOVE_SIGMA_RATIO * SIGMA_M, Q_FLOOR, 0, True),  # rigid, misfit to the obs
    (2.0 * RESCUE_ABOVE_SIGMA_RATIO * SIGMA_M, 1e3 * Q_FLOOR, 0, False),  # loose: not the scene
    (2.0 * RESCUE_ABOVE_SIGMA_RATIO * SIGMA_M, None, 0, False),  # no intensity to go rigid
    (SIGMA_M, 1e3 * Q_FLOOR, 6, False),  # a tenth left out: outliers
    (SIGMA_M, 1e3 * Q_FLOOR, 15, True),  # a quarter left out
])
def test_a_result_fights_its_scene_when_it_leaves_much_out_or_goes_rigid_at_a_large_sigma(
        obs_sigma, q, left_out, fights):
    obs, scene, result = _case(obs_sigma, q, left_out)
    assert fights_its_scene(obs, scene, result) is fights


@pytest.mark.parametrize("q_contact, fights", [(Q_FLOOR, True), (1e3 * Q_FLOOR, False)])
def test_rigid_means_the_floors_steps_too(q_contact, fights):
    """With the steps on the floor apart (`contact_noise`), a flight at its floor beside
    loose contact steps still has dynamics to move: not rigid."""
    obs, scene, result = _case(2.0 * RESCUE_ABOVE_SIGMA_RATIO * SIGMA_M, Q_FLOOR, 0, q_contact)
    assert fights_its_scene(obs, scene, result) is fights


def test_a_twins_finds_go_into_the_scene_with_their_own_shapes():
    """A 2D floor tilt is one angle, but the scene's floor_tilt is a tuple: a rescue that
    set the bare float crashed building the corrected model (TypeError)."""
    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, radius=0.1, restitution=0.9)
    corrected = with_found(scene, {"floor_tilt": (0.02,), "restitution": (0.7,)})
    assert corrected.floor_tilt == (0.02,) and corrected.restitution == 0.7
    assert make_model("bounce-local", corrected).dynamics is not None

import numpy as np

from fgphys.estimate.models import make_model
from fgphys.estimate.stream_factors import StreamFactors
from fgphys.io.settings import EstimatorSettings
from fgphys.study.synthetic import paper_3d_scene


def test_only_contact_steps_that_bounce_faster_than_the_noise_are_noted():
    """A step whose start moves along the floor's normal by the noise or more is noted for
    check_contacts; a ball settling on the floor, slower, is not (it flips between resting
    and hopping at every step: 74 failed checks in 40 s when every contact was checked)."""
    ball = make_model("bounce-local", paper_3d_scene(restitution=0.9)).dynamics
    factors = StreamFactors(ball, EstimatorSettings())
    factors.sigma, factors.q = 0.02, 0.01
    dt = 1.0 / 30.0
    factors.model_step(0, 1, dt, np.array([0.0, 0.0, 0.6, 0.3, 0.0, -8.0]))
    factors.model_step(1, 2, dt, np.array([0.0, 0.0, 0.5, 0.3, 0.0, -0.5]))  # 1.7 cm a step
    factors.model_step(2, 3, dt, np.array([0.0, 0.0, 0.5, 3.0, 0.0, 0.0]))  # rolling
    assert list(factors.bounces) == [1]


def test_free_flight_is_a_linear_step_and_a_contact_the_models():
    ball = make_model("bounce-local", paper_3d_scene(restitution=0.9)).dynamics
    factors = StreamFactors(ball, EstimatorSettings())
    factors.sigma, factors.q = 0.02, 0.01
    dt = 1.0 / 30.0
    high = np.array([0.0, 0.0, 3.0, 0.3, 0.0, 1.0])
    landing = np.array([0.0, 0.0, 0.6, 0.3, 0.0, -8.0])
    assert factors.affine(high, dt) is not None and factors.affine(landing, dt) is None
    free = factors.step(0, 1, dt, factors.affine(high, dt), high)
    contact = factors.step(1, 2, dt, factors.affine(landing, dt), landing)
    assert list(factors.linear_steps) == [1] and list(factors.bounces) == [2]
    assert type(free).__name__ != "CustomFactor" and type(contact).__name__ == "CustomFactor"
    running = factors.begin()
    assert factors.linear_steps == {} and factors.bounces == {}
    factors.resume(running)
    assert list(factors.linear_steps) == [1]

import gtsam
import numpy as np
import pytest

from factors.dynamics_factor import dynamics_factor, white_acceleration_noise
from fgphys.estimate import graph as graphs
from fgphys.estimate.models import make_model
from fgphys.estimate.stream_window import (check_contacts, contact_chi2, contact_slots,
                                           frozen_contacts, new_smoother)
from fgphys.study.synthetic import paper_3d_scene

DT = 1.0 / 30.0


def _bounce_window(state_after):
    """A two-state window over a step that bounces (a ball 0.76 m up, falling at 7.77 m/s
    onto a contact height of 0.5 m: it meets the floor 0.5 ms before the step's end), the
    later state at `state_after`, pinned by tight priors on both states."""
    scene = paper_3d_scene(restitution=1.0)
    ball = make_model("bounce-local", scene).dynamics
    before = np.array([0.0, 0.0, 0.7605, 0.3, 0.1, -7.767])
    k0, k1 = graphs.state_key(0), graphs.state_key(1)
    factors = gtsam.NonlinearFactorGraph()
    factors.add(dynamics_factor(ball, k0, k1, DT, white_acceleration_noise(ball, DT, 0.01)))
    tight = gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)
    factors.add(gtsam.PriorFactorVector(k0, before, tight))
    factors.add(gtsam.PriorFactorVector(k1, state_after, tight))
    values = gtsam.Values()
    values.insert(k0, before)
    values.insert(k1, np.asarray(state_after, dtype=float))
    smoother = new_smoother("isam2", 1.0, 0.02)
    smoother.update(factors, values, {k0: 0.0, k1: DT})
    return ball, before, smoother, factors, values


def test_an_update_that_puts_a_contact_step_on_its_other_branch_fails_the_check():
    """The model bounces the ball just before the later time; an update that leaves the
    later state still falling (the other side of the bounce, where one Gauss-Newton step
    was seen to land) raises the step's residual far past the gate, and the check says so.
    A misfit the window already had is no failure, nor is a small rise."""
    ball, before, *_ = _bounce_window(np.zeros(6))
    after = ball.step(before, DT)
    assert after[5] > 0.0  # the model's step bounced
    _, _, smoother, factors, fits = _bounce_window(after)
    assert contact_slots(factors) == [0]
    falling = gtsam.Values(fits)
    falling.update(graphs.state_key(1), after * np.array([1, 1, 1, 1, 1, -1]))
    chi2 = contact_chi2(6)
    check_contacts([factors.at(0)], fits, fits, chi2)
    check_contacts([factors.at(0)], falling, falling, chi2)  # no rise
    nudged = gtsam.Values(fits)
    nudged.update(graphs.state_key(1), after + 1e-4)
    check_contacts([factors.at(0)], nudged, fits, chi2)
    with pytest.raises(RuntimeError, match="contact step"):
        check_contacts([factors.at(0)], falling, fits, chi2)
    assert contact_slots(smoother.getFactors()) == [0]


def test_frozen_contacts_are_the_steps_linearised():
    ball, before, _, factors, values = _bounce_window(np.zeros(6))
    after = ball.step(before, DT) + 0.01  # off the model's step a little: a nonzero error
    values.update(graphs.state_key(1), after)
    frozen = frozen_contacts(factors, values)
    assert isinstance(frozen.at(0), gtsam.LinearContainerFactor)
    assert frozen.size() == factors.size()
    assert [type(frozen.at(k)) for k in (1, 2)] == [type(factors.at(k)) for k in (1, 2)]
    # the same error where it was linearised, and the model's Jacobians there
    assert frozen.at(0).error(values) == pytest.approx(factors.at(0).error(values), rel=1e-9)
    nonlinear = factors.at(0).linearize(values)
    linear = frozen.at(0).linearize(values)
    for k in range(2):
        np.testing.assert_allclose(linear.jacobian()[0][:, 6 * k:6 * k + 6],
                                   nonlinear.jacobian()[0][:, 6 * k:6 * k + 6], atol=1e-9)

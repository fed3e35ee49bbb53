"""Every model is a DynamicsModel; the optional abilities are what each model has, and
nothing it lacks: the layers above choose their path by them."""

import pytest

from factors.capabilities import (AffineSteps, ClosedFormRollout, Dragged, DynamicsModel,
                                  ExtraState, FloorContact, ForwardSimulator, Gravitating)
from factors.bullet import BulletDynamics
from factors.bounce import Bounce
from factors.dynamics import ConstantDisplacement, LinearFlight
from factors.spin import SpinningBall
from tests.models_under_test import MODEL_CASES, MODEL_IDS

ABILITIES = {
    ConstantDisplacement: {AffineSteps},
    LinearFlight: {AffineSteps, Gravitating},
    Bounce: {AffineSteps, ClosedFormRollout, Gravitating, FloorContact, Dragged},
    BulletDynamics: {Gravitating, ForwardSimulator, Dragged},
    SpinningBall: {Gravitating, ForwardSimulator, Dragged, ExtraState},
}


@pytest.mark.parametrize("case", MODEL_CASES, ids=MODEL_IDS)
def test_each_model_has_exactly_its_abilities(case):
    _, model, _, _ = case
    assert isinstance(model, DynamicsModel)
    have = {p for p in (AffineSteps, ClosedFormRollout, Gravitating, FloorContact,
                        ForwardSimulator, Dragged, ExtraState) if isinstance(model, p)}
    assert have == ABILITIES[type(model)]

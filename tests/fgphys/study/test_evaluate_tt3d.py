"""scripts/evaluate_tt3d.py's calibrated and oracle runs: which constants each flight gets."""

from pathlib import Path

import numpy as np

from fgphys.io.scene import Scene
from fgphys.io.settings import EstimatorSettings
from tests.fgphys.helpers import load_script

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "evaluate_tt3d.py"


def _jobs(names):
    settings = EstimatorSettings(estimate=("restitution", "magnus"))
    scene = Scene(gravity=(0.0, 0.0, -9.81), floor_height=0.0, estimator=settings, radius=0.02,
                  mass=0.0027, drag=0.14, magnus=0.0018, restitution=0.85, friction=0.3)
    return [(name, None, scene, "bounce-global", np.zeros(1), np.zeros((1, 3))) for name in names]


def test_a_flight_runs_with_the_other_folds_constants(monkeypatch):
    module = load_script(SCRIPT, monkeypatch)
    folds = {0: {"drag": 0.15, "restitution": 0.95}, 1: {"drag": 0.16, "restitution": 0.96}}
    out = {name: scene for name, _, scene, *_ in module.calibrated_jobs(
        _jobs(["001", "002", "003:side"]), folds)}
    assert (out["001"].drag, out["001"].restitution) == (0.16, 0.96)  # odd: calibrated on even
    assert (out["002"].drag, out["002"].restitution) == (0.15, 0.95)
    assert out["003:side"].drag == 0.16
    assert out["001"].estimator.estimate == ("restitution", "magnus")  # still estimated


def test_the_oracle_holds_each_flights_own_parameters(monkeypatch):
    module = load_script(SCRIPT, monkeypatch)
    own = {"001": {"drag": 0.17, "restitution": 0.99, "friction": 0.2, "magnus": 0.002},
           "002": {"drag": 0.12, "restitution": 0.90}}
    out = {name: scene for name, _, scene, *_ in module.own_parameter_jobs(_jobs(["001", "002"]), own)}
    first, second = out["001"], out["002"]
    assert (first.drag, first.restitution, first.friction, first.magnus) == (0.17, 0.99, 0.2, 0.002)
    assert first.estimator.estimate == ()  # held, not estimated from the pixels
    assert (second.drag, second.restitution, second.magnus) == (0.12, 0.90, 0.0018)
    assert second.estimator.estimate == ("magnus",)  # its fit gave no Magnus: still estimated

"""Accuracy against truth on seeded cases the evaluation script does not use (seeds
2000+): the global models against the Cramer-Rao bound where their model is exact, and the
bounce and bullet models against a constant-velocity RTS smoother tuned to its best by an oracle (process
noise and gate chosen by the error against the truth). Known shortfalls are strict xfails:
they document what does not hold yet and fail loudly the day it does."""

import numpy as np
import pytest

from fgphys.study.baselines import first_candidate, tuned_cv_rts
from fgphys.study.cases import BASKETBALL_HOLDOUTS, SIGMA_M, SYNTHETIC_CASES, basketball, synthetic_case
from fgphys.study.metrics import global_crb_mse, rms
from fgphys.estimate.models import MODELS as REGISTRY, make_model
from fgphys.estimate.smoother import smooth
from fgphys.io.scene import CameraSettings
from tests.fgphys.helpers import real_recording


pytestmark = pytest.mark.slow
SEEDS = range(2000, 2006)
MODELS = ("bounce-local", "bounce-global", "bullet-local", "bullet-global")


# the simulator's studies on half the seeds: its drag is a Python force each millisecond,
# and the whole of them would be most of CI's time
SIMULATOR_SEEDS = SEEDS[:3]


def _errors(name, model):
    ours, reference = [], []
    for seed in SIMULATOR_SEEDS if REGISTRY[model].simulator else SEEDS:
        case = synthetic_case(name, np.random.default_rng(seed))
        ours.append(rms(smooth(case.obs, case.scene, model).p_world, case.truth.p_world))
        times, z = first_candidate(case.obs.t_s, case.obs.p_world)
        cv, _, _ = tuned_cv_rts(times, z, SIGMA_M, lambda p: rms(p, case.truth.p_world))
        reference.append(rms(cv, case.truth.p_world))
    return np.array(ours), np.array(reference)


# Unmodelled drag (0.05/m, about 13% of g at these speeds) would bias a trajectory that must
# obey the drag-free model exactly: the global models find it (the smoother's drag test)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("name", SYNTHETIC_CASES)
def test_beats_tuned_constant_velocity_rts(model, name):
    ours, reference = _errors(name, model)
    assert np.sqrt(np.mean(ours ** 2)) < np.sqrt(np.mean(reference ** 2))
    assert np.mean(ours < reference) >= 5 / 6, (ours, reference)


EXACT_CASES = [c for c in SYNTHETIC_CASES if synthetic_case(c, np.random.default_rng(0)).exact]


# bounce-global is held to 1.5x; the simulator (its impacts up to a substep late, a few mm
# off the analytic truth) to the 2x
@pytest.mark.parametrize("model, factor", [("bounce-global", 1.5), ("bullet-global", 2.0)])
@pytest.mark.parametrize("name", EXACT_CASES)
def test_global_within_a_factor_of_cramer_rao(model, factor, name):
    mse, bound = [], []
    for seed in SEEDS:
        case = synthetic_case(name, np.random.default_rng(seed))
        mse.append(rms(smooth(case.obs, case.scene, model).p_world, case.truth.p_world) ** 2)
        # the bound of the model the truth was made with
        dyn = make_model("bounce-global", case.scene).dynamics
        bound.append(global_crb_mse(dyn, case.anchor, case.truth.t_s,
                                    case.obs.observed & ~case.outlier, SIGMA_M))
    assert np.sqrt(np.mean(mse) / np.mean(bound)) < factor


def _real_errors(model):
    ours, reference = [], []
    for _, hold in BASKETBALL_HOLDOUTS:
        scene, t, p, obs, held = basketball(real_recording("basketball-throw-60fps.csv"), hold)
        ours.append(rms(smooth(obs, scene, model).p_world[held], p[held]))
        cv, _, _ = tuned_cv_rts(t, obs.p_world, 0.002, lambda q: rms(q[held], p[held]))
        reference.append(rms(cv[held], p[held]))
    return np.array(ours), np.array(reference)


def test_bounce_local_on_the_real_flight_is_within_a_pixel_of_the_oracle():
    # Measured: level with, or up to 2x, an RTS tuned on the very frames it is scored on,
    # and all held-out errors under a pixel (5.1 mm at the source's scale).
    ours, reference = _real_errors("bounce-local")
    assert np.all(ours < 0.0051), ours
    assert np.all(ours - reference < 0.0051), (ours, reference)


@pytest.mark.xfail(strict=True, reason="the real flight's drag and scale error are unmodelled: "
                   "the local model only ties the oracle-tuned RTS")
def test_bounce_local_beats_tuned_rts_on_the_real_flight():
    ours, reference = _real_errors("bounce-local")
    assert np.all(ours < reference), (ours, reference)


@pytest.mark.xfail(strict=True, reason="the drag is found, but not the source's scale error "
                   "(g = 9.26 at it), and even with both estimated the track's correlated 4 mm "
                   "residuals leave 5-8 mm against the oracle RTS's 0.6-3.4 mm")
def test_bounce_global_beats_tuned_rts_on_the_real_flight():
    ours, reference = _real_errors("bounce-global")
    assert np.all(ours < reference), (ours, reference)


def test_table_tennis_like_flights_beat_tuned_rts():
    """Issue 10's criterion on the synthetic stand-in for measured table-tennis flights
    (fgphys.cases.table_tennis_flight, held-out seeds): drag, spin and restitution
    estimated from guesses, bounce-global beats the oracle-tuned RTS on 8 of 10 flights or
    more, with a median error ratio under 0.8."""
    from fgphys.study.cases import table_tennis_flight, table_tennis_scene
    from fgphys.io.settings import EstimatorSettings

    scene = table_tennis_scene(estimator=EstimatorSettings(
        estimate=("drag", "spin", "restitution", "tangential_restitution")))
    ratios = []
    for seed in range(9100, 9110):
        truth, obs, _, _, _ = table_tennis_flight(np.random.default_rng(seed), "exact")
        times, z = first_candidate(obs.t_s, obs.p_world)
        cv, _, _ = tuned_cv_rts(times, z, 0.004, lambda p: rms(p, truth.p_world))
        ratios.append(rms(smooth(obs, scene, "bounce-global").p_world, truth.p_world)
                      / rms(cv, truth.p_world))
    ratios = np.array(ratios)
    assert np.sum(ratios < 1.0) >= 8 and np.median(ratios) < 0.8, ratios


def test_real_flight_drag_and_scale_agree_with_an_independent_fit():
    """With drag and the scale estimated (the source's scale as a camera of 1 unit per
    metre), bounce-global's values on the real throw match a plain least-squares fit of
    the same physics by scipy's solve_ivp to within 3 of the marginal sigmas (both put g at
    9.26 at the source's scale, not 9.81; drag 0.044 1/m)."""
    from dataclasses import replace

    from scipy.integrate import solve_ivp
    from scipy.optimize import least_squares

    from fgphys.study.cases import TRACKER_ERRORS

    scene, t, p, obs, _ = basketball(real_recording("basketball-throw-60fps.csv"), slice(0, 0))
    scene = replace(scene, camera=CameraSettings(px_per_m=1.0), estimator=replace(
        scene.estimator, estimate=("drag", "px_per_m")))
    found = {q.name: q for q in smooth(obs, scene, "bounce-global").parameters}
    good = np.ones(len(t), dtype=bool)
    good[list(TRACKER_ERRORS)] = False

    def residuals(x):  # observed units: gravity 9.81 x scale, drag / scale
        g, k = 9.81 * x[4], x[5] / x[4]
        flight = lambda _, y: np.r_[y[2:], -k * np.linalg.norm(y[2:]) * y[2:] + [0.0, -g]]
        y = solve_ivp(flight, (t[0], t[-1]), x[:4], t_eval=t, rtol=1e-10, atol=1e-12).y
        return (y[:2].T - p)[good].ravel()

    x0 = np.r_[p[1] - (p[2] - p[1]), (p[2] - p[1]) * 60.0, 1.0, 0.0]
    fit = least_squares(residuals, x0, x_scale=np.r_[1.0, 1.0, 1.0, 1.0, 0.01, 0.01]).x
    for name, value in (("px_per_m", fit[4]), ("drag", fit[5])):
        assert abs(found[name].value[0] - value) < 3.0 * found[name].sigma[0], (name, found[name], value)

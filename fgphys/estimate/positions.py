"""The batch smoother of positions: RANSAC seeds the trajectory and picks the observations,
then Levenberg-Marquardt refines the whole sequence on the factor graph, its passes
re-estimating the noise and re-gating the inliers until they settle
(fgphys.estimate.passes); a global model then tests for what the scene leaves out
(fgphys.estimate.selection). It returns an estimate at every distinct input time,
observed or not; `none` takes the best-scored observation at each time as it is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from factors.capabilities import Gravitating
from factors.jacobians import FactorError
from fgphys.errors import EstimationError, InputError
from fgphys.estimate import physical
from fgphys.estimate import graph as graphs
from fgphys.estimate.contact_steps import bounces_misfit, contact_band
from fgphys.estimate.measurement import measurement_of
from fgphys.estimate.models import ModelChoice, make_model
from fgphys.estimate.noise import start_sigma
from fgphys.estimate.passes import refine
from fgphys.estimate.problem import Problem
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.sanity import OutOfView, check_against_scene, check_in_view
from fgphys.estimate.states import gradient
from fgphys.estimate.selection import with_detected
from fgphys.io.observations import Observations, cheapest_per_time
from fgphys.io.scene import Scene
from fgphys.io.settings import DETECTABLE

# Beyond this many distinct times a batch solve takes too long to be useful (its passes
# re-solve the whole graph); the fixed-lag smoother handles any length in constant memory.
MAX_BATCH_TIMES = 10_000
NO_FLOOR = "no floor in the scene: free flight"
# A local model that leaves more than this share of the observed times out may be fighting
# a wrong scene (a restitution 20% off: it keeps one bounce's flights and rejects the rest),
# and so may one whose dynamics went rigid (q at its floor) with its observation sigma this
# many times the data's own (third differences of its inliers, fgphys.estimate.noise): the
# same wrong restitution, all 60 times kept at 156 times the detections' sigma, 35 px off.
# Real throws and flights end at 0.8-1.4 times; the real recording's rolls and rests at 17
# and 257 times with q loose (a soft ball rocking, which no parameter of the scene fixes:
# the twin's 40 s changed nothing there). The global twin's tests of what the scene leaves
# out are then asked, and what they find is used where it lets the local model keep more
# of the observations, or no longer fight.
RESCUE_BELOW_INLIER_SHARE = 0.8
RESCUE_ABOVE_SIGMA_RATIO = 3.0
RESCUE_MODEL = "bounce-global"  # the analytic global model of the same world
RESEEDS = 2  # pixels: RANSAC seeds tried after one whose estimate is out of view
ONE_INTENSITY = "contact_noise: one process noise for flight and floor, the split failed"


def smooth_positions(obs: Observations, scene: Scene, model_name: str, covariances: bool = False,
                     seed_model: str | None = None) -> SmootherResult:
    """The trajectory behind `obs` (positions; orientations ignored) with the named model
    of `scene`, seeded by `seed_model`'s RANSAC where one is named (see smoother.smooth).
    From pixels, an estimate behind a camera or under the floor is RANSAC's bad draw as
    often as a model that does not fit (a far camera's depth runs off along the rays from
    a wrong seed): RANSAC is run again from the next RESEEDS seeds, and the first estimate
    in view is kept, with a note; where none is, the first's error is raised."""
    try:
        return _smooth_positions(obs, scene, model_name, covariances, seed_model)
    except OutOfView as error:
        first = error
    settings = scene.estimator
    for seed in range(settings.seed + 1, settings.seed + 1 + RESEEDS):  # (only pixels raise it)
        again = replace(scene, estimator=replace(settings, seed=seed))
        try:
            result = _smooth_positions(obs, again, model_name, covariances, seed_model)
        except OutOfView:
            continue
        return replace(result, notes=result.notes + (
            f"RANSAC seed {settings.seed}: {first}; seed {seed} used",))
    raise first


def _smooth_positions(obs: Observations, scene: Scene, model_name: str, covariances: bool,
                      seed_model: str | None) -> SmootherResult:
    if obs.dim != scene.dim:
        raise InputError(f"observations are {obs.dim}D but the scene is {scene.dim}D")
    model = make_model(model_name, scene)
    seeder = model if seed_model in (None, model_name) else make_model(seed_model, scene)
    if seed_model is not None and seeder.parametrisation == "none":
        raise InputError("seed model 'none' has no RANSAC to seed with")
    n_times = len(np.unique(obs.t_s))
    if n_times > MAX_BATCH_TIMES and model.parametrisation != "none":
        raise InputError(f"{n_times} distinct times is beyond the {MAX_BATCH_TIMES} a batch "
                         "solve supports; use `fgphys stream` (constant memory) or split the file")
    measure = measurement_of(obs, scene)
    if model.parametrisation == "none":
        if obs.pixels:
            raise InputError("model 'none' takes each observation as it is, and a pixel is not a "
                             "position: give a model with physics to place the ball in 3D")
        return best_observation(obs, model.name)
    if obs.pixels and model.dynamics.state_dim == obs.dim:
        raise InputError(f"model '{model.name}' cannot place pixels in 3D (a ball that does not "
                         "move is the same pixel at any depth): give a model with velocity")
    if obs.pixels and not (isinstance(model.dynamics, Gravitating)
                           and np.any(np.asarray(model.dynamics.gravity) != 0.0)):
        raise InputError(f"model '{model.name}' cannot place pixels in 3D (a straight flight "
                         "twice as far and twice as fast is the same pixels; gravity fixes the "
                         "depth): give a model with gravity (ballistic, bounce, bullet)")
    check_against_scene(obs, scene, model)
    problem = Problem.of(obs, model, scene.estimator, measure)
    try:
        result = _estimated(problem, scene, seeder, covariances)
    except EstimationError as error:
        if not scene.estimator.contact_noise:
            rescued = _rescued(obs, scene, model, seeder, covariances, None)
            if rescued is None:
                raise
            return _finished(rescued, obs, scene, model, problem, measure)
        # the contact steps' own intensity can go loose enough to leave a state unconstrained
        # (a real throw: "Indeterminate linear system"): the one intensity instead, said so
        scene = replace(scene, estimator=replace(scene.estimator, contact_noise=False))
        problem = Problem.of(obs, model, scene.estimator, measure)
        result = _estimated(problem, scene, seeder, covariances)
        result = replace(result, notes=result.notes + (f"{ONE_INTENSITY} ({error})",))
    result = _rescued(obs, scene, model, seeder, covariances, result) or result
    return _finished(result, obs, scene, model, problem, measure)


def _finished(result: SmootherResult, obs: Observations, scene: Scene, model: ModelChoice,
              problem: Problem, measure) -> SmootherResult:
    """The notes on the scene, and for pixels the checks of the view and the reprojection."""
    if model.spec.floor and scene.floor_height is None:
        result = replace(result, notes=result.notes + (NO_FLOOR,))
    if obs.pixels:
        check_in_view(problem, result)
        result = replace(result, uv_px=reprojected(measure, scene, result.p_world))
    return result


def _rescued(obs: Observations, scene: Scene, model: ModelChoice, seeder: ModelChoice,
             covariances: bool, result: SmootherResult | None) -> SmootherResult | None:
    """Where a local model failed (`result` None), left out more than a fifth of the
    observed times, or misfit its bounces with a restitution it holds
    (_misfits_a_held_restitution), and the global twin finds a parameter the scene has wrong
    (`[estimator] detect`): the local model's result again with the parameter at the twin's
    estimate, if that keeps more of the observations (after a misfit bounce: if it fits
    better, _fits_better); else None."""
    if model.parametrisation != "local" or not model.spec.floor or scene.floor_height is None \
            or not scene.estimator.detect:
        return None
    observed = np.ones(0, dtype=bool) if result is None else np.isfinite(result.inlier)
    fought = result is not None and observed.any() and fights_its_scene(obs, scene, result)
    if result is not None and not fought \
            and not _misfits_a_held_restitution(obs, scene, model, result):
        return None
    # after a bounce that did not fight, the restitution's test alone: the others, where the
    # data has what neither model does (a roll's resistance), cost 13-26 s on 96 steps
    asked = scene if result is None or fought else replace(
        scene, estimator=replace(scene.estimator, detect=("restitution",)))
    try:
        twin = smooth_positions(obs, asked, RESCUE_MODEL)
    except (InputError, EstimationError):
        return None
    tested = set(asked.estimator.detect).union(*(DETECTABLE[name][0]
                                                 for name in asked.estimator.detect))
    found = {p.name: p.value for p in twin.parameters
             if p.name in tested and p.name not in scene.estimator.estimate}
    if not found:
        return None
    corrected = with_found(scene, found)
    local = make_model(model.name, corrected)
    seeds = local if seeder is model else make_model(seeder.name, corrected)
    try:
        again = _estimated(Problem.of(obs, local, scene.estimator, measurement_of(obs, corrected)),
                           corrected, seeds, covariances)
    except EstimationError:
        return None
    if result is not None and not (_keeps_more(obs, scene, corrected, again, result) if fought
                                   else _fits_better(obs, corrected, again, result)):
        return None
    said = ", ".join(f"{name} {', '.join(f'{v:.4g}' for v in value)}"
                     for name, value in found.items())
    what = ("failed" if result is None else _fight(obs, scene, result) if fought
            else "misfit its bounces with the scene's restitution")
    note = (f"{model.name} {what}; {RESCUE_MODEL} found the scene's {', '.join(found)} wrong "
            f"and {model.name} used its estimate ({said})")
    # what was said of the result (a failed split's one intensity) holds for its rescue too
    earlier = () if result is None else result.notes
    return replace(again, notes=earlier + again.notes + (note,))


def with_found(scene: Scene, found: dict) -> Scene:
    """The scene with the parameters a twin found ({name: values}): a vector of the
    scene's (floor_tilt, spin) stays a tuple, even of one angle in 2D."""
    return replace(scene, **{name: (tuple(value) if isinstance(getattr(scene, name), tuple)
                                    or len(value) != 1 else value[0])
                             for name, value in found.items()})


def _misfits_a_held_restitution(obs: Observations, scene: Scene, model: ModelChoice,
                                result: SmootherResult) -> bool:
    """Whether a local model's result from points (a pixel's sigma gives no band to the
    floor) bounced with the scene's restitution held and tested for (`[estimator]
    detect`), and its steps on the floor misfit (fgphys.estimate.contact_steps.
    bounces_misfit). Its process noise takes a restitution 20% high at each bounce without
    leaving a time out (rendered clips "a" and "b": 0.79 and 0.56 px from the truth where
    the detections were 0.69 and 0.53): only the twin's test sees it."""
    settings, dyn = scene.estimator, model.dynamics
    if obs.pixels or "restitution" in settings.estimate or "restitution" not in settings.detect \
            or dyn.state_dim != 2 * dyn.dim:
        return False
    states = np.hstack([result.p_world, result.v_world])
    noise = graphs.DynamicsNoise(dyn, result.obs_sigma, result.process_noise, settings.k1,
                                 settings.k2)
    return bounces_misfit(dyn, result.t_s, states, noise, contact_band(result.obs_sigma))


def _keeps_more(obs: Observations, scene: Scene, corrected: Scene, again: SmootherResult,
                result: SmootherResult) -> bool:
    """Whether the result with the twin's parameters keeps more of the observations than
    one that fought its scene, or no longer fights where that one had gone rigid."""
    if np.sum(again.inlier == 1.0) > np.sum(result.inlier == 1.0):
        return True
    return not fights_its_scene(obs, corrected, again) and _sigma_fights(obs, scene, result)


def _fits_better(obs: Observations, corrected: Scene, again: SmootherResult,
                 result: SmootherResult) -> bool:
    """Whether the result with the twin's parameters keeps to the corrected scene (does
    not fight it) and needs no more process noise than the result without, or far less
    observation noise (the one without had gone rigid at 60 times the data's sigma):
    where the twin's finds only stand in for what neither model has (a rolling
    resistance: a floor 4 cm low and tilted), the local model fits no better with them."""
    q_again, q_before = again.process_noise, result.process_noise
    return not fights_its_scene(obs, corrected, again) and (
        q_again is None or q_before is None or q_again <= q_before
        or result.obs_sigma > RESCUE_ABOVE_SIGMA_RATIO * again.obs_sigma)


def fights_its_scene(obs: Observations, scene: Scene, result: SmootherResult) -> bool:
    """Whether a local model's result looks like one fighting a wrong scene: more than a
    fifth of the observed times left out, or its sigma far above the data's own."""
    observed = np.isfinite(result.inlier)
    return bool(observed.any()) and bool(
        np.mean(result.inlier[observed] == 1.0) < RESCUE_BELOW_INLIER_SHARE
        or _sigma_fights(obs, scene, result))


def _fight(obs: Observations, scene: Scene, result: SmootherResult) -> str:
    """What a result that fights its scene did, in words."""
    observed = np.isfinite(result.inlier)
    left_out = int(np.sum(result.inlier[observed] != 1.0))
    said = [f"left {left_out} of {int(observed.sum())} observed times out"] if left_out else []
    if _sigma_fights(obs, scene, result):
        said.append(f"ended at {_sigma_ratio(obs, scene, result):.0f} times the data's own sigma")
    return ", ".join(said)


def _sigma_fights(obs: Observations, scene: Scene, result: SmootherResult) -> bool:
    """Whether the dynamics went rigid (every intensity at its floor: the scene's physics as
    it is) and the observations took the misfit, at a sigma far above their own."""
    floor = result.process_noise_floor
    intensities = [q for q in (result.process_noise, result.process_noise_contact)
                   if q is not None]
    rigid = floor is not None and bool(intensities) and all(
        q <= floor * (1.0 + 1e-9) for q in intensities)
    return rigid and _sigma_ratio(obs, scene, result) > RESCUE_ABOVE_SIGMA_RATIO


def _sigma_ratio(obs: Observations, scene: Scene, result: SmootherResult) -> float:
    """The result's observation sigma over its inliers' third-difference sigma; 0 where
    there are too few to difference."""
    used = result.chosen_row[result.inlier == 1.0]
    data_sigma, _ = start_sigma(obs, used, scene.estimator, np.inf)
    return result.obs_sigma / data_sigma if np.isfinite(data_sigma) else 0.0


def reprojected(measure, scene: Scene, p_world: np.ndarray) -> tuple:
    """The estimate seen by each of the scene's cameras: (name, (T, 2) pixels)."""
    return tuple((settings.name, camera.project(p_world))
                 for settings, camera in zip(scene.pinhole_cameras, measure.cameras))


def _estimated(problem: Problem, scene: Scene, seeder: ModelChoice, covariances: bool
               ) -> SmootherResult:
    """The passes, the tests of what the scene leaves out, and the parameters attached;
    what goes wrong inside the solver as an EstimationError."""
    model = problem.model
    seeding = problem if seeder is model else problem.with_model(seeder)
    try:
        with np.errstate(over="raise", invalid="ignore"):
            fit = refine(problem, seeding, covariances)
            if model.detectable:
                detected = with_detected(problem, scene, seeding, covariances, fit)
                scene, fit = detected.scene, detected.fit
        if fit.theta is None:
            return fit.result
        return _with_parameters(fit.result, scene, fit.theta, fit.theta_cov)
    except FactorError as exc:
        raise EstimationError(f"model '{model.name}': {exc}") from None
    except EstimationError:
        raise  # already says what went wrong (it is a RuntimeError too)
    except (OverflowError, FloatingPointError):
        raise EstimationError(f"model '{model.name}': the numbers overflowed (coordinates "
                              "or times too large for the scene?)") from None
    except RuntimeError as exc:  # from inside GTSAM: a factor or the linear solver
        first = (str(exc).strip().splitlines() or ["no message"])[0]
        raise EstimationError(f"model '{model.name}': the solver failed: {first}") from None


def _with_parameters(result: SmootherResult, scene: Scene, theta, theta_cov) -> SmootherResult:
    """The estimated parameters attached; in metres where the camera's scale was estimated
    (the solve ran in the units observed through the configured scale)."""
    scale = physical.metres_per_observed_unit(scene, theta)
    covariance = None if result.covariance is None else result.covariance * scale ** 2
    return replace(result, p_world=result.p_world * scale, v_world=result.v_world * scale,
                   obs_sigma=result.obs_sigma * scale, covariance=covariance,
                   parameters=physical.estimates(scene, theta, theta_cov))


def best_observation(obs: Observations, name: str) -> SmootherResult:
    """The `none` model: the best-scored candidate at each time, as it is; unobserved times
    interpolated linearly between their neighbours (held constant beyond the ends)."""
    times, row_time = obs.times()
    rows = np.flatnonzero(obs.observed)
    best = rows[cheapest_per_time(-obs.score[rows], row_time[rows])]
    chosen = np.full(len(times), -1)
    chosen[row_time[best]] = best
    have = chosen >= 0
    positions = np.column_stack([
        np.interp(times, times[have], obs.p_world[chosen[have], axis])
        for axis in range(obs.dim)])
    inlier = np.where(have, 1.0, np.nan)
    return SmootherResult(model=name, t_s=times, p_world=positions,
                          v_world=gradient(times, positions), inlier=inlier,
                          chosen_row=chosen, obs_sigma=float("nan"))

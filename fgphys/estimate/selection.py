"""Model selection for what the scene leaves out (`[estimator] detect`). A global trajectory
must obey its model exactly, so air drag the scene does not mention, or a floor it takes
for level, biases all of it (a local model absorbs them in its process noise). Each
detectable parameter is tested by a likelihood ratio: DETECT_ITERATIONS of
Levenberg-Marquardt with the parameter at its configured value and with it free (what
fgphys.io.settings.DETECTABLE frees with it free on both sides), both from where the solve
ended (its noise level, its inliers and RANSAC's), against the chi-square 0.999 quantile
of its degrees of freedom. A parameter that does not matter costs these few iterations;
one that does gets the full solve, begun from there (RANSAC is not run again). A simulator
is tested on its analytic twin (the same physics without boxes), then solved itself.
RANSAC's merge test of segments (fgphys.estimate.impulses) frees drag too, or drag's growing
misfit would pass for a break."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from factors.jacobians import FactorError
from fgphys.estimate.measurement import Pixels
from fgphys.estimate.models import ModelChoice, extended_scene
from fgphys.estimate.passes import Fit, refine
from fgphys.estimate.problem import Problem, Start
from fgphys.estimate.solve import solve
from fgphys.io.scene import Scene
from fgphys.io.settings import DETECTABLE

DETECT_ITERATIONS = 3
DETECT_CHI2 = {1: 10.83, 2: 13.82, 3: 16.27}  # chi-square 0.999 quantiles, by degrees of freedom


@dataclass(frozen=True)
class Detected:
    scene: Scene  # with what was found estimated as well
    fit: Fit


def _one_camera(problem: Problem) -> bool:
    """Pixels from one camera: drag is not tested there, for a ball slowed by drag and one
    farther off that is not draw nearly the same pixels (depth comes from the physics); the
    scene's drag stands, or `estimate` frees it with its prior."""
    return isinstance(problem.measure, Pixels) and len(problem.measure.cameras) == 1


@dataclass(frozen=True)
class _Test:
    significant: bool
    without: Start  # where to begin the solve without the parameters tested
    extended: Start  # and with them


def with_detected(problem: Problem, scene: Scene, seeder: Problem, want_covariances: bool,
                  fit: Fit) -> Detected:
    """The scene and its fit, with each of `problem.model.detectable` (in turn: the
    restitution, drag, then the floor's tilt and height) estimated as well where freeing it
    explains the data significantly better than its configured value does; `fit` as it is
    where none does."""
    model = base = problem.model
    base_scene, found = scene, []
    for param in base.detectable:
        if param == "drag" and _one_camera(problem):
            continue
        if param not in model.detectable:  # estimated since (a model extended on the way)
            continue
        freed, tested = DETECTABLE[param]
        twin = model.analytic_twin or model
        names = () if model.parameters is None else model.parameters.names
        test = _likelihood_ratio(_with(problem, model, scene), twin.extended(freed),
                                 twin.extended(freed + tested), names, fit)
        if test is None or not test.significant:
            continue
        found.append(freed + tested)
        model = model.extended(freed + tested)
        scene = extended_scene(scene, freed + tested)
        fit = refine(_with(problem, model, scene), seeder, want_covariances, test.extended)
    # Backwards: a parameter found before a later one may have stood in for it (drag
    # slows a roll down a floor taken for level); tested again with the others free, one
    # no longer significant is dropped.
    for group in found[:-1]:
        others = tuple(p for g in found if g is not group for p in g)
        twin = base.analytic_twin or base
        test = _likelihood_ratio(_with(problem, model, scene), twin.extended(others),
                                 twin.extended(others + group), model.parameters.names, fit)
        if test is None or test.significant:
            continue
        found.remove(group)
        model, scene = base.extended(others), extended_scene(base_scene, others)
        fit = refine(_with(problem, model, scene), seeder, want_covariances, test.without)
    return Detected(scene, fit)


def _with(problem: Problem, model: ModelChoice, scene: Scene) -> Problem:
    """The problem with `model`, under `scene`'s settings (its `estimate` grown)."""
    return replace(problem, model=model, settings=scene.estimator)


def _likelihood_ratio(problem: Problem, without: ModelChoice, extended: ModelChoice, names,
                      fit: Fit) -> _Test | None:
    """Whether the parameters `extended` has and `without` has not explain the data
    significantly better (see the module's note), and where to begin the solve without them
    and with them; None where a probe fails. `fit.theta` (parameters `names`) is where the
    solve ended."""
    end = fit.end
    # on the inliers of the solve and of RANSAC's seed: a trajectory without the parameter
    # can have given up on a part of the flight that it explains
    rows = np.union1d(end.rows, np.flatnonzero(end.seed.inlier_rows))
    short = replace(problem.settings, max_iterations=DETECT_ITERATIONS)
    probes = []
    for model in (without, extended):
        start = replace(end, rows=rows, theta=_theta_in(model.parameters, names, fit.theta))
        try:
            probes.append(solve(replace(problem, model=model, settings=short), start))
        except (FactorError, RuntimeError):
            return None
    size = lambda m: 0 if m.parameters is None else m.parameters.size
    ratio = 2.0 * (probes[0].costs[-1] - probes[1].costs[-1])
    starts = [replace(end, states=p.states, theta=p.theta, rows=rows) for p in probes]
    return _Test(ratio > DETECT_CHI2[size(extended) - size(without)], starts[0], starts[1])


def _theta_in(space, names, theta) -> np.ndarray | None:
    """`space`'s starting theta, with those of the parameters `names` it has at `theta`'s
    values."""
    if space is None:
        return None
    out = space.theta0.copy()
    for name, value in zip(names, () if theta is None else theta):
        if name in space.names:
            out[space.names.index(name)] = value
    return out

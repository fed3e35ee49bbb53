"""The batch smoother's passes: solve, re-estimate the noise levels against the fit,
re-gate the inliers on their studentized residuals, and solve again, until the inlier set
and the noise levels settle. It returns the estimate at every distinct time, and where the
solve ended so that another (with more parameters free) can begin there."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fgphys.errors import EstimationError
from fgphys.estimate.evidence import neg_log_evidence
from fgphys.estimate.gate import CHI_GATE, covariances, gate, marginals, theta_covariance
from fgphys.estimate.noise import variance_components
from fgphys.estimate.problem import Problem, Start
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.seeding import ransac_start
from fgphys.estimate.states import gradient
from fgphys.estimate.solve import multi_start, solve

MAX_PASSES = 12  # solve, re-estimate the noise, re-gate; until both settle
CYCLE_PASSES = 5
# From the second pass on, each solve also starts again from each near crossing's other side
# (fgphys.estimate.crossings), but from those a pass before did not keep: as the noise
# levels tighten the other side only costs more (an elastic ball's 3,000 states: the same
# five tried in each of four passes, at 1e4 to 4e6 against 3.6e3, a third of the run). The
# first pass solves at the starting noise levels, a rule's guess: from its loose start the
# same ball took the crossing there, followed the noise and settled at q 3.6 (21 mm off,
# where the passes without crossings gave 5.6).
FIRST_ACROSS_PASS = 2


@dataclass(frozen=True)
class Fit:
    result: SmootherResult
    theta: np.ndarray | None  # the estimated parameters (None without any)
    theta_cov: np.ndarray | None  # their marginal covariance, where GTSAM gives it
    end: Start  # where the solve ended: a solve with more parameters free begins here


NO_COVARIANCES = ("no standard deviations: GTSAM found the linearised system too poorly "
                  "conditioned to invert")


def refine(problem: Problem, seeder: Problem, want_covariances: bool,
           start: Start | None = None) -> Fit:
    """The passes from `start`, or from RANSAC's seed of `seeder` (the same problem, or
    another model's: the paper's Fig. 5) where there is none."""
    if start is None:
        start = ransac_start(problem, seeder)
    model, row_time = problem.model, problem.row_time
    threshold = problem.settings.gate_sigmas or CHI_GATE[problem.measure.size]
    space = model.parameters
    rows, noise = start.rows, start.noise
    earlier = None  # the inlier set two passes back
    current = model  # the model at the current parameters
    rejected = frozenset()  # near crossings solved from their other side and not kept
    for passes in range(1, MAX_PASSES + 1):
        here = replace(start, rows=rows, noise=noise)
        fit = solve(problem, here, across=rejected if passes >= FIRST_ACROSS_PASS else None)
        rejected = rejected | set(fit.rejected_crossings)
        if passes == 1 and here.theta is not None and model.parametrisation == "global":
            fit = multi_start(problem, here, fit)
        start = replace(here, states=fit.states, theta=fit.theta)
        if fit.theta is not None:
            current = replace(model, dynamics=space.model(fit.theta))
        marg = marginals(fit)
        cov = covariances(fit, marg)
        updated = variance_components(problem, current, rows, noise, fit, cov, marg)
        _, new_rows = gate(problem, fit.states, cov, updated.sigma, threshold, rows)
        # A gate that has flipped between the same two sets since CYCLE_PASSES settles
        # nothing more: a long sequence has a few observations on its threshold.
        cycling = passes >= CYCLE_PASSES and earlier is not None and np.array_equal(new_rows, earlier)
        settled = (np.array_equal(new_rows, rows) or cycling) and updated.settled(noise)
        if len(new_rows) <= problem.min_sample:
            # the updated noise would leave too few inliers to fix a trajectory (a few
            # noiseless pixels fitted all but exactly): the last pass's stands
            break
        noise = updated
        if settled:
            break
        earlier, rows = rows, new_rows
    chosen, rows = gate(problem, start.states, cov, noise.sigma, threshold, rows)
    if len(np.unique(row_time[rows])) < problem.min_sample:
        raise EstimationError(f"model '{model.name}': only {len(rows)} observations are "
                              "consistent with any one trajectory; too few to estimate it")
    result = _result(problem, start.states, chosen, rows, noise, fit, passes, start.seed,
                     cov if want_covariances else None)
    if want_covariances and cov is None:
        result = replace(result, notes=result.notes + (NO_COVARIANCES,))
    theta_cov = None if fit.theta is None else theta_covariance(marg)
    return Fit(result, fit.theta, theta_cov, replace(start, rows=rows, noise=noise))


def _result(problem, states, chosen, rows, noise, fit, passes, seed, cov) -> SmootherResult:
    obs, model, times, row_time = problem.obs, problem.model, problem.times, problem.row_time
    inlier = np.full(len(times), np.nan)
    inlier[np.unique(row_time[obs.observed])] = 0.0
    inlier[row_time[rows]] = 1.0
    d = obs.dim
    positions = states[:, :d]
    velocities = states[:, d:2 * d] if model.dynamics.state_dim > d else gradient(times, positions)
    # a ball that bounces with friction has its spin in the state, after the velocity
    spin = states[:, 2 * d:] if model.dynamics.state_dim > 2 * d else None
    return SmootherResult(
        model=model.name, t_s=times, p_world=positions, v_world=velocities, inlier=inlier,
        chosen_row=np.where(np.isnan(inlier), -1, chosen), obs_sigma=noise.sigma,
        process_noise=noise.q, process_noise_contact=noise.q_contact,
        process_noise_floor=None if noise.q is None else noise.q_floor, costs=fit.costs,
        passes=passes, rollouts=fit.rollouts,
        ransac=seed, covariance=cov,
        simulations_per_linearization=(None if fit.rollout is None
                                       else fit.rollout.simulations_per_linearization),
        breaks=tuple((float(times[k]), float(times[k + 1])) for k in fit.breaks),
        w_world=spin, neg_log_evidence=_evidence(fit),
    )


def _evidence(fit) -> float | None:
    try:
        return neg_log_evidence(fit.graph, fit.values)
    except RuntimeError:  # GTSAM cannot eliminate an indeterminate system
        return None

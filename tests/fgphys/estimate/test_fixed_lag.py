import dataclasses
import tracemalloc

import numpy as np
import pytest

from fgphys.study.baselines import first_candidate, tuned_cv_rts
from fgphys.study.cases import SIGMA_M, stream_case, synthetic_case
from fgphys.errors import InputError
from fgphys.estimate.fixed_lag import FixedLagSmoother
from fgphys.study.metrics import rms
from fgphys.io.scene import Scene
from fgphys.estimate.smoother import smooth
from fgphys.study.synthetic import observe, paper_3d_scene, simulate
from tests.fgphys.helpers import paper_case


def _stream(smoother, obs):
    estimates = []
    for t, z in zip(obs.t_s, obs.p_world):
        estimates.append(smoother.add(t, None if np.isnan(z[0]) else z[None]))
    return estimates


@pytest.mark.parametrize("backend", ["isam2", "batch"])
def test_lag_longer_than_the_sequence_equals_the_batch_result(backend):
    scene, truth, obs, outlier, _ = paper_case(31, outlier_rate=0.1)
    # the same noise levels for both, so that the two graphs are the same graph
    fixed = dataclasses.replace(scene.estimator, obs_sigma=0.1, process_noise=0.3,
                                relative_tolerance=1e-14)  # both converged in full
    scene = dataclasses.replace(scene, estimator=fixed)
    smoother = FixedLagSmoother(scene, "bounce-local", lag_s=100.0, backend=backend)
    _stream(smoother, obs)
    t, p, v = smoother.smoothed()
    batch = smooth(obs, scene, "bounce-local")
    np.testing.assert_allclose(t, batch.t_s)
    np.testing.assert_allclose(p, batch.p_world, atol=1e-6)
    np.testing.assert_allclose(v, batch.v_world, atol=1e-5)


def test_causal_estimate_predicts_missing_frames_and_rejects_outliers():
    scene, truth, obs, outlier, _ = paper_case(32, outlier_rate=0.15, gaps=((1.45, 1.75),))
    estimates = _stream(FixedLagSmoother(scene, "bounce-local", 0.5), obs)
    hidden = np.isnan(obs.p_world[:, 0])
    assert hidden.sum() == 3 and all(estimates[k].inlier is None for k in np.flatnonzero(hidden))
    p = np.array([e.p_world for e in estimates])
    assert rms(p[hidden], truth.p_world[hidden]) < 0.3
    seeded = np.array([e.seeded for e in estimates])
    flags = np.array([e.inlier for e in estimates])
    assert all(flags[k] is False for k in np.flatnonzero(outlier & seeded))


def test_several_candidates_at_a_time():
    # A stationary distractor scored above the ball: over four or five frames it passes for
    # a vertical throw, so a seed may take it; once gravity tells them apart (a loss, then
    # RESEED_MIN_TIMES frames) the ball must be taken and kept.
    scene, truth, obs, _, _ = paper_case(33, outlier_rate=0.0)
    smoother = FixedLagSmoother(scene, "bounce-local", 0.5)
    decoy = np.array([10.0, 10.0, 10.0])
    estimates = [smoother.add(t, np.stack([decoy, z]), [1.0, 0.8])
                 for t, z in zip(obs.t_s, obs.p_world)]
    assert all(e.chosen == 1 and e.inlier for e in estimates[15:])
    p = np.array([e.p_world for e in estimates[15:]])
    assert rms(p, truth.p_world[15:]) < 0.1


def test_track_lost_and_seeded_again():
    scene = Scene(gravity=(0.0, -9.81), floor_height=0.0, radius=0.1, restitution=0.8)
    rng = np.random.default_rng(4)
    a = simulate(scene, [0.0, 2.0], [1.0, 2.0], np.arange(30) / 30.0)
    b = simulate(scene, [5.0, 3.0], [-1.0, 0.0], np.arange(30, 60) / 30.0)  # a new throw
    smoother = FixedLagSmoother(scene, "bounce-local", 0.5)
    estimates = []
    for traj in (a, b):
        obs, _ = observe(traj, rng, 0.01)
        estimates += _stream(smoother, obs)
    p = np.array([e.p_world for e in estimates])
    truth = np.vstack([a.p_world, b.p_world])
    assert rms(p[-10:], truth[-10:]) < 0.05  # following the new throw


@pytest.mark.parametrize("backend, jitter_s", [("isam2", 0.0), ("batch", 0.0), ("isam2", 0.005)])
def test_memory_and_window_stay_bounded_on_a_long_stream(backend, jitter_s):
    """Also with jittered times, where every step has a length of its own (the maps and
    noises kept per step length must not pile up)."""
    scene = Scene(gravity=(0.0, 0.0, 0.0))
    smoother = FixedLagSmoother(scene, "cv", 0.5, backend)
    rng = np.random.default_rng(0)

    def feed(start, count):
        for k in range(start, start + count):
            t = k / 30.0 + rng.uniform(0.0, jitter_s)
            smoother.add(t, np.array([[t, 2 * t, 0.0]]) + rng.normal(0, 0.01, 3))

    feed(0, 300)
    tracemalloc.start()
    feed(300, 300)
    first, _ = tracemalloc.get_traced_memory()
    feed(600, 1500)
    second, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(smoother.smoothed()[0]) <= 0.5 * 30 + 2
    assert second - first < 200_000, (first, second)  # bytes: no growth with stream length
    # native memory too: GTSAM's factor array must not keep a slot per step
    assert smoother._smoother.getFactors().size() < 200


def test_made_from_the_scene_file(tmp_path):
    (tmp_path / "scene.toml").write_text("[world]\ngravity = [0.0, -9.81]\nfloor_height = 0.0\n"
                                         "[ball]\nradius = 0.1\n")
    smoother = FixedLagSmoother(tmp_path / "scene.toml", "bounce-local", 0.5)
    assert smoother.dim == 2 and smoother.scene.floor_height == 0.0


def test_times_must_increase_and_models_must_be_local():
    scene, _, obs, _, _ = paper_case(1)
    smoother = FixedLagSmoother(scene, "bounce-local", 0.5)
    smoother.add(0.0, obs.p_world[:1])
    with pytest.raises(InputError, match="does not come after"):
        smoother.add(0.0, obs.p_world[:1])
    with pytest.raises(InputError, match="locally"):
        FixedLagSmoother(scene, "bounce-global", 0.5)
    with pytest.raises(InputError, match="lag"):
        FixedLagSmoother(scene, "cv", -1.0)
    held = dataclasses.replace(scene, estimator=dataclasses.replace(scene.estimator,
                                                                    held_model="cv"))
    with pytest.raises(InputError, match="held_model"):
        FixedLagSmoother(held, "bounce-local", 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bounces", "outliers-25", "gap-over-bounce", "heavy-tails", "drag"])
def test_causal_estimate_beats_tuned_forward_kalman_filter(name):
    ours, reference = [], []
    for seed in range(2000, 2006):
        case = synthetic_case(name, np.random.default_rng(seed))
        estimates = _stream(FixedLagSmoother(case.scene, "bounce-local", 0.5), case.obs)
        p = np.array([e.p_world for e in estimates])
        # no position only where nothing can tell the ball from an outlier: the first two
        # observed times; both are scored over the rows the stream answered
        has = ~np.isnan(p[:, 0])
        assert np.sum(~has) <= 2 + np.sum(np.isnan(case.obs.p_world[:3, 0]))
        ours.append(rms(p[has], case.truth.p_world[has]))
        times, z = first_candidate(case.obs.t_s, case.obs.p_world)
        kf, _, _ = tuned_cv_rts(times, z, SIGMA_M, lambda q: rms(q[has], case.truth.p_world[has]),
                                causal=True)
        reference.append(rms(kf[has], case.truth.p_world[has]))
    ours, reference = np.array(ours), np.array(reference)
    assert np.sqrt(np.mean(ours ** 2)) < np.sqrt(np.mean(reference ** 2)), (ours, reference)
    assert np.mean(ours < reference) >= 5 / 6, (ours, reference)


def _bouncing_case(steps: int):
    """An elastic ball bouncing at 30 Hz for `steps` frames, 2 cm noise, 5% outliers."""
    scene = paper_3d_scene(restitution=1.0)
    t_s = np.arange(steps) / 30.0
    truth = simulate(scene, [0.0, 0.0, 3.0], [0.3, 0.1, 4.0], t_s)
    obs, _ = observe(truth, np.random.default_rng(1), 0.02, 0.05)
    return scene, truth, obs


def _bouncing_stream(**patches):
    """Causal positions over 8 s of an elastic ball bouncing at 30 Hz (2 cm noise, 5%
    outliers), with `patches` in place: module constants in fgphys.estimate.fixed_lag and
    stream_factors, methods of StreamFactors."""
    from fgphys.estimate import fixed_lag, stream_factors

    with pytest.MonkeyPatch.context() as patch:
        for name, value in patches.items():
            if name.isupper():
                patch.setattr(fixed_lag, name, value)
                patch.setattr(stream_factors, name, value)
            else:
                patch.setattr(stream_factors.StreamFactors, name, value)
        scene, truth, obs = _bouncing_case(240)
        smoother = FixedLagSmoother(scene, "bounce-local", 0.5)
        return np.array([e.p_world for e in _stream(smoother, obs)]), truth


def _model_factors_only(self, x, dt):
    return None  # no step is taken for free flight: the model's factor everywhere


def test_free_flight_as_linear_factors_changes_nothing_but_the_speed():
    """GTSAM's linear factor where every state within the margin flies free, the model's
    elsewhere: the same estimates as with the model's factor at every step."""
    linear, truth = _bouncing_stream()
    model, _ = _bouncing_stream(affine=_model_factors_only)
    seen = ~np.isnan(model[:, 0])
    assert seen.sum() > 200
    np.testing.assert_allclose(linear[seen], model[seen], atol=1e-9)


@pytest.mark.slow  # three 8 s streams
def test_a_linear_step_that_moves_into_contact_gets_the_models_factor_back():
    """With a margin of -5 sigma, steps predicted to end up to 5 sigma inside the floor are
    taken as free flight; once the estimate shows the bounce, the model's factor replaces
    the linear one. The estimates then stay within a twentieth of the noise of the
    model-only stream's; without the replacement they are off by a quarter of it or more."""
    model, _ = _bouncing_stream(affine=_model_factors_only)
    eager, _ = _bouncing_stream(AFFINE_MARGIN_SIGMAS=-5.0)
    kept, _ = _bouncing_stream(AFFINE_MARGIN_SIGMAS=-5.0, restore_contacts=lambda self, smoother: None)
    seen = ~np.isnan(model[:, 0])
    assert rms(eager[seen], model[seen]) < 0.05 * 0.02
    assert rms(kept[seen], model[seen]) > 0.25 * 0.02


@pytest.mark.parametrize("first_outlier", [0, 1])
def test_no_row_claims_what_was_not_tested(first_outlier):
    """An outlier 8 m off among the first rows (seen in use: the second row was the raw
    outlier, flagged an inlier): with under three observed times there is no position;
    until the seed no row is called an inlier; the outlier is never the estimate."""
    case = stream_case("throws-10", np.random.default_rng(12))
    assert not case.outlier[:8].any()  # the one outlier among the first rows is this one
    z = case.obs.p_world.copy()
    z[first_outlier] += np.array([8.0, 0.0, 0.0])
    estimates = _stream(FixedLagSmoother(case.scene, "bounce-local", 0.5),
                        dataclasses.replace(case.obs, p_world=z))
    assert all(np.isnan(e.p_world).all() and np.isnan(e.sd_world).all() for e in estimates[:2])
    seeded = np.array([e.seeded for e in estimates])
    assert not seeded[0] and seeded[-1]
    assert all(e.inlier is None for e, s in zip(estimates, seeded) if not s)
    p = np.array([e.p_world for e in estimates[2:]])
    error = np.linalg.norm(p - case.truth.p_world[2:], axis=1)
    assert np.max(error) < 6 * SIGMA_M
    assert estimates[np.flatnonzero(seeded)[0] + 5].inlier is not None


@pytest.mark.parametrize("name", ["throws-10", "heavy-tails", "no-floor"])
def test_seeded_standard_deviations_cover_the_error(name):
    """The marginal's standard deviations, once seeded: each coordinate's error within
    3 sd on at least 95% of the rows (99.7% for an exact Gaussian; the dynamics noise is
    estimated and the model is the truth's only in free flight)."""
    covered = []
    for seed in range(3):
        case = stream_case(name, np.random.default_rng(300 + seed))
        estimates = _stream(FixedLagSmoother(case.scene, "bounce-local", 0.5), case.obs)
        seeded = np.array([e.seeded for e in estimates])
        p = np.array([e.p_world for e in estimates])[seeded]
        sd = np.array([e.sd_world for e in estimates])[seeded]
        covered.append(np.abs(p - case.truth.p_world[seeded]) < 3.0 * sd)
    assert np.mean(np.concatenate(covered)) >= 0.95




def _knife_edge_stream(check_contacts):
    """80 s of an elastic ball bouncing at 30 Hz (2 cm noise, 5% outliers): at 81.8 s the
    ball is 1 cm above the contact height, falling, and meets the floor 1.3 ms later.
    Over the 3 s after 81.667 s: the causal positions, their truth, and after each step
    the largest whitened squared residual of a contact step in the window; and the times
    of the batch seeds the stream made after 80 s."""
    from fgphys.estimate import fixed_lag
    from fgphys.estimate.stream_window import contact_slots

    scene, truth, obs = _bouncing_case(3000)  # (3000 rows: the benchmark's draws)
    seeds, p, worst = [], [], []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(fixed_lag, "check_contacts", check_contacts)
        smoother = FixedLagSmoother(scene, "bounce-local", 0.5)
        seed = smoother._seed
        patch.setattr(smoother, "_seed",
                      lambda t, refresh=False: seeds.append(t) or seed(t, refresh))
        for k in range(2545):
            estimate = smoother.add(obs.t_s[k], None if np.isnan(obs.p_world[k, 0])
                                    else obs.p_world[k][None])
            if k >= 2450:
                p.append(estimate.p_world)
                window = smoother._smoother
                values = window.calculateEstimate()
                worst.append(max([2.0 * window.getFactors().at(i).error(values)
                                  for i in contact_slots(window.getFactors())], default=0.0))
    return (np.array(p), truth.p_world[2450:2545], np.array(worst),
            [t for t in seeds if t > 80.0])


def test_a_bounce_on_a_sample_time_leaves_no_contact_on_its_other_branch():
    """One Gauss-Newton step linearises the contact on one side of its bounce and can land
    on the other (the state still falling where the model has bounced it): the check on
    the window's contact steps catches it, the window is solved again by LM and its
    contacts frozen there. Without that check a step's estimate was left with a contact
    residual of 4e6 (and, before the freeze, the stream seeded again three times)."""
    from fgphys.estimate.stream_window import check_contacts, contact_chi2

    p, truth, worst, seeds = _knife_edge_stream(check_contacts)
    assert np.max(worst) <= 4.0 * contact_chi2(6)
    assert seeds == []
    assert rms(p, truth) < 0.02  # the observations' own noise
    _, _, unchecked, _ = _knife_edge_stream(lambda *unchecked: None)
    assert np.max(unchecked) > 100.0 * contact_chi2(6)


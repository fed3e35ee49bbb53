"""The juggling study's peer: a multi-target tracker assembled from Stone Soup's own
components (a constant-velocity or constant-acceleration linear-Gaussian model per axis,
Kalman prediction and update, GNN or JPDA association, a multi-measurement initiator, a
time-since-update deleter and the Rauch-Tung-Striebel smoother on each track), run on the
same unlabelled detections as fgphys, with no gravity input (Stone Soup's linear models
have none: the comparison is between physics and the standard kinematic models), and its
"tuned to its best on the truth" version, which picks the settings of a grid by GOSPA
against the truth. It is a script, not part of fgphys (Stone Soup is no dependency of the
package, only of its `study` extra): scripts/evaluate_juggling.py runs it beside fgphys, and
run alone it tunes it on the juggling study's detections (seed 0, about 6 minutes):

    PYTHONPATH=. python scripts/stonesoup_peer.py [--seed 0]
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import dataclass
from datetime import datetime, timedelta
from types import SimpleNamespace

import numpy as np
from scipy.stats import chi2

from fgphys.extras import require_for_script
from fgphys.study.gospa import GospaSummary, Track, score_tracks
from fgphys.study.juggling import load_markers, observations, stitch

EPOCH = datetime(2000, 1, 1)  # Stone Soup wants datetimes: t seconds after this
HOLDING_COAST_STEPS = 2  # a tentative track (in the initiator) survives one missed step


@dataclass(frozen=True)
class StoneSoupSettings:
    """One configuration of the peer."""

    motion: str = "ca"  # "ca": constant acceleration per axis, "cv": constant velocity
    associator: str = "gnn"  # "gnn": GNNWith2DAssignment, "jpda": JPDA
    process_noise: float = 100.0  # noise diffusion coefficient q: m^2/s^5 (ca), m^2/s^3 (cv)
    measurement_sigma_m: float = 0.005  # per axis
    smooth: bool = True  # the RTS smoother on each track
    min_points: int = 3  # updates to confirm a track (MultiMeasurementInitiator)
    max_coast_steps: int = 3  # UpdateTimeStepsDeleter: deleted at this many missed steps in a row
    gate_sigmas: float = 4.0  # Mahalanobis gate (GNN's missed distance, JPDA's gate)
    clutter_per_m3: float = 1.3  # JPDA: about 1 clutter point a frame in a 0.76 m^3 box
    prob_detect: float = 0.9  # JPDA
    prior_speed_m_s: float = 4.0  # a new track's velocity sigma (throws reach ~4 m/s)
    prior_accel_m_s2: float = 10.0  # a new track's acceleration sigma (ca; gravity 9.81)


def _stonesoup() -> SimpleNamespace:
    """The Stone Soup classes the peer uses, or an ImportError saying how to get them."""
    try:
        from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
        from stonesoup.dataassociator.probability import JPDA
        from stonesoup.deleter.time import UpdateTimeStepsDeleter
        from stonesoup.hypothesiser.distance import DistanceHypothesiser
        from stonesoup.hypothesiser.probability import PDAHypothesiser
        from stonesoup.initiator.simple import (MultiMeasurementInitiator,
                                                SimpleMeasurementInitiator)
        from stonesoup.measures import Mahalanobis
        from stonesoup.models.measurement.linear import LinearGaussian
        from stonesoup.models.transition.linear import (CombinedLinearGaussianTransitionModel,
                                                        ConstantAcceleration, ConstantVelocity)
        from stonesoup.predictor.kalman import KalmanPredictor
        from stonesoup.smoother.kalman import KalmanSmoother
        from stonesoup.tracker.simple import MultiTargetMixtureTracker, MultiTargetTracker
        from stonesoup.types.detection import Detection, MissedDetection
        from stonesoup.types.hypothesis import SingleHypothesis
        from stonesoup.types.state import GaussianState
        from stonesoup.types.prediction import Prediction
        from stonesoup.types.track import Track as StoneSoupTrack
        from stonesoup.types.update import Update
        from stonesoup.updater.kalman import KalmanUpdater
    except ImportError as error:
        raise ImportError("the Stone Soup peer needs stonesoup: pip install 'fgphys[study]'"
                          ) from error
    return SimpleNamespace(**{k: v for k, v in locals().items() if k != "error"})


def _models(ss: SimpleNamespace, settings: StoneSoupSettings):
    """(transition model, measurement model, prior state, the position indices)."""
    if settings.motion == "ca":
        axis = ss.ConstantAcceleration(settings.process_noise)
        prior_sigma = [0.0, settings.prior_speed_m_s, settings.prior_accel_m_s2]
    elif settings.motion == "cv":
        axis = ss.ConstantVelocity(settings.process_noise)
        prior_sigma = [0.0, settings.prior_speed_m_s]
    else:
        raise ValueError(f"motion must be 'ca' or 'cv', got {settings.motion!r}")
    order = len(prior_sigma)
    transition = ss.CombinedLinearGaussianTransitionModel([axis, axis, axis])
    mapping = (0, order, 2 * order)
    measurement = ss.LinearGaussian(ndim_state=3 * order, mapping=mapping,
                                    noise_covar=np.eye(3) * settings.measurement_sigma_m ** 2)
    # the position part is overwritten by the first detection (SimpleMeasurementInitiator)
    prior = ss.GaussianState(np.zeros((3 * order, 1)), np.diag(np.array(prior_sigma * 3) ** 2))
    return transition, measurement, prior, mapping


def _tracker(ss: SimpleNamespace, settings: StoneSoupSettings, transition, measurement,
             prior, detector):
    """The MultiTargetTracker (GNN) or MultiTargetMixtureTracker (JPDA: its associations
    are mixtures, which only the mixture tracker reduces) over the detector."""
    predictor = ss.KalmanPredictor(transition)
    updater = ss.KalmanUpdater(measurement)
    gnn = ss.GNNWith2DAssignment(ss.DistanceHypothesiser(
        predictor, updater, ss.Mahalanobis(), missed_distance=settings.gate_sigmas))
    # the initiator's tentative tracks are always associated by GNN: it appends the
    # hypothesis' single measurement, which a JPDA mixture does not have
    initiator = ss.MultiMeasurementInitiator(
        prior_state=prior, measurement_model=measurement,
        deleter=ss.UpdateTimeStepsDeleter(HOLDING_COAST_STEPS), data_associator=gnn,
        updater=updater, min_points=settings.min_points,
        initiator=ss.SimpleMeasurementInitiator(prior, measurement))
    deleter = ss.UpdateTimeStepsDeleter(settings.max_coast_steps)
    if settings.associator == "gnn":
        return ss.MultiTargetTracker(initiator=initiator, deleter=deleter, detector=detector,
                                     data_associator=gnn, updater=updater)
    if settings.associator == "jpda":
        jpda = ss.JPDA(ss.PDAHypothesiser(
            predictor, updater, clutter_spatial_density=settings.clutter_per_m3,
            prob_detect=settings.prob_detect,
            prob_gate=float(chi2.cdf(settings.gate_sigmas ** 2, 3))))
        return ss.MultiTargetMixtureTracker(initiator=initiator, deleter=deleter,
                                            detector=detector, data_associator=jpda,
                                            updater=updater)
    raise ValueError(f"associator must be 'gnn' or 'jpda', got {settings.associator!r}")


def _detections(ss: SimpleNamespace, t_s: np.ndarray, p_world: np.ndarray, measurement):
    """[(time, {Detection})] per distinct time, and each datetime's time in seconds:
    datetimes hold microseconds, so 1/60 s does not come back exactly from one."""
    scans, seconds = [], {}
    for t in np.unique(t_s):
        stamp = EPOCH + timedelta(seconds=float(t))
        seconds[stamp] = float(t)
        rows = p_world[t_s == t]
        scans.append((stamp, {ss.Detection(row.reshape(3, 1), timestamp=stamp,
                                           measurement_model=measurement) for row in rows}))
    return scans, seconds


def run_stonesoup(t_s: np.ndarray, p_world: np.ndarray, settings: StoneSoupSettings
                  ) -> list[Track]:
    """Track the detections (rows sharing a time are different objects or clutter) and
    return the confirmed tracks, ids in order of birth. A track's positions are its
    (smoothed: KalmanSmoother on `smoothable`) states from its first detection to its last
    update: the states it coasted on in between are kept (the smoother fills them), the
    ones after its last update, which only wait for the deleter, are not."""
    ss = _stonesoup()
    transition, measurement, prior, mapping = _models(ss, settings)
    scans, seconds = _detections(ss, np.asarray(t_s, float), np.asarray(p_world, float),
                                 measurement)
    tracker = _tracker(ss, settings, transition, measurement, prior, scans)
    born: dict = {}  # every track ever confirmed -> its confirmation order
    for _, tracks in tracker:
        for track in tracks:
            born.setdefault(track, len(born))
    smoother = ss.KalmanSmoother(transition) if settings.smooth else None
    out: list[Track] = []
    for track in sorted(born, key=lambda tr: (tr[0].timestamp, born[tr])):
        updates = [k for k, state in enumerate(track.states) if isinstance(state, ss.Update)]
        if len(updates) < settings.min_points:
            continue
        smoothed = smoother.smooth(smoothable(track, transition)) if smoother else track
        states = smoothed.states[:updates[-1] + 1]
        out.append(Track(len(out), np.array([seconds[s.timestamp] for s in states]),
                         np.array([np.ravel(s.state_vector)[list(mapping)] for s in states],
                                  dtype=float)))
    return out


def smoothable(track, transition):
    """The track as Stone Soup's KalmanSmoother needs it. The smoother takes a Prediction
    state (a coasted step) for that step's prediction, but only after it has replaced the
    state's mean and covariance by the smoothed ones (from_state keeps the type): the
    smoothing gain before each coasted step is then computed from the wrong prediction
    (Stone Soup issue #178, open). And MultiTargetMixtureTracker (JPDA) stores as a
    Prediction, where no detection outweighs the missed one, the reduced mixture, a
    posterior. Here each Prediction becomes an Update without measurement (its values
    kept) whose hypothesis holds the prediction from the previous state, which is where
    the smoother reads an Update's prediction."""
    ss = _stonesoup()
    predictor = ss.KalmanPredictor(transition)
    states = [track.states[0]]
    for state in track.states[1:]:
        if isinstance(state, ss.Prediction):
            prediction = predictor.predict(states[-1], timestamp=state.timestamp)
            state = ss.Update.from_state(state, hypothesis=ss.SingleHypothesis(
                prediction, ss.MissedDetection(timestamp=state.timestamp)))
        states.append(state)
    return ss.StoneSoupTrack(states)


def tune_stonesoup(obs, truth_times: np.ndarray, truth: np.ndarray,
                   grid: list[StoneSoupSettings]
                   ) -> tuple[StoneSoupSettings, list[tuple[StoneSoupSettings, GospaSummary]]]:
    """Run every settings of the grid on the observations (obs.t_s, obs.p_world) and score
    it against the truth (K, B, 3) at truth_times: the best settings by mean GOSPA and all
    the results, best first. GNN runs repeat bit for bit; JPDA's differ from one process
    to the next in the last digits (Stone Soup iterates sets of detections and tracks,
    whose order follows object addresses), CA with JPDA, whose tracks get lost, by ~1 mm."""
    results = []
    for settings in grid:
        tracks = run_stonesoup(obs.t_s, obs.p_world, settings)
        results.append((settings, score_tracks(truth_times, truth, tracks)))
    results.sort(key=lambda result: result[1].mean_gospa_m)
    return results[0][0], results


def default_grid() -> list[StoneSoupSettings]:
    """The settings tune_stonesoup tries by default, all smoothed: GNN over motion x process
    noise x confirmation x coasting x gate (144 runs of ~2 s on 8 s at 60 Hz), and JPDA,
    2-4x slower, on a smaller grid around GNN's best (12 runs): 6.2 minutes in all.
    The noises reach past the usual ones because the hand phase (accelerations of 30-120
    m/s^2) breaks CA tracks below q ~ 3000 m^2/s^5 and CV tracks below q ~ 3 m^2/s^3. CA
    with JPDA gets the 4-sigma gate only: at 5 sigmas its runs take ~25 s (more joint
    hypotheses) and its tracks are already lost at 4."""
    noises = {"ca": (100.0, 1000.0, 3000.0, 10000.0), "cv": (1.0, 3.0, 10.0, 30.0)}
    grid = []
    for motion, q, min_points, coast, gate in itertools.product(
            ("ca", "cv"), range(4), (3, 5), (3, 5, 8), (4.0, 5.0, 6.0)):
        grid.append(StoneSoupSettings(motion, "gnn", noises[motion][q], min_points=min_points,
                                      max_coast_steps=coast, gate_sigmas=gate))
    jpda = {"ca": ((1000.0, 3000.0), (4.0,)), "cv": ((3.0, 10.0), (4.0, 5.0))}
    for motion, (jpda_noises, gates) in jpda.items():
        for q, coast, gate in itertools.product(jpda_noises, (5, 8), gates):
            grid.append(StoneSoupSettings(motion, "jpda", q, min_points=5,
                                          max_coast_steps=coast, gate_sigmas=gate))
    return grid


# The best of default_grid() on the juggling study's detections (seed 0, 8 s at 60 Hz, 2586
# detections), by tune_stonesoup against the truth: mean GOSPA 17.61 mm (localisation 10.29
# mm), 4 identity switches, 60 missed, 0 false; 11.29 mm over the 432 times where the mocap
# saw every ball, 74.4 mm over the 48 where it lost one (0.1-0.28 s without a detection of
# that ball: each track dies there and its successor is a new id). Reproduced by
#   PYTHONPATH=. python scripts/stonesoup_peer.py
# (156 runs, 6.2 minutes on this machine's one core).
BEST_ON_TRUTH = StoneSoupSettings(motion="ca", associator="gnn", process_noise=3000.0,
                                  measurement_sigma_m=0.005, smooth=True, min_points=5,
                                  max_coast_steps=5, gate_sigmas=6.0)


def main(argv=None) -> None:
    """Tune the peer on the juggling study's detections and print the five best."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    require_for_script("study", "stonesoup_peer.py")
    frame, p = load_markers()
    obs = observations(stitch(frame, p), frame, p, seed=args.seed)
    best, results = tune_stonesoup(obs, obs.times, obs.truth, default_grid())
    print_best(results)
    print(f"best: {best}")


def print_best(results, count: int = 5) -> None:
    """The first `count` of tune_stonesoup's results (best first), a line each."""
    for settings, summary in results[:count]:
        print(f"{1000 * summary.mean_gospa_m:.2f} mm, {summary.identity_switches} switches  "
              f"{settings}")


if __name__ == "__main__":
    main()

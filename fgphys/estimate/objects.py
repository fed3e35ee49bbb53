"""Several objects at once: detections without identities (rows sharing a time are
different objects' detections or clutter) associated by physics into objects
(fgphys.associate), and each object smoothed on its own by the chosen model over its life,
from its first detection to its last (with `[estimator] held_model`, its flights, catches
and throws as segments, fgphys.estimate.recording), and where it went unseen in free flight
bridged by that flight (fgphys.estimate.gaps). Each object keeps one small integer id,
in order of first detection; detections that no object took are clutter."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgphys.associate.identities import chains, kept
from fgphys.associate.tracklets import AssociationSettings, link
from fgphys.errors import EstimationError, InputError
from fgphys.estimate.gaps import bridged
from fgphys.estimate.result import SmootherResult
from fgphys.estimate.smoother import smooth
from fgphys.io.observations import Observations
from fgphys.io.scene import Scene


@dataclass(frozen=True)
class ObjectEstimate:
    id: int
    rows: np.ndarray  # the observation rows associated with it, one per time, in time order
    estimate: SmootherResult  # at every distinct input time of its life


@dataclass(frozen=True)
class ObjectsResult:
    objects: tuple[ObjectEstimate, ...]
    clutter_rows: np.ndarray  # the observed rows no object took

    @property
    def model(self) -> str:
        return self.objects[0].estimate.model if self.objects else ""


def smooth_objects(obs: Observations, scene: Scene, model_name: str, count: int | None,
                   covariances: bool = False,
                   settings: AssociationSettings = AssociationSettings()) -> ObjectsResult:
    """Associate `obs` (positions) into objects and smooth each; `count` objects, or as
    many as the detections hold (None)."""
    if obs.pixels or obs.q_world is not None:
        raise InputError("objects: several objects are associated from positions (t,x,y[,z])")
    gravity = np.asarray(scene.gravity, dtype=float)
    tracklets = link(obs.t_s, obs.p_world, gravity, settings)
    objects = kept(chains(tracklets, obs.p_world, gravity, settings), count,
                   settings.min_detections)
    if not objects:
        raise EstimationError("objects: no object found (no detections that move together "
                              f"for at least {settings.min_points} times)")
    times = np.unique(obs.t_s)
    out = []
    for object_id, rows in enumerate(objects):
        rows = np.asarray(rows, dtype=int)
        life = _life(obs, rows, times)
        try:
            estimate = smooth(life, scene, model_name, covariances)
        except (InputError, EstimationError) as exc:  # which object, and since when
            raise type(exc)(f"object {object_id} (t {life.t_s[0]:.4g}-{life.t_s[-1]:.4g} s): "
                            f"{exc}") from None
        out.append(ObjectEstimate(object_id, rows, bridged(life, estimate, scene)))
    taken = np.zeros(len(obs.t_s), dtype=bool)
    for rows in objects:
        taken[rows] = True
    return ObjectsResult(tuple(out), np.flatnonzero(obs.observed & ~taken))


def _life(obs: Observations, rows: np.ndarray, times: np.ndarray) -> Observations:
    """One object's observations: its rows, and an unobserved row at every other input time
    between its first and last (where an estimate is still wanted)."""
    first, last = obs.t_s[rows[0]], obs.t_s[rows[-1]]
    life = times[(times >= first) & (times <= last)]
    p = np.full((len(life), obs.p_world.shape[1]), np.nan)
    score = np.ones(len(life))
    at = np.searchsorted(life, obs.t_s[rows])
    p[at] = obs.p_world[rows]
    score[at] = obs.score[rows]
    return Observations(life, p, score)

"""The whole real hand-throws recording in one call (issue 21): the releases and landings
within 3 frames of the mocap's own acceleration, and the flights within 2 mm RMS of the
mocap (scripts/evaluate_mocap_recording.py makes the reference and prints the table)."""

from pathlib import Path

import numpy as np
import pytest

from fgphys.estimate.smoother import smooth
from fgphys.io.observations import read_observations
from fgphys.io.scene import load_scene
from tests.fgphys.helpers import load_script, real_recording

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "evaluate_mocap_recording.py"


@pytest.mark.slow  # 6,282 frames at 300 Hz: about 30 s
def test_the_whole_recording_finds_its_releases_and_landings(monkeypatch):
    study = load_script(SCRIPT, monkeypatch)
    path = real_recording("mocap-hand-throws.csv")
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    t_s, p = data[:, 0], data[:, 1:4]
    scene = load_scene(study.SCENE)
    result = smooth(read_observations(path, scene), scene, "bounce-local")
    starts, ends = study.boundaries(result.segments, result.t_s[result.inlier == result.inlier])
    throws = study.reference(t_s, p)
    assert len(throws) == 6
    errors = []
    for throw in throws:
        if throw["release"] is not None:  # throw 4's tracking starts in flight
            assert min(abs(f - throw["release"]) for f in starts) <= 3
        assert min(abs(f - throw["end"]) for f in ends) <= 3
        rows = study.flight_frames(throw, p, np.arange(len(t_s)))
        errors.append(np.linalg.norm(result.p_world[rows] - p[rows], axis=1))
    assert np.sqrt(np.mean(np.concatenate(errors) ** 2)) < 0.002

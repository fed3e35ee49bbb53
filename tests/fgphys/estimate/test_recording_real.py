"""The whole real hand-throws recording in one call (issue 21): the releases and landings
within 3 frames of the mocap's own acceleration, and the flights within 2 mm RMS of the
mocap (scripts/evaluate_mocap_recording.py makes the reference and prints the table)."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fgphys.estimate.smoother import smooth
from fgphys.io.observations import read_observations
from fgphys.io.scene import load_scene
from tests.fgphys.helpers import load_script, real_recording

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = ROOT / "scripts" / "evaluate_mocap_recording.py"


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


def _state(pid: int) -> str | None:
    """A process's state letter (R, S, Z, ...), None where it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return None


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux's /proc")
@pytest.mark.parametrize("signum, code, said", [(signal.SIGTERM, 143, "terminated"),
                                                (signal.SIGINT, 130, "interrupted")])
def test_a_stop_ends_a_recordings_pieces_with_no_output(tmp_path, signum, code, said):
    """A scheduler's SIGTERM, or SIGINT, to `fgphys smooth --jobs 2` alone (not to its
    group): it stops its workers and ends in one line with no output file, without waiting
    for the segments they were solving (over 10 s each on this recording)."""
    out = tmp_path / "est.csv"
    command = [sys.executable, "-m", "fgphys", "smooth", str(real_recording("mocap-hand-throws.csv")),
               "--config", str(ROOT / "examples" / "mocap-hand-throws.toml"), "--model",
               "bounce-local", "--out", str(out), "--jobs", "2"]
    # as from a terminal: a shell without job control starts its background jobs (a CI
    # runner's, `make test &`) with SIGINT ignored, and the child would inherit that
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    waited = 0.0
    while len(_children(process.pid)) < 2 and waited < 120.0 and process.poll() is None:
        time.sleep(0.2)
        waited += 0.2
    workers = _children(process.pid)
    assert len(workers) >= 2  # the segments are being solved on the pool
    time.sleep(1.0)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == code
    assert stderr.strip().splitlines()[-1] == f"fgphys: {said}"
    assert not out.exists() and not list(tmp_path.iterdir())
    # no worker goes on solving: each is gone, or a zombie its new parent has yet to reap
    for _ in range(50):
        running = [w for w in workers if _state(w) not in (None, "Z")]
        if not running:
            break
        time.sleep(0.1)
    assert not running

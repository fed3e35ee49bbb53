"""`fgphys stream` as a live component: rows piped in from a slow writer and each estimate
out before the next row goes in, a bad row stopping the run with the rows before it kept,
and the log streamed to a rerun server over gRPC."""

import csv
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fgphys.io.observations import write_observations
from fgphys.study.cases import stream_case
from tests.fgphys.helpers import SCENE, run

ROOT = Path(__file__).resolve().parents[2]
ROW_PERIOD_S = 0.010  # the slow writer's pace
READ_TIMEOUT_S = 20.0  # for one estimate row (a seed is a batch solve: a second at most)


def _live(out: str, tmp_path):
    (tmp_path / "scene.toml").write_text(SCENE)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "fgphys", "stream", "-", "--config",
                             str(tmp_path / "scene.toml"), "--model", "bounce-local", "--lag",
                             "0.5", "--out", out], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            bufsize=1, env=env)


def _read_line(stream, timeout_s: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout_s)
    assert ready, "no estimate row within the timeout"
    return stream.readline()


def test_each_estimate_row_comes_out_before_the_next_input_row(tmp_path):
    case = stream_case("throws-10", np.random.default_rng(7))
    process = _live("-", tmp_path)
    try:
        process.stdin.write("t,x,y,z\n")
        process.stdin.flush()
        header = _read_line(process.stdout, READ_TIMEOUT_S)
        assert header.startswith("t,x,y,z,sd_x,sd_y,sd_z,vx,vy,vz,inlier")
        for t, p in zip(case.obs.t_s[:40], case.obs.p_world[:40]):
            time.sleep(ROW_PERIOD_S)
            process.stdin.write(",".join(repr(float(v)) for v in (t, *p)) + "\n")
            process.stdin.flush()
            # the estimate of this row, read before the next row is written
            row = _read_line(process.stdout, READ_TIMEOUT_S).split(",")
            assert float(row[0]) == t
        process.stdin.close()
        assert process.wait(timeout=60) == 0, process.stderr.read()
    finally:
        process.kill()


def test_a_bad_row_stops_the_run_and_keeps_the_rows_before_it(tmp_path):
    case = stream_case("throws-10", np.random.default_rng(8))
    lines = ["t,x,y,z"] + [",".join(repr(float(v)) for v in (t, *p))
                           for t, p in zip(case.obs.t_s[:12], case.obs.p_world[:12])]
    lines.insert(11, "0.35,1.0,nan,2.0")  # line 12, after ten rows: a NaN coordinate
    process = _live(str(tmp_path / "live.csv"), tmp_path)
    _, stderr = process.communicate("\n".join(lines) + "\n", timeout=120)
    assert process.returncode == 2
    assert stderr.count("\n") == 1 and "<stdin>:12" in stderr and "'y'" in stderr, stderr
    rows = list(csv.DictReader(open(tmp_path / "live.csv")))
    assert [float(r["t"]) for r in rows] == list(case.obs.t_s[:10])


@pytest.mark.parametrize("rows, message", [
    ("", "empty input"),
    ("t,x,y\n", "missing column 'z'"),
    ("t,x,y,z,w\n", "unknown column 'w'"),
    ("t,x,y,z\n0.1,1,2,3\n0.0,1,2,3\n", "<stdin>:3: column 't': 0.0 is before"),
    ("t,x,y,z\n0.1,1,2,3\n0.1,1,2,4\n", "<stdin>:3: column 't': 0.1 repeats the previous time"),
])
def test_live_input_errors_are_one_line_with_exit_2(tmp_path, rows, message):
    process = _live("-", tmp_path)
    _, stderr = process.communicate(rows, timeout=60)
    assert process.returncode == 2 and message in stderr and stderr.count("\n") == 1, stderr


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _wait_listening(port: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    pytest.fail(f"the rerun server did not listen on port {port}")


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a live server's file is a stream
def test_connect_streams_the_log_to_a_rerun_server(tmp_path):
    from rerun.chunk import RrdReader

    case = stream_case("throws-10", np.random.default_rng(9))
    write_observations(tmp_path / "obs.csv", case.obs)
    (tmp_path / "scene.toml").write_text(SCENE)
    port = _free_port()
    rerun = Path(sys.executable).with_name("rerun")
    received = tmp_path / "received.rrd"
    # its own process group: the `rerun` script runs the viewer's binary as a child, which
    # terminating the script alone would leave running
    server = subprocess.Popen([str(rerun), "--bind", "127.0.0.1", "--port", str(port), "--save",
                               str(received)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_listening(port)
        done = run("stream", tmp_path / "obs.csv", "--config", tmp_path / "scene.toml",
                   "--model", "bounce-local", "--lag", "0.5", "--out", tmp_path / "s.csv",
                   "--connect", f"rerun+http://127.0.0.1:{port}/proxy")
        assert done.returncode == 0, done.stderr
        time.sleep(1.0)  # the server writes what it received as it comes
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
    steps = {}
    for chunk in RrdReader(str(received)).stream():
        steps[chunk.entity_path] = steps.get(chunk.entity_path, 0) + len(chunk.to_record_batch())
    assert steps.get("/plots/bounce-local/step_ms") == len(case.obs.t_s)
    assert steps.get("/world/bounce-local/position") == len(case.obs.t_s)


def test_a_scene_without_a_floor_streams_free_flight(tmp_path):
    """No floor: free flight, as the batch models do (it used to exit 2, "needs a floor")."""
    case = stream_case("no-floor", np.random.default_rng(2))
    write_observations(tmp_path / "obs.csv", case.obs)
    (tmp_path / "scene.toml").write_text("[world]\ngravity = [0.0, 0.0, -9.81]\n"
                                         "[ball]\nradius = 0.5\n")
    done = run("stream", tmp_path / "obs.csv", "--config", tmp_path / "scene.toml", "--model",
               "bounce-local", "--lag", "0.5", "--out", tmp_path / "s.csv")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    p = np.array([[float(r[a] or "nan") for a in "xyz"] for r in rows])
    seen = ~np.isnan(p[:, 0])
    assert seen.sum() == len(rows) - 2
    error = np.linalg.norm(p[seen] - case.truth.p_world[seen], axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 0.15  # 0.1 m of noise, 10% outliers

import csv

import numpy as np
import pytest

from tests.fgphys.associate.cases import detections, five_balls
from tests.fgphys.helpers import run

SCENE = "[world]\ngravity = [0.0, 0.0, -9.81]\n\n[ball]\nradius = 0.03\n"


@pytest.fixture
def balls(tmp_path):
    t, truth = five_balls(8)
    t_s, p, truth_id = detections(t, truth, seed=8)
    with open(tmp_path / "obs.csv", "w") as handle:
        handle.write("t,x,y,z\n")
        for tk, pk in zip(t_s, p):
            handle.write(",".join(repr(float(v)) for v in (tk, *pk)) + "\n")
    (tmp_path / "scene.toml").write_text(SCENE)
    (tmp_path / "five.toml").write_text(SCENE + "\n[track]\nobjects = 5\n")
    return tmp_path, t, truth


def test_objects_estimate_has_an_id_per_object(balls):
    tmp, t, truth = balls
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "five.toml", "--model", "cv",
               "--out", tmp / "est.csv", "--rrd", tmp / "est.rrd")
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp / "est.csv")))
    assert list(rows[0]) == ["t", "id", "x", "y", "z", "sd_x", "sd_y", "sd_z", "vx", "vy", "vz",
                             "inlier"]
    assert {r["id"] for r in rows} == {"0", "1", "2", "3", "4"}
    times = [float(r["t"]) for r in rows]
    assert times == sorted(times)
    for object_id in "01234":  # each id one ball's: near one truth track all its life
        mine = [r for r in rows if r["id"] == object_id]
        k = np.searchsorted(t, [float(r["t"]) for r in mine])
        p = np.array([[float(r[a]) for a in "xyz"] for r in mine])
        error = np.linalg.norm(p[:, None, :] - truth[k], axis=2)  # (n, balls)
        assert np.max(np.min(error.mean(axis=0))) < 0.01
    assert "5 objects" in done.stderr
    # the log: each object its own entity (its estimate, detections, position over time)
    log = run("inspect", tmp / "est.rrd")
    assert log.returncode == 0
    for object_id in range(5):
        for part in ("estimate", "detections", "position"):
            assert f"/world/objects/{object_id}/{part}" in log.stdout
    assert "/world/objects/clutter" in log.stdout


def test_objects_one_changes_nothing(balls):
    tmp, _, _ = balls
    plain = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", "cv",
                "--out", tmp / "plain.csv")
    one = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", "cv",
              "--out", tmp / "one.csv", "--objects", "1")
    assert plain.returncode == 0 and one.returncode == 0
    assert (tmp / "plain.csv").read_bytes() == (tmp / "one.csv").read_bytes()


@pytest.mark.parametrize("extra, message", [
    (("--objects", "0"), "--objects: expected a positive whole number"),
    (("--objects", "many"), "--objects: expected a positive whole number"),
    (("--objects", "5", "--params-out", "p.json"), "--params-out: one object's parameters"),
    (("--objects", "5", "--jobs", "2"), "--jobs: a recording's segments; not with --objects"),
])
def test_bad_objects_is_one_line_and_exit_2(balls, extra, message):
    tmp, _, _ = balls
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "scene.toml", "--model", "cv",
               "--out", tmp / "est.csv", *extra, cwd=tmp)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp / "est.csv").exists()


def test_scene_objects_checked(balls):
    tmp, _, _ = balls
    (tmp / "bad.toml").write_text(SCENE + "\n[track]\nobjects = -2\n")
    done = run("smooth", tmp / "obs.csv", "--config", tmp / "bad.toml", "--model", "cv",
               "--out", tmp / "est.csv")
    assert done.returncode == 2 and "track.objects" in done.stderr


@pytest.mark.parametrize("command", ["stream", "smooth-batch"])
def test_one_ball_commands_refuse_several_objects(balls, command):
    tmp, _, _ = balls
    if command == "stream":
        args = ("stream", tmp / "obs.csv", "--config", tmp / "five.toml", "--model", "cv",
                "--lag", "0.5", "--out", tmp / "est.csv")
    else:
        (tmp / "in").mkdir()
        (tmp / "in" / "a.csv").write_text((tmp / "obs.csv").read_text())
        args = ("smooth-batch", tmp / "in", "--config", tmp / "five.toml", "--model", "cv",
                "--out-dir", tmp / "out")
    done = run(*args)
    assert done.returncode == 2 and "track.objects" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp / "est.csv").exists() and not (tmp / "out").exists()

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fgphys import batch
from fgphys.batch import RECORDS, Task, smooth_batch, solve
from fgphys.cli import main
from fgphys.io.estimate_csv import write_estimate
from fgphys.io.observations import read_observations, write_observations
from fgphys.io.scene import load_scene
from fgphys.estimate.smoother import smooth
from tests.fgphys.helpers import SCENE, paper_case

ROOT = Path(__file__).resolve().parents[2]
MODEL = "bounce-global"  # the fastest model with dynamics: keeps each batch short
OWN_SCENE = SCENE.replace("restitution = 1.0", "restitution = 0.8")
GOOD = ["a.csv", "b.csv", "c.csv", "d.csv"]  # d.csv has its own scene, d.toml
CORRUPT = "bad.csv"
BAD_SCENE = "e.csv"  # its e.toml has an unknown key


def make_inputs(folder: Path) -> Path:
    folder.mkdir()
    for seed, name in enumerate(GOOD[:3]):
        write_observations(folder / name, paper_case(300 + seed)[2])
    write_observations(folder / "d.csv", paper_case(303, restitution=0.8)[2])
    (folder / "d.toml").write_text(OWN_SCENE)
    (folder / CORRUPT).write_text("t,x,y,z\n0,1,2,3\n0.1,abc,2,3\n")
    write_observations(folder / BAD_SCENE, paper_case(304)[2])
    (folder / "e.toml").write_text(SCENE + "colour = 1\n")
    (folder / "notes.txt").write_text("not an input\n")
    config = folder.parent / "scene.toml"
    config.write_text(SCENE)
    return config


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One local run with two processes, shared by the tests that only read it."""
    base = tmp_path_factory.mktemp("batch")
    config = make_inputs(base / "in")
    seen = []
    summary = smooth_batch(base / "in", config, MODEL, base / "out", jobs=2,
                           progress=lambda result, done, total: seen.append((result, done, total)))
    return base, config, summary, seen


def summary_rows(out: Path) -> list[dict]:
    return list(csv.DictReader(open(out / "summary.csv")))


def outputs(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.glob("*.est.csv"))}


def copy_run(reference, tmp_path) -> tuple[Path, Path, Path]:
    base, config, _, _ = reference
    shutil.copytree(base / "in", tmp_path / "in")
    shutil.copytree(base / "out", tmp_path / "out")
    shutil.copy(config, tmp_path / "scene.toml")
    return tmp_path / "in", tmp_path / "scene.toml", tmp_path / "out"


def test_every_csv_smoothed_as_smooth_would_and_the_bad_ones_reported(reference, tmp_path):
    base, config, summary, _ = reference
    rows = summary_rows(base / "out")
    assert [r["file"] for r in rows] == sorted(GOOD + [CORRUPT, BAD_SCENE])
    status = {r["file"]: r for r in rows}
    assert {name: status[name]["status"] for name in GOOD} == dict.fromkeys(GOOD, "done")
    assert status[CORRUPT]["status"] == "error"
    assert status[CORRUPT]["error"] == "bad.csv:3: column 'x': 'abc' is not a number"
    assert status[BAD_SCENE]["status"] == "error"
    assert status[BAD_SCENE]["error"].startswith("e.toml: unknown key 'ball.colour'")
    assert set(outputs(base / "out")) == {"a.est.csv", "b.est.csv", "c.est.csv", "d.est.csv"}
    for name in GOOD:  # byte for byte what `fgphys smooth` writes, with the file's own scene
        own = base / "in" / name.replace(".csv", ".toml")
        scene = load_scene(own if own.exists() else config)
        result = smooth(read_observations(base / "in" / name, scene.dim), scene, MODEL,
                        covariances=True)
        write_estimate(tmp_path / name, result)
        stem = name.removesuffix(".csv")
        assert (base / "out" / f"{stem}.est.csv").read_bytes() == (tmp_path / name).read_bytes()
        assert int(status[name]["observations"]) == 30
        assert int(status[name]["inliers"]) == int((result.inlier == 1.0).sum())
        assert float(status[name]["seconds"]) > 0
    assert (summary.count("done"), summary.count("error"), summary.count("skipped")) == (4, 2, 0)


def test_the_files_own_scene_is_the_one_used(reference, tmp_path):
    base, config, _, _ = reference
    (tmp_path / "in").mkdir()
    shutil.copy(base / "in" / "d.csv", tmp_path / "in")
    smooth_batch(tmp_path / "in", config, MODEL, tmp_path / "out", jobs=1)
    shared = (tmp_path / "out" / "d.est.csv").read_bytes()
    assert shared != (base / "out" / "d.est.csv").read_bytes()


def test_progress_reports_each_file_once(reference):
    _, _, summary, seen = reference
    assert sorted(result.file for result, _, _ in seen) == [f.file for f in summary.files]
    assert [done for _, done, _ in seen] == list(range(1, 7))
    assert {total for _, _, total in seen} == {6}


def test_no_partial_or_temporary_files(reference):
    base = reference[0]
    assert not list((base / "out").rglob(".*.tmp"))
    assert not (base / "out" / "bad.est.csv").exists()
    assert not (base / "out" / RECORDS / "bad.json").exists()


def test_a_rerun_skips_complete_outputs_with_the_same_summary(reference, tmp_path):
    source, config, out = copy_run(reference, tmp_path)
    before = summary_rows(out)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*.est.csv")}
    summary = smooth_batch(source, config, MODEL, out, jobs=2)
    after = summary_rows(out)
    assert [r["status"] for r in after] == ["error" if r["status"] == "error" else "skipped"
                                           for r in before]
    for row in before:
        row["status"] = "skipped" if row["status"] == "done" else row["status"]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds" or r["status"] == "skipped"}
                          for r in rows]
    assert strip(after) == strip(before)  # skipped rows keep their counts and their seconds
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.est.csv")} == stamps
    assert summary.count("skipped") == 4


def test_what_changed_is_redone_and_nothing_else(reference, tmp_path):
    source, config, out = copy_run(reference, tmp_path)
    before = outputs(out)
    config.write_text(SCENE + "\n[estimator]\nseed = 1\n")  # every file but d.csv uses it
    write_observations(source / "d.csv", paper_case(305, restitution=0.8)[2])
    summary = smooth_batch(source, config, MODEL, out, jobs=2)
    status = {f.file: f.status for f in summary.files}
    assert status == {"a.csv": "done", "b.csv": "done", "c.csv": "done", "d.csv": "done",
                      CORRUPT: "error", BAD_SCENE: "error"}
    assert outputs(out)["d.est.csv"] != before["d.est.csv"]
    (source / "d.toml").write_text(OWN_SCENE + "\n")  # its own scene, changed in bytes only
    status = {f.file: f.status for f in smooth_batch(source, config, MODEL, out, jobs=1).files}
    assert status["d.csv"] == "done" and status["a.csv"] == "skipped"
    status = {f.file: f.status for f in smooth_batch(source, config, "cv", out, jobs=2).files}
    assert [status[name] for name in GOOD] == ["done"] * 4


def test_a_tampered_or_unrecorded_output_is_redone(reference, tmp_path):
    source, config, out = copy_run(reference, tmp_path)
    good = (out / "a.est.csv").read_bytes()
    (out / "a.est.csv").write_bytes(good[:100])  # e.g. cut short by another program
    (out / RECORDS / "b.json").unlink()
    status = {f.file: f.status for f in smooth_batch(source, config, MODEL, out, jobs=1).files}
    assert status["a.csv"] == status["b.csv"] == "done" and status["c.csv"] == "skipped"
    assert (out / "a.est.csv").read_bytes() == good


def test_a_run_stopped_between_output_and_record_is_not_taken_as_complete(
        reference, tmp_path, monkeypatch):
    base, config, _, _ = reference
    (tmp_path / "in").mkdir()
    shutil.copy(base / "in" / "a.csv", tmp_path / "in")
    out = tmp_path / "out"
    real = batch.write_text_atomic

    def stop_at_the_record(path, text):
        if Path(path).parent.name == RECORDS:
            raise KeyboardInterrupt
        real(path, text)

    monkeypatch.setattr(batch, "write_text_atomic", stop_at_the_record)
    with pytest.raises(KeyboardInterrupt):
        smooth_batch(tmp_path / "in", config, MODEL, out, jobs=1)
    assert (out / "a.est.csv").exists() and not (out / "summary.csv").exists()
    monkeypatch.setattr(batch, "write_text_atomic", real)
    summary = smooth_batch(tmp_path / "in", config, MODEL, out, jobs=1)
    assert [f.status for f in summary.files] == ["done"]


def test_an_input_turned_bad_loses_its_old_estimate(reference, tmp_path):
    source, config, out = copy_run(reference, tmp_path)
    (source / "a.csv").write_text("t,x,y,z\n")
    summary = smooth_batch(source, config, MODEL, out, jobs=1)
    assert summary.files[0].status == "error" and "no data rows" in summary.files[0].error
    assert not (out / "a.est.csv").exists() and not (out / RECORDS / "a.json").exists()


def crash_on_purpose(task: Task):
    if task.file == "crash.csv":
        os._exit(3)  # as a segfault in native code would: the process is simply gone
    return solve(task)


@pytest.mark.slow
def test_a_worker_process_that_dies_costs_only_its_file(reference, tmp_path):
    base, config, _, _ = reference
    raw = (base / "in" / "a.csv").read_bytes()
    tasks = [Task(name, raw, "scene.toml", config.read_bytes(), "none", "")
             for name in ("a.csv", "crash.csv", "b.csv", "c.csv", "d.csv")]
    outcomes = {}
    batch._run_local(tasks, lambda task, outcome: outcomes.setdefault(task.file, outcome),
                     jobs=2, work=crash_on_purpose)
    assert sorted(outcomes) == sorted(t.file for t in tasks)
    assert "died" in outcomes["crash.csv"].error
    assert all(not outcomes[name].error and outcomes[name].estimate
               for name in ("a.csv", "b.csv", "c.csv", "d.csv"))


def test_any_other_failure_in_a_worker_is_one_line_for_its_file():
    outcome = solve(Task("x.csv", None, "scene.toml", SCENE.encode(), MODEL, ""))
    assert outcome.error.startswith("x.csv: internal error: TypeError")
    assert "\n" not in outcome.error and not outcome.estimate


def test_a_worker_on_other_code_is_not_trusted(reference, tmp_path, monkeypatch):
    base, config, _, _ = reference
    (tmp_path / "in").mkdir()
    shutil.copy(base / "in" / "a.csv", tmp_path / "in")
    monkeypatch.setattr(batch, "code_digest", lambda: "another version")  # this process only
    summary = smooth_batch(tmp_path / "in", config, MODEL, tmp_path / "out", jobs=1)
    assert summary.files[0].status == "error" and "other fgphys code" in summary.files[0].error
    assert not (tmp_path / "out" / "a.est.csv").exists()


@pytest.mark.slow
def test_a_dask_cluster_gives_the_same_bytes(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    base, config, local, _ = reference
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  host="127.0.0.1", dashboard_address=":0") as cluster:
        summary = smooth_batch(base / "in", config, MODEL, tmp_path / "out",
                               scheduler=cluster.scheduler_address)
    assert outputs(tmp_path / "out") == outputs(base / "out")
    assert [(f.file, f.status, f.error) for f in summary.files] == \
        [(f.file, f.status, f.error) for f in local.files]
    assert "Dask" in summary.workers


def run_cli(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "fgphys", "smooth-batch", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=300)


def test_cli_exit_1_when_a_file_failed_0_when_none(reference, tmp_path):
    base, config, _, _ = reference
    done = run_cli(base / "in", "--config", config, "--model", MODEL, "--out-dir",
                   tmp_path / "out", "--jobs", "1")
    assert done.returncode == 1, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert "6 files" in last and "4 done" in last and "2 failed" in last and "files/s" in last
    assert outputs(tmp_path / "out") == outputs(base / "out")
    (tmp_path / "fine").mkdir()
    shutil.copy(base / "in" / "a.csv", tmp_path / "fine")
    done = run_cli(tmp_path / "fine", "--config", config, "--model", MODEL, "--out-dir",
                   tmp_path / "out2")
    assert done.returncode == 0, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr


@pytest.mark.parametrize("args, message", [
    (["missing", "--jobs", "1"], "missing: no such folder"),
    (["empty", "--jobs", "1"], "empty: no *.csv files in the folder"),
    (["in", "--jobs", "0"], "--jobs: 0 is not a number of processes"),
    (["in", "--jobs", "two"], "invalid int value: 'two'"),
    (["in", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    (["in", "--scheduler", "localhost"], "'localhost' is not an address tcp://HOST:PORT"),
    (["in", "--config", "nope.toml"], "nope.toml: no such file"),
    (["in", "--config", "broken.toml"], "broken.toml: malformed TOML"),
    (["in", "--model", "kalman"], "unknown model 'kalman'"),
    (["in", "--out-dir", "in"], "--out-dir must differ from INPUT_DIR"),
], ids=["no-dir", "no-csv", "jobs-0", "jobs-text", "both", "bad-address", "no-config",
        "bad-config", "bad-model", "out-is-in"])
def test_cli_bad_batch_exit_2_with_one_line_and_no_output(reference, tmp_path, monkeypatch,
                                                           capsys, args, message):
    base, config, _, _ = reference
    monkeypatch.chdir(tmp_path)
    shutil.copytree(base / "in", "in")
    Path("empty").mkdir()
    Path("broken.toml").write_text("[world\n")
    options = {"--config": str(config), "--model": MODEL, "--out-dir": "out"}
    for flag in ("--config", "--model", "--out-dir"):
        if flag in args:
            options[flag] = args[args.index(flag) + 1]
            args = args[:args.index(flag)] + args[args.index(flag) + 2:]
    argv = ["smooth-batch", *args, *(x for pair in options.items() for x in pair)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not Path("out").exists()


@pytest.mark.slow
def test_cli_unreachable_scheduler_exit_2_quickly(reference, tmp_path):
    import socket

    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    base, config, _, _ = reference
    done = run_cli(base / "in", "--config", config, "--model", MODEL, "--out-dir",
                   tmp_path / "out", "--scheduler", f"tcp://127.0.0.1:{port}")
    assert done.returncode == 2
    assert "cannot reach a Dask scheduler" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


def test_cli_scheduler_without_dask_installed(reference, tmp_path, monkeypatch, capsys):
    base, config, _, _ = reference
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    assert main(["smooth-batch", str(base / "in"), "--config", str(config), "--model", MODEL,
                 "--out-dir", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "pip install 'fgphys[cluster]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()

"""The README's Python example runs as written and prints what the README shows."""

import contextlib
import io
import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_streaming_example_runs_and_prints_what_the_readme_says():
    text = (ROOT / "README.md").read_text()
    code, shown = re.search(r"```python\n(.*?)```\n\nprints\n\n```\n(.*?)```", text, re.S).groups()
    out = io.StringIO()
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    assert out.getvalue() == shown


def _check_worked_example(tmp_path, sed: str, argv: list[str], summary: str):
    """The README's `$ sed -n '<sed>' est.csv` block and summary line are what the command
    prints today."""
    import subprocess
    import sys

    text = (ROOT / "README.md").read_text()
    block = re.search(r"\$ sed -n '" + re.escape(sed) + r"' est.csv\n(.*?)```", text, re.S).group(1)
    out = tmp_path / "est.csv"
    done = subprocess.run([sys.executable, "-m", "fgphys", *argv, "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    wanted = []
    for part in sed.replace("p", "").split(";"):
        first, last = (int(n) for n in part.split(","))
        wanted += lines[first - 1:last]
    assert block.splitlines() == wanted
    assert re.search(r"(" + re.escape(summary) + r".*) -> est.csv", text).group(1) in done.stderr


def test_worked_smooth_example_output_is_real(tmp_path):
    _check_worked_example(tmp_path, "1,2p;11,15p",
                          ["smooth", "examples/throw3d.csv", "--config", "examples/throw3d.toml",
                           "--model", "bounce-global"], "bounce-global: 30 times")


def test_worked_track_example_output_is_real(tmp_path):
    _check_worked_example(tmp_path, "1,2p;40,43p",
                          ["track", "examples/bounce2d.mp4", "--config", "examples/bounce2d.toml",
                           "--model", "bounce-local"], "bounce-local: 60 frames")


def test_worked_bullet_example_summary_is_real(tmp_path):
    import subprocess
    import sys

    text = (ROOT / "README.md").read_text()
    summary = re.search(r"(bullet-global: 30 times.*) -> est-bullet.csv", text).group(1)
    done = subprocess.run([sys.executable, "-m", "fgphys", "smooth", "examples/throw3d.csv",
                           "--config", "examples/throw3d.toml", "--model", "bullet-global",
                           "--out", str(tmp_path / "est-bullet.csv")], cwd=ROOT,
                          capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    assert summary in done.stderr


def test_worked_pose_example_output_is_real(tmp_path):
    _check_worked_example(tmp_path, "1,2p;14,16p",
                          ["smooth", "examples/spin3d.csv", "--config", "examples/throw3d.toml",
                           "--model", "bounce-global"], "bounce-global: 60 times")

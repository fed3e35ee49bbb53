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


def test_worked_smooth_example_output_is_real(tmp_path):
    import subprocess
    import sys

    text = (ROOT / "README.md").read_text()
    block = re.search(r"\$ sed -n '1,2p;11,15p' est.csv\n(.*?)```", text, re.S).group(1)
    out = tmp_path / "est.csv"
    done = subprocess.run([sys.executable, "-m", "fgphys", "smooth", "examples/throw3d.csv",
                           "--config", "examples/throw3d.toml", "--model", "bounce-global",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    assert block.splitlines() == lines[0:2] + lines[10:15]
    summary = re.search(r"(bounce-global: 30 times.*) -> est.csv", text).group(1)
    assert summary in done.stderr


def test_worked_track_example_output_is_real(tmp_path):
    import subprocess
    import sys

    text = (ROOT / "README.md").read_text()
    block = re.search(r"\$ sed -n '1,2p;40,43p' est.csv\n(.*?)```", text, re.S).group(1)
    out = tmp_path / "est.csv"
    done = subprocess.run([sys.executable, "-m", "fgphys", "track", "examples/bounce2d.mp4",
                           "--config", "examples/bounce2d.toml", "--model", "bounce-local",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    assert block.splitlines() == lines[0:2] + lines[39:43]
    summary = re.search(r"(bounce-local: 60 frames.*) -> est.csv", text).group(1)
    assert summary in done.stderr

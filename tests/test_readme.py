"""The README's examples (and docs/usage.md's pose example) run as written and print what
they show, number by number:
the same words, whole numbers equal, and every other number within a micro-unit (of a
metre, a pixel, a second) or one unit of the last digit the README prints (both sides are
rounded), whichever is larger.
The estimates are centimetres to millimetres uncertain; the last digits of a solver's
output move between machines (BLAS kernels, CPUs), six orders of magnitude below that."""

import contextlib
import io
import math
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
TOLERANCE = 1e-6  # absolute and relative


def _printed_step(text: str) -> float:
    """The unit of the last digit `text` shows."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return 10.0 ** (-decimals + (int(exponent) if exponent else 0))


def assert_same_numbers(shown: str, actual: str) -> None:
    words = lambda text: NUMBER.split(text)
    assert words(shown) == words(actual), f"\n{shown}\n!=\n{actual}"
    for s, a in zip(NUMBER.findall(shown), NUMBER.findall(actual)):
        if re.fullmatch(r"[-+]?\d+", s):
            assert s == a, f"{s} != {a} in\n{actual}"
            continue
        s_value, a_value = float(s), float(a)
        allowed = max(TOLERANCE, TOLERANCE * abs(s_value), _printed_step(s))
        assert math.isclose(s_value, a_value, rel_tol=0.0, abs_tol=allowed), \
            f"{s} != {a} (allowed {allowed:g}) in\n{actual}"


def _run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fgphys", *argv], cwd=ROOT, capture_output=True,
                          text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _readme() -> str:
    return (ROOT / "README.md").read_text()


def test_numbers_are_compared_with_a_tolerance_and_nothing_else():
    assert_same_numbers("x 0.0880 m, 24 of 27", "x 0.08805 m, 24 of 27")
    for shown, actual in (("x 0.0880 m", "x 0.0900 m"), ("24 of 27", "24 of 28"),
                          ("sigma 1.5", "sigma 1.5 m"), ("1.0000001,2", "1.0000021,2")):
        try:
            assert_same_numbers(shown, actual)
        except AssertionError:
            continue
        raise AssertionError(f"{shown!r} passed for {actual!r}")


def _check_python_example(first_line: str) -> None:
    """The README's ```python block that begins with `first_line` prints what follows it."""
    code, shown = re.search(r"```python\n(" + re.escape(first_line) + r".*?)```\n\nprints\n\n"
                            r"```\n(.*?)```", _readme(), re.S).groups()
    out = io.StringIO()
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    assert_same_numbers(shown, out.getvalue())


def test_streaming_example_runs_and_prints_what_the_readme_says():
    _check_python_example("from fgphys import FixedLagSmoother")


def test_python_smooth_example_runs_and_prints_what_the_readme_says():
    _check_python_example("from fgphys import load_scene")


def _check_worked_example(tmp_path, sed: str, argv: list[str], summary: str,
                          doc: str = "README.md"):
    """The `$ sed -n '<sed>' est.csv` block and summary line of the README (or `doc`) are
    what the command prints today."""
    text = (ROOT / doc).read_text()
    block = re.search(r"\$ sed -n '" + re.escape(sed) + r"' est.csv\n(.*?)```", text, re.S).group(1)
    out = tmp_path / "est.csv"
    done = _run(*argv, "--out", str(out))
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    wanted = []
    for part in sed.replace("p", "").split(";"):
        first, last = (int(n) for n in part.split(","))
        wanted += lines[first - 1:last]
    assert_same_numbers(block, "\n".join(wanted) + "\n")
    shown = re.search(r"(" + re.escape(summary) + r".*) -> est.csv", text).group(1)
    printed = re.search(r"(" + re.escape(summary) + r".*) -> ", done.stderr).group(1)
    assert_same_numbers(shown, printed)


def test_worked_smooth_example_output_is_real(tmp_path):
    _check_worked_example(tmp_path, "1,2p;13,14p",
                          ["smooth", "examples/throw3d.csv", "--config", "examples/throw3d.toml",
                           "--model", "bounce-global"], "bounce-global: 30 times")


def test_worked_track_example_output_is_real(tmp_path):
    _check_worked_example(tmp_path, "1,2p;40,43p",
                          ["track", "examples/bounce2d.mp4", "--config", "examples/bounce2d.toml",
                           "--model", "bounce-local"], "bounce-local: 60 frames", "docs/usage.md")


def test_worked_bullet_example_summary_is_real(tmp_path):
    shown = re.search(r"(bullet-global: 30 times.*) -> est-bullet.csv", _readme()).group(1)
    done = _run("smooth", "examples/throw3d.csv", "--config", "examples/throw3d.toml", "--model",
                "bullet-global", "--out", str(tmp_path / "est-bullet.csv"))
    assert done.returncode == 0, done.stderr
    assert_same_numbers(shown, re.search(r"(bullet-global: 30 times.*) -> ", done.stderr).group(1))


def test_worked_pose_example_output_is_real(tmp_path):
    _check_worked_example(tmp_path, "1,2p;14,16p",
                          ["smooth", "examples/spin3d.csv", "--config", "examples/throw3d.toml",
                           "--model", "bounce-global"], "bounce-global: 60 times", "docs/usage.md")


def test_worked_camera_example_output_is_real(tmp_path):
    """The monocular example: what smooth prints (the estimated parameters and its summary)
    and the score against the rig's measurement."""
    block = re.search(r"(\$ \.venv/bin/fgphys smooth examples/tt3d-side-001\.csv.*?)```",
                      _readme(), re.S).group(1)
    shown_smooth = block.split("--out est.csv\n", 1)[1].split("$ ", 1)[0]
    shown_score = block.split("truth.csv\n", 1)[1]
    done = _run("smooth", "examples/tt3d-side-001.csv", "--config", "examples/tt3d-side.toml",
                "--model", "bounce-global", "--out", str(tmp_path / "est.csv"))
    assert done.returncode == 0, done.stderr
    assert_same_numbers(shown_smooth, done.stderr.replace(str(tmp_path / "est.csv"), "est.csv"))
    scored = _run("score", str(tmp_path / "est.csv"), "examples/tt3d-side-001.truth.csv")
    assert scored.returncode == 0, scored.stderr
    assert_same_numbers(shown_score, scored.stdout.replace(str(tmp_path / "est.csv"), "est.csv"))

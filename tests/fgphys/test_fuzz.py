"""A bounded, seeded fuzz run of the CLI: malformed observation and scene files made by
mutating good ones. Every run ends in exit 0 (with its output) or exit 2 with one line on
stderr and no output file; nothing else, never a traceback."""

import io
import random
from contextlib import redirect_stderr, redirect_stdout

import pytest

from fgphys.cli import main

GOOD_CSV = "t,x,y,z\n" + "".join(
    f"{k / 10},{0.2 * k},{0.1 * k},{3 + 2 * k / 10 - 4.9 * (k / 10) ** 2}\n" for k in range(12))
GOOD_TOML = "[world]\ngravity = [0.0, 0.0, -9.81]\nfloor_height = 0.0\n[ball]\nradius = 0.5\n"
JUNK = ["", ",", "nan", "inf", "-1", "1e999", "abc", "\x00", '"', "[", "]", "=", "\n", "t",
        "z", "score", "1.5", "0", "-0.0", "\ufeff", "#", "  ", "\xff\xfe"]


def mutate(text: str, rng: random.Random) -> str:
    chars = list(text)
    for _ in range(rng.randint(1, 4)):
        op = rng.random()
        at = rng.randrange(len(chars) + 1)
        if op < 0.4 and chars:
            start = at % len(chars)
            del chars[start:start + rng.randint(1, 8)]
        elif op < 0.8:
            chars[at:at] = rng.choice(JUNK)
        elif chars:
            i, j = sorted(rng.randrange(len(chars)) for _ in range(2))
            chars[i:j] = chars[i:j][::-1]
    return "".join(chars)


@pytest.mark.parametrize("seed", range(6))
def test_cli_on_mutated_files(tmp_path, seed):
    rng = random.Random(seed)
    for case in range(25):
        csv_text = mutate(GOOD_CSV, rng) if rng.random() < 0.7 else GOOD_CSV
        toml_text = mutate(GOOD_TOML, rng) if rng.random() < 0.5 else GOOD_TOML
        obs = tmp_path / f"o{case}.csv"
        scene = tmp_path / f"s{case}.toml"
        out = tmp_path / f"e{case}.csv"
        obs.write_bytes(csv_text.encode("utf-8", "surrogatepass"))
        scene.write_bytes(toml_text.encode("utf-8", "surrogatepass"))
        command = rng.choice(["smooth", "stream"])
        model = rng.choice(["cv", "bounce-local", "bounce-global", "none", "cd"])
        args = [command, str(obs), "--config", str(scene), "--model", model, "--out", str(out)]
        if command == "stream":
            args += ["--lag", "0.5"]
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = main(args)
        message = err.getvalue().strip()
        assert code in (0, 2), (args, message)
        assert "Traceback" not in message
        if code == 2:
            assert len(message.splitlines()) == 1, message
            assert not out.exists()
        else:
            assert out.exists()


def _spin_quaternion(k: int) -> str:
    import math

    half = 0.5 * 2.0 * math.pi * 1.5 * k / 10  # 1.5 turns/s about z
    return f"{math.cos(half)},0,0,{math.sin(half)}"


GOOD_POSE_CSV = "t,x,y,z,qw,qx,qy,qz\n" + "".join(
    f"{k / 10},{0.2 * k},{0.1 * k},{5 + 2 * k / 10 - 4.905 * (k / 10) ** 2},{_spin_quaternion(k)}\n"
    for k in range(12))


def mutate_fields(text: str, rng: random.Random) -> str:
    """Field by field, mostly in the orientation columns: junk, zeros, tiny or huge
    numbers, random (outlier) components, empty fields."""
    lines = [line.split(",") for line in text.splitlines()]
    for _ in range(rng.randint(1, 5)):
        row = lines[rng.randrange(1, len(lines))]
        column = rng.randrange(4, 8) if rng.random() < 0.8 else rng.randrange(8)
        numbers = ["0", "1e-300", "1e300", "-5", repr(rng.uniform(-1, 1))]
        row[column] = rng.choice(JUNK) if rng.random() < 0.3 else rng.choice(numbers)
    return "\n".join(",".join(row) for row in lines) + "\n"


@pytest.mark.parametrize("seed", range(3))
def test_cli_on_mutated_pose_files(tmp_path, seed):
    """The same contract for poses: mutated quaternion columns and rows."""
    rng = random.Random(1000 + seed)
    (tmp_path / "s.toml").write_text(GOOD_TOML)
    for case in range(25):
        obs = tmp_path / f"o{case}.csv"
        out = tmp_path / f"e{case}.csv"
        text = mutate_fields(GOOD_POSE_CSV, rng) if rng.random() < 0.8 else mutate(GOOD_POSE_CSV, rng)
        obs.write_bytes(text.encode("utf-8", "surrogatepass"))
        model = rng.choice(["cv", "bounce-global", "none"])
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = main(["smooth", str(obs), "--config", str(tmp_path / "s.toml"), "--model",
                         model, "--out", str(out)])
        message = err.getvalue().strip()
        assert code in (0, 2), message
        assert "Traceback" not in message
        assert (code == 0) == out.exists()
        if code == 2:
            assert len(message.splitlines()) == 1, message

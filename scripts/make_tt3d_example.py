"""The README's monocular example from TT3D's benchmark (MIT licence, see
examples/tt3d-LICENSE): flight 001 as the side camera saw it, `t,u,v` only, its camera and
ball as a scene, and the rig's 3D measurement at the same times as the truth to score
against.

    PYTHONPATH=. python scripts/make_tt3d_example.py
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "real" / "tt3d"
sys.path.insert(0, str(ROOT / "scripts"))
from evaluate_tt3d import BALL, ESTIMATE, PRIOR_SIGMA  # noqa: E402  as the benchmark runs


def main() -> int:
    rows = list(csv.DictReader(open(DATA / "side" / "001.csv")))
    with open(ROOT / "examples" / "tt3d-side-001.csv", "w") as out:
        out.write("t,u,v\n" + "".join(f"{r['Timestamp']},{r['u']},{r['v']}\n" for r in rows))
    with open(ROOT / "examples" / "tt3d-side-001.truth.csv", "w") as out:
        out.write("t,x,y,z\n" + "".join(f"{r['Timestamp']},{r['X']},{r['Y']},{r['Z']}\n"
                                        for r in rows))
    camera = dict(line.split(": ", 1) for line in (DATA / "side.yaml").read_text().splitlines())
    ball = "\n".join(f"{key} = {value!r}" for key, value in BALL.items())
    (ROOT / "examples" / "tt3d-side.toml").write_text(f"""\
# TT3D's side camera over a table-tennis table (the table's top is z = 0, the origin at its
# centre, y along it) and a 40 mm ball; see scripts/make_tt3d_example.py
[world]
gravity = [0.0, 0.0, -9.81]
floor_height = 0.0

[ball]
{ball}

[camera]
kind = "pinhole"
image_size = [{camera['w']}, {camera['h']}]
f_px = {camera['f']}
rvec = {camera['rvec']}
tvec = {camera['tvec']}
fps = 25.0

[estimator]                   # per flight: this table's restitution, this ball's Magnus lift
estimate = {json.dumps(list(("spin",) + ESTIMATE))}
prior_sigma = {{ {", ".join(f"{k} = {v}" for k, v in PRIOR_SIGMA)} }}
""")
    (ROOT / "examples" / "tt3d-LICENSE").write_text(
        "examples/tt3d-*: flight 001 of TT3D's evaluation data (cogsys-tuebingen/tt3d,\n"
        "commit f079b79), under its licence:\n\n" + (DATA / "README.md").read_text()
        .split("## Licence", 1)[1].strip() + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

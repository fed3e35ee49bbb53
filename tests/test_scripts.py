"""Every script in scripts/ imports against the package as it is (a moved or renamed name
breaks a study only when it is run, often minutes in) and has a main() behind
`if __name__ == "__main__"`; a study that plots checks for matplotlib before it starts."""

from pathlib import Path

import pytest

from tests.fgphys.helpers import load_script

SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "scripts").glob("*.py"))


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_script_imports_and_has_a_main(path, monkeypatch):
    module = load_script(path, monkeypatch)
    assert callable(getattr(module, "main", None))
    assert 'if __name__ == "__main__":' in path.read_text()


@pytest.mark.parametrize("name", ["reproduce_2d", "reproduce_3d"])
def test_a_plotting_study_without_matplotlib_stops_at_once(name, monkeypatch, capsys):
    import fgphys.extras

    monkeypatch.setattr(fgphys.extras, "missing", lambda extra: ("matplotlib",))
    module = load_script(SCRIPTS[[p.stem for p in SCRIPTS].index(name)], monkeypatch)
    with pytest.raises(SystemExit) as stopped:
        module.main(["--out", "/nonexistent/never-written"])
    assert stopped.value.code == 2
    assert "pip install 'fgphys[figures]'" in capsys.readouterr().err

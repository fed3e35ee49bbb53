"""The folder tree is the architecture (docs/design.md): `factors` imports no `fgphys`;
within fgphys each package imports only the layers below it; nothing imports `scripts`;
no module imports another's private names; there is no import cycle; and every module the
installed package imports is a declared dependency (or, imported where it is used, one of
the named extras), so that a plain `pip install .` runs."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from pathlib import Path

import pytest

from fgphys.extras import EXTRAS

ROOT = Path(__file__).resolve().parents[1]
# what each part of the package may import, besides itself, the standard library and
# third-party modules: the layers below it
LAYERS = {
    "factors": set(),
    "fgphys.errors": set(),
    "fgphys.io": {"fgphys.errors"},
    "fgphys.associate": set(),
    "fgphys.estimate": {"fgphys.errors", "fgphys.io", "fgphys.associate", "factors"},
    "fgphys.video": {"fgphys.errors", "fgphys.io", "fgphys.associate", "fgphys.estimate",
                     "factors"},
    "fgphys.study": {"fgphys.errors", "fgphys.io", "fgphys.associate", "fgphys.estimate",
                     "fgphys.video", "factors"},
}
FRONT = {"fgphys.errors", "fgphys.io", "fgphys.associate", "fgphys.estimate", "fgphys.video",
         "fgphys.study",
         "fgphys.extras", "fgphys.progress", "fgphys.rerun_log", "fgphys.demo", "fgphys.stream",
         "fgphys.score", "fgphys.batch", "fgphys.cli", "fgphys", "factors"}
# distributions whose import name differs from their name on PyPI
IMPORT_NAMES = {"opencv_python_headless": "cv2", "rerun_sdk": "rerun"}
# what the declared dependencies bring with them and the package uses directly
TRANSITIVE = {"pyarrow"}  # rerun-sdk's: how a .rrd is read back (fgphys.io.inspect_log)


def _modules():
    for top in ("fgphys", "factors"):
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield name, path


def _imports(path: Path):
    """(module imported, names taken from it, whether at module level) for every import
    that runs (not those under `if TYPE_CHECKING:`, which only annotations read)."""
    tree = ast.parse(path.read_text())
    top_level = {id(node) for node in tree.body}
    for node in _walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, (), id(node) in top_level
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, tuple(a.name for a in node.names), id(node) in top_level


def _walk(node):
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and isinstance(child.test, ast.Name) \
                and child.test.id == "TYPE_CHECKING":
            continue
        yield child
        yield from _walk(child)


def _ours(module: str) -> bool:
    return module.split(".")[0] in ("fgphys", "factors", "scripts", "tests")


def _part(module: str) -> str:
    """The layer a module of ours belongs to: its package, or the module at the front."""
    parts = module.split(".")
    if parts[0] == "factors":
        return "factors"
    return ".".join(parts[:2]) if len(parts) > 1 else "fgphys"


def _resolved(module: str, names) -> list[str]:
    """`from fgphys import io` imports the module fgphys.io: what a name stands for."""
    subs = [f"{module}.{n}" for n in names if (ROOT / Path(*f"{module}.{n}".split("."))).is_dir()
            or (ROOT / Path(*f"{module}.{n}".split("."))).with_suffix(".py").is_file()]
    return subs or [module]


def test_each_layer_imports_only_the_layers_below_it():
    wrong = []
    for name, path in _modules():
        part = _part(name)
        allowed = LAYERS.get(part, FRONT) | {part}
        for module, names, _ in _imports(path):
            if not _ours(module):
                continue
            for target in _resolved(module, names):
                if target.split(".")[0] in ("scripts", "tests") or _part(target) not in allowed:
                    wrong.append(f"{name} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_no_module_imports_another_modules_private_names():
    wrong = [f"{name}: from {module} import {n}"
             for name, path in _modules() for module, names, _ in _imports(path)
             if _ours(module) and module != name
             for n in names if n.startswith("_") and not n.startswith("__")]
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle():
    graph = {name: set() for name, _ in _modules()}
    for name, path in _modules():
        for module, names, _ in _imports(path):
            for target in _resolved(module, names):
                if target in graph and target != name:
                    graph[name].add(target)
    state = {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_every_import_of_the_installed_package_is_declared():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0].lower().replace("-", "_")
                for d in project["dependencies"]}
    declared = {IMPORT_NAMES.get(d, d) for d in declared} | TRANSITIVE
    optional = {m for modules in EXTRAS.values() for m in modules}
    stdlib = set(sys.stdlib_module_names)
    undeclared = []
    for name, path in _modules():
        for module, _, top_level in _imports(path):
            root = module.split(".")[0]
            if _ours(module) or root in stdlib or root in declared:
                continue
            # an extra's module, imported where it is used (behind fgphys.extras' check)
            if root in optional and not top_level:
                continue
            undeclared.append(f"{name}: {module}")
    assert not undeclared, "\n".join(undeclared)


def test_every_extra_is_one_of_pyprojects():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) <= set(extras)

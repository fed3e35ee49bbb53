"""The optional needs of fgphys, by the name of the extra that installs them (`pip install
'fgphys[figures]'`), and a check to make before the work that needs one starts: a plot or
a study must not compute for minutes and then die on an import."""

from __future__ import annotations

import importlib.util

from fgphys.errors import InputError

EXTRAS = {
    "figures": ("matplotlib",),  # plots: fgphys score --plot, the reproduction scripts
    "cluster": ("distributed",),  # smooth-batch --scheduler: a Dask cluster
    "study": ("filterpy", "stonesoup"),  # the studies' peers: evaluate_stream.py, evaluate_juggling.py
}


def missing(extra: str) -> tuple[str, ...]:
    """The modules of `extra` that cannot be imported here."""
    return tuple(m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None)


def require(extra: str, what: str) -> None:
    """InputError naming the extra to install where `what` (e.g. "--plot") cannot run."""
    absent = missing(extra)
    if absent:
        raise InputError(f"{what} needs {', '.join(absent)}: pip install 'fgphys[{extra}]'")


def require_for_script(extra: str, script: str) -> None:
    """For a script's main(): the same check, as one line on stderr and exit status 2."""
    import sys

    try:
        require(extra, script)
    except InputError as exc:
        print(f"{script}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None

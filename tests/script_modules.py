"""Load the repo's scripts (``benchmarks/*.py``, ``train.py``, ``evolve.py``, ``evaluate.py``) as
modules in the tests."""

import importlib.util
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"


def load(path: str):
    """The script at ``path`` (relative to the repo root) as a fresh module. ``benchmarks/`` is
    put on ``sys.path`` first: its scripts import their siblings (``sac_run``, ``trace_split``)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    file = ROOT / path
    spec = importlib.util.spec_from_file_location(file.stem, file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

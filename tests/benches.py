"""Load a bench/ script as a module (bench/ is not a package), for the tests that run one."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

__all__ = ["load_bench"]


def load_bench(name: str) -> ModuleType:
    """``bench/NAME.py`` imported under the name ``bench_NAME``."""
    path = Path(__file__).resolve().parents[1] / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

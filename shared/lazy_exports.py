"""A package that re-exports its submodules' names without importing them at once.

``from package.sub import *`` in a package ``__init__`` imports every submodule,
and with them numpy, rich or matplotlib, whenever anything inside the package is
imported (``gcs --help`` paid for the telemetry screen because the link needs the
tlog writer). :func:`reexport` gives the package a module ``__getattr__``
(PEP 562) instead: the first name asked for that the package does not have imports
the submodules in order and re-exports their ``__all__``, exactly as the star
imports did, so ``package.name`` and ``from package import name`` work as before.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence

__all__ = ["reexport"]


def reexport(package: str, submodules: Sequence[str]) -> tuple[Callable, Callable]:
    """Module ``__getattr__`` and ``__dir__`` for ``package`` re-exporting ``submodules``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    submodules : sequence of str
        Submodule names, imported in this order; later ones win a clash, as star
        imports in that order would.

    Returns
    -------
    (__getattr__, __dir__) : the two module-level functions to assign.
    """
    names: dict[str, str] = {}  # exported name -> submodule

    def load() -> None:
        if names:
            return
        for sub in submodules:
            module = importlib.import_module(f"{package}.{sub}")
            for name in getattr(module, "__all__", ()):
                names[name] = sub

    def getattr_(name: str):
        if name.startswith("__") and name != "__all__":
            raise AttributeError(name)
        if name in submodules:
            return importlib.import_module(f"{package}.{name}")
        load()
        if name == "__all__":
            return list(names)
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(sys.modules[f"{package}.{names[name]}"], name)
        setattr(sys.modules[package], name, value)  # next time a plain attribute
        return value

    def dir_() -> list[str]:
        load()
        return sorted(set(vars(sys.modules[package])) | set(names) | set(submodules))

    return getattr_, dir_

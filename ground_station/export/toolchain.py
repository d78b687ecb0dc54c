"""The system C compiler, for building an export: flags, the ctypes library, checks.

:data:`CFLAGS` are the flags the export promises to pass (C99, every warning an
error, pedantic). :func:`build_library` compiles an export's ``ctl_fx.c`` with
the driver (``ctl_fx_driver.c``, test and bench entry points) into a shared
library for :mod:`ground_station.export.driver`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

__all__ = ["CFLAGS", "DRIVER_C", "CompileError", "find_cc", "run_cc", "build_library"]

#: the flags an export compiles cleanly with
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
#: the ctypes driver's source
DRIVER_C = Path(__file__).with_name("ctl_fx_driver.c")


class CompileError(RuntimeError):
    """The C compiler refused a file (the message holds its command and output)."""


def find_cc() -> str | None:
    """``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH; None when there is none."""
    env = os.environ.get("CC")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


def run_cc(args: list[str], cc: str | None = None, cwd: str | Path | None = None) -> str:
    """Run the compiler with ``args``; its stdout, or :class:`CompileError` with its output."""
    cc = cc or find_cc()
    if cc is None:
        raise CompileError("no C compiler: set CC or install cc/gcc/clang")
    cmd = [cc, *args]
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc.stdout


def build_library(export_dir: str | Path, out: str | Path | None = None,
                  cc: str | None = None, extra: tuple[str, ...] = ()) -> Path:
    """Compile ``export_dir/ctl_fx.c`` and the driver into a shared library; its path.

    The default name carries a digest of the sources and flags: a process cannot load
    two different libraries under one path (the loader hands back the first).
    """
    d = Path(export_dir)
    digest = hashlib.sha256()
    for part in (d / "ctl_fx.h", d / "ctl_fx.c", DRIVER_C):
        digest.update(part.read_bytes())
    digest.update(" ".join(extra).encode())
    lib = Path(out) if out else d / f"libctl_fx_{digest.hexdigest()[:16]}.so"
    run_cc([*CFLAGS, *extra, "-fPIC", "-shared", "-I", str(d), "-o", str(lib),
            str(d / "ctl_fx.c"), str(DRIVER_C)], cc)
    return lib

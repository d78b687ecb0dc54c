"""``gcs`` starts without the computing libraries: --help and a parameter read stay instant.

Each check runs in a fresh interpreter (a subprocess) and reads its ``sys.modules``
at exit, so what an earlier test imported cannot hide an import.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ground_station.cli import COMMANDS

#: what a command that only talks or prints must not load (numba alone was 270 ms)
HEAVY = ("numba", "scipy", "matplotlib", "numpy", "pywt")

_PROBE = """
import atexit, json, sys
def _report():
    sys.stderr.write("MODULES " + json.dumps(sorted(
        m for m in {heavy!r} if m in sys.modules)) + "\\n")
atexit.register(_report)
from ground_station.cli import main
sys.exit(main({argv!r}))
"""


def _loaded(argv: list[str]) -> tuple[list[str], subprocess.CompletedProcess]:
    """The heavy modules loaded by ``gcs ARGV`` in a fresh process, and the run."""
    code = _PROBE.format(heavy=HEAVY, argv=argv)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("MODULES ")]
    assert lines, f"no module report; stderr: {done.stderr[-2000:]}"
    return json.loads(lines[-1][len("MODULES "):]), done


def test_top_level_help_imports_nothing_heavy() -> None:
    loaded, done = _loaded(["--help"])
    assert done.returncode == 0, done.stderr
    assert "usage: gcs" in done.stdout  # the probe did run the parser
    assert loaded == []


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_command_help_imports_nothing_heavy(command: str) -> None:
    loaded, done = _loaded([command, "--help"])
    assert done.returncode == 0, done.stderr
    assert loaded == [], f"gcs {command} --help imported {loaded}"


def test_the_probe_sees_a_heavy_import(tmp_path) -> None:
    """The check can fail: a command that computes (plots a record) does load them."""
    from shared.records import RECORD_COLUMNS

    csv = tmp_path / "rec.csv"
    rows = "".join(",".join([f"{i / 1000}"] + ["0.001"] * (len(RECORD_COLUMNS) - 1)) + "\n"
                   for i in range(50))
    csv.write_text(",".join(RECORD_COLUMNS) + "\n" + rows)
    loaded, done = _loaded(["plot", str(csv), "--out", str(tmp_path / "rec.png"), "--json"])
    assert done.returncode == 0, done.stderr
    assert {"numpy", "matplotlib"} <= set(loaded)


@pytest.mark.fil
def test_params_get_imports_nothing_heavy(fwsim) -> None:
    loaded, done = _loaded(["--connect", fwsim.endpoint, "params", "get", "FOPID_KP",
                            "--json"])
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["params"]["FOPID_KP"] == pytest.approx(175.6, rel=1e-6)
    assert loaded == []


@pytest.mark.fil
def test_params_get_table_imports_nothing_heavy(fwsim) -> None:
    loaded, done = _loaded(["--connect", fwsim.endpoint, "params", "get", "FOPID_KP"])
    assert done.returncode == 0, done.stderr
    assert "FOPID_KP" in done.stdout
    assert loaded == []

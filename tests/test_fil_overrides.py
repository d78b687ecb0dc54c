"""Experiments never change the firmware's stored controller (issue 13, finding 4).

kill -9 of ``gcs design`` 4 s in left the IFT iterate gains (KP 86.05, KD 53.26, ...)
in the stored parameters, with nothing telling the user. Experiment settings are now
*overrides* (``firmware_sim/node/overrides.py``): live only, never stored, reverted by
the firmware itself when their ground station goes silent, and the next gcs command
says so.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
from waiting import wait_until

from ground_station.errors import RejectedError
from ground_station.link import connect

pytestmark = pytest.mark.fil

GCS = [sys.executable, "-m", "ground_station.cli"]


def _stored(fw) -> dict:
    path = fw.state_dir / "params.json"
    return json.loads(path.read_text())["params"] if path.exists() else {}


def test_overrides_are_live_only_and_end_back_at_the_store(fwsim) -> None:
    # two stations on one firmware: distinct compids, or their COMMAND_ACKs (OVERRIDES
    # from both) cannot be told apart (docs/link.md)
    with connect(connect=[fwsim.endpoint]) as a, \
            connect(connect=[fwsim.endpoint], compid=191) as b:
        va, vb = a.vehicle(), b.vehicle()
        va.param_set("SIM_KEXT", 120e3)  # stored: no session yet
        va.begin_overrides()
        assert va.param_set("FOPID_KP", 86.0) == 86.0
        assert vb.param_get("FOPID_KP") == 86.0  # live for everyone
        stored = _stored(fwsim)
        assert stored["FOPID_KP"] == pytest.approx(175.6, rel=1e-6) and stored["SIM_KEXT"] == 120e3
        rid = va.run_experiment(0, 0.002, 0.2)
        rec = va.fetch_record(rid)
        assert rec.meta["params"]["FOPID_KP"] == 86.0 and rec.meta["overrides"] == ["FOPID_KP"]
        vb.param_set("SIM_KEXT", 90e3)  # another station: stored as usual
        assert _stored(fwsim)["SIM_KEXT"] == 90e3
        # and storing it did not store the live override beside it
        assert _stored(fwsim)["FOPID_KP"] == pytest.approx(175.6, rel=1e-6)
        with pytest.raises(RejectedError, match="overrides"):
            vb.params_save()  # would store the overrides
        with pytest.raises(RejectedError, match="held by another ground station"):
            vb.begin_overrides()
        va.end_overrides()
        assert vb.param_get("FOPID_KP") == pytest.approx(175.6, rel=1e-6)
        assert vb.param_get("SIM_KEXT") == 90e3
        vb.params_save()  # allowed again


@pytest.mark.slow
def test_a_killed_design_leaves_the_stored_controller_and_the_next_gcs_says_why(
        fwsim_factory, tmp_path) -> None:
    fw = fwsim_factory(sysid=1)
    before = _stored(fw)
    design = subprocess.Popen([*GCS, "--connect", fw.endpoint, "design", "--quick", "--out",
                               str(tmp_path / "design"), "--no-report"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with connect(connect=[fw.endpoint]) as watcher:
        v = watcher.vehicle()
        try:
            # the design is under way once it has changed a parameter and run experiments
            wait_until(lambda: len(list((fw.state_dir / "records").glob("*.rec"))) >= 2
                       and _changed(v), 120, "the design to set parameters and run")
            live = _changed(v)
        finally:
            design.send_signal(signal.SIGKILL)
            design.wait(timeout=30)
        assert _stored(fw) == before  # the store never held the experiment settings
        t_kill = time.monotonic()
        wait_until(lambda: any(t.startswith("OVERRIDES REVERTED") for _, _, t in
                               watcher.statustexts(1)), 60, "the firmware to revert")
        reverted = time.monotonic() - t_kill
        for name in live:
            assert v.param_get(name) == pytest.approx(_default(name), rel=1e-6), name
    done = subprocess.run([*GCS, "--connect", fw.endpoint, "params", "get", "FOPID_KP"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "OVERRIDES REVERTED" in done.stderr and "silent" in done.stderr, done.stderr
    assert _stored(fw) == before
    print(f"reverted {reverted:.1f} s after the kill; overrides were {live}")


def _default(name: str) -> float:
    from firmware_sim.params import BY_NAME, TABLE

    return TABLE[BY_NAME[name]].default


def _changed(v) -> dict:
    """The parameters whose live value is not the default (what the design set)."""
    values = v.param_list()
    return {n: x for n, x in values.items() if x != pytest.approx(_default(n), rel=1e-6)}

"""Firmware in the loop: finding every live firmware by a liveliness query, --min-firmware."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ground_station.errors import LinkError
from ground_station.link import connect
from shared.wire import mavlink

pytestmark = pytest.mark.fil

GCS = [sys.executable, "-m", "ground_station.cli"]


def _silence(sysid: int) -> None:
    """Switch off the firmware's HEARTBEAT and SYS_STATUS: it is then never heard."""
    with connect() as link:
        v = link.vehicle(sysid)
        for msg in ("HEARTBEAT", "SYS_STATUS"):
            v.set_message_interval(getattr(mavlink, f"MAVLINK_MSG_ID_{msg}"), -1)


def test_discover_finds_every_firmware_without_hearing_them(fwsim_factory) -> None:
    """Three firmware on the default hub, all silent: a new link finds all three at once."""
    for sysid in (4, 5, 6):
        fwsim_factory(sysid=sysid, default_discovery=True)
        _silence(sysid)
    with connect() as link:
        found = link.discover(3)
        assert found == [4, 5, 6]
        heard = [m.get_srcSystem() for m in link.messages(["HEARTBEAT"], timeout=1.5)]
        assert heard == []  # nothing was heard: the liveliness query found them
        assert link.vehicle(5).param_get("FOPID_KP") == pytest.approx(175.6, rel=1e-6)
        with pytest.raises(LinkError, match=r"expected at least 4 firmware .* found 3"):
            link.discover(4, timeout=0.5)


def test_min_firmware_waits_and_fails_with_what_it_found(fwsim_factory) -> None:
    fw = fwsim_factory(sysid=1)
    done = subprocess.run(
        [*GCS, "--connect", fw.endpoint, "--min-firmware", "3", "--timeout", "1",
         "robustness", "--quick", "--json"],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "expected at least 3 firmware" in done.stderr and "found 1 ([1])" in done.stderr
    bad = subprocess.run([*GCS, "--min-firmware", "0", "design", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--min-firmware" in bad.stderr


def test_fleet_commands_use_every_firmware_found(fwsim_factory, tmp_path) -> None:
    """`gcs robustness` over two firmware on the hub runs on both (it waited for neither)."""
    for sysid in (7, 8):
        fwsim_factory(sysid=sysid, default_discovery=True)
    done = subprocess.run(
        [*GCS, "--min-firmware", "2", "robustness", "--quick", "--cases", "spring_80",
         "--controllers", "fopid,pid", "--out", str(tmp_path / "rb"), "--json"],
        capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["vehicles"] == [7, 8]

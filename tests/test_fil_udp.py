"""Firmware in the loop over plain MAVLink (UDP): raw pymavlink clients and MAVProxy."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil
from waiting import wait_until

from firmware_sim.params import TABLE
from ground_station.link import connect
from shared import wire

pytestmark = pytest.mark.fil


def _udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mavproxy() -> str:
    path = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    if not os.path.exists(path):
        pytest.fail("MAVProxy is a test dependency (pyproject [tools]); mavproxy.py missing")
    return path




@pytest.fixture
def udp_fwsim(fwsim_factory):
    port = _udp_port()
    fw = fwsim_factory(sysid=1, zenoh=False, extra_args=["--mavlink", f"udpin:127.0.0.1:{port}"])
    fw.udp = f"udpout:127.0.0.1:{port}"
    return fw


def test_raw_pymavlink_client_lists_and_sets(udp_fwsim) -> None:
    conn = mavutil.mavlink_connection(udp_fwsim.udp, source_system=255, source_component=190)
    try:
        hb = None
        deadline = time.monotonic() + 10
        while hb is None and time.monotonic() < deadline:
            conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # udpin answers peers that have spoken
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.type == wire.mavlink.MAV_TYPE_GENERIC
        conn.mav.param_request_list_send(1, 1)
        seen = {}
        deadline = time.monotonic() + 10
        while len(seen) < len(TABLE) and time.monotonic() < deadline:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
            if m is not None:
                assert m.param_count == len(TABLE)
                seen[m.param_index] = m.param_id
        assert [seen[i] for i in range(len(TABLE))] == [s.name for s in TABLE]
        conn.mav.param_set_send(1, 1, b"FOPID_KP", 150.5, 9)
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        assert m.param_id == "FOPID_KP" and m.param_value == 150.5
        conn.mav.param_request_read_send(1, 1, b"FOPID_KP", -1)
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        assert m.param_value == 150.5
    finally:
        conn.close()


def test_link_client_over_udp_runs_and_downloads(udp_fwsim) -> None:
    with connect(mavlink=udp_fwsim.udp) as link:
        v = link.vehicle(timeout=10)
        assert v.param_set("SIM_KEXT", 45e3) == 45e3
        rid = v.run_experiment(3, 0.003, 2.0)
        rec = v.fetch_record(rid)  # ~2000 LOG_DATA datagrams, gaps re-requested
        assert rec.n_samples == 2000 and rec.meta["params"]["SIM_KEXT"] == 45e3
        assert np.max(np.abs(rec.columns["r"])) == pytest.approx(0.003, rel=1e-6)


def _sys_status_count(tlog) -> int:
    """How many SYS_STATUS a MAVProxy telemetry log holds so far (0 before it exists)."""
    if not tlog.exists():
        return 0
    log = mavutil.mavlink_connection(str(tlog))
    try:
        n = 0
        while log.recv_match(type="SYS_STATUS") is not None:
            n += 1
        return n
    finally:
        log.close()


@pytest.mark.slow
def test_mavproxy_sees_the_vehicle_and_its_parameters(udp_fwsim, tmp_path) -> None:
    """MAVProxy (default modules: fence, rc, ...) fetches the parameters and raises no
    alarm from our SYS_STATUS bits: it announces a health bit that drops from its
    "healthy" start, e.g. "fence breach" for a firmware that has no fence."""
    mavproxy = _mavproxy()
    proc = subprocess.Popen(
        [sys.executable, mavproxy, f"--master={udp_fwsim.udp}", "--non-interactive",
         "--cmd=set flushlogs 1; param fetch"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    parm = tmp_path / "mav.parm"
    tlog = tmp_path / "mav.tlog"
    try:
        wait_until(lambda: parm.exists() and parm.stat().st_size, 40,
                   "MAVProxy's parameter file")
        # its modules have judged several SYS_STATUS (1 Hz) before we read what it said
        wait_until(lambda: _sys_status_count(tlog) >= 2, 10, "two SYS_STATUS in the tlog")
        sys_status_seen = _sys_status_count(tlog)
    finally:
        proc.terminate()
        out = proc.communicate(timeout=10)[0]
    assert "Detected vehicle 1:1" in out, out[-2000:]
    assert sys_status_seen >= 2, out[-2000:]
    for alarm in ("fence breach", "RC fail", "pre-arm fail"):
        assert alarm not in out, out[-2000:]
    lines = dict(ln.split() for ln in parm.read_text().splitlines() if ln.strip())
    assert len(lines) == len(TABLE)
    assert float(lines["FOPID_KP"]) == pytest.approx(175.6, rel=1e-6)
    assert float(lines["SIM_KEXT"]) == 80e3


@pytest.mark.slow
def test_mavproxy_signing_setup_interoperates(fwsim_factory, tmp_path) -> None:
    """MAVProxy `signing setup PASS` and fwsim --signing-key-file (PASS) agree: MAVProxy
    reads our signed frames and its signed PARAM_SET is accepted; unsigned it is refused."""
    key = tmp_path / "key"
    key.write_text("interoppass\n")  # MAVProxy's `signing setup` takes one word
    port = _udp_port()
    fw = fwsim_factory(sysid=1, zenoh=False, signing_key_file=key,
                       extra_args=["--mavlink", f"udpin:127.0.0.1:{port}"])
    mavproxy = _mavproxy()
    proc = subprocess.Popen(
        [sys.executable, mavproxy, f"--master=udpout:127.0.0.1:{port}",
         "--cmd=signing setup interoppass"],
        cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    parm = tmp_path / "mav.parm"
    try:
        wait_until(lambda: parm.exists() and parm.stat().st_size, 30,
                   "MAVProxy's parameter file")
        proc.stdin.write("param set FOPID_KP 150\n")
        proc.stdin.flush()
        store = fw.state_dir / "params.json"
        wait_until(lambda: store.exists() and '"FOPID_KP": 150.0' in store.read_text(), 10,
                   "the set from MAVProxy in the store")
    finally:
        proc.terminate()
        out = proc.communicate(timeout=10)[0]
    assert "Detected vehicle 1:1" in out, out[-2000:]
    assert '"FOPID_KP": 150.0' in store.read_text(), out[-2000:]
    assert "refused bad PARAM_SET" not in out

"""Several hosts: a router, firmware and ground stations in separate network namespaces.

Issue 13, finding 5: the documented multi-host recipe (``gcs router`` on one host,
``fwsim --connect ROUTER`` on another, ``gcs --connect ROUTER`` on a third, link-local
169.254.x addresses) failed with ``no answer from firmware sysid 1``: peers connected
to the router, which did not relay between them, and their own locators were not
routable across hosts. One ``--connect`` now opens a zenoh client session, which the
router relays. Each test builds its hosts (``tests/netns.py``) and removes them, also
when it fails; without ``ip netns`` the tests are skipped with the reason.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from netns import Hosts, unavailable
from waiting import wait_until

from ground_station.embedded import FwsimHandle

pytestmark = [pytest.mark.fil, pytest.mark.slow]

_WHY = unavailable()
if _WHY:
    pytestmark.append(pytest.mark.skip(reason=f"no network namespaces: {_WHY}"))

PY = sys.executable
GCS = [PY, "-m", "ground_station.cli"]
PORT = 7447


@pytest.fixture
def hosts():
    made: list[Hosts] = []

    def build(*names: str) -> Hosts:
        h = Hosts(names)
        made.append(h)
        return h

    yield build
    for h in made:
        h.close()


def _router(h: Hosts, *extra: str) -> subprocess.Popen:
    """``gcs router`` on host r, listening on its bridge address; returns once it listens."""
    ep = f"tcp/{h.addr('r')}:{PORT}"
    proc = h.popen("r", [*GCS, "router", "--listen", ep, "--json", *extra],
                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("{"), (line, proc.stderr.read() if proc.poll() is not None else "")
    return proc


def _client_conf(tmp_path, ep: str, user: str, password: str):
    path = tmp_path / f"{user}-{password}.json5"
    path.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [ep]},
                                "transport": {"auth": {"usrpwd": {"user": user,
                                                                  "password": password}}}}))
    return path


@pytest.mark.parametrize("auth", [False, True], ids=["no-auth", "auth"])
def test_router_recipe_across_three_hosts_with_the_defaults(hosts, fwsim_factory, tmp_path,
                                                            auth) -> None:
    h = hosts("r", "f", "g")
    ep = f"tcp/{h.addr('r')}:{PORT}"
    if auth:
        users = tmp_path / "users.txt"
        users.write_text("alice:secret\n")
        _router(h, "--auth", str(users))
        link = ["--zenoh-config", str(_client_conf(tmp_path, ep, "alice", "secret"))]
    else:
        _router(h)
        link = ["--connect", ep]
    for sysid in (1, 2):  # both on host f, exactly as the recipe says
        if auth:
            fwsim_factory(sysid=sysid, extra_args=link, default_discovery=True,
                          prefix=h.prefix("f"))
        else:
            fwsim_factory(sysid=sysid, connect=ep, prefix=h.prefix("f"))
    done = h.run("g", [*GCS, *link, "--sysid", "2", "params", "list", "--json"])
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["params"]["OUST_M"] == 2
    done = h.run("g", [*GCS, *link, "--sysid", "1", "run", "step", "--duration", "0.5",
                       "--json"])
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["n_samples"] == 500
    if auth:  # and a ground station without the password is told why it is refused
        bad = _client_conf(tmp_path, ep, "alice", "wrong")
        done = h.run("g", [*GCS, "--zenoh-config", str(bad), "params", "list"])
        assert done.returncode == 2 and "authentication failed" in done.stderr, done.stderr


def _get(h: Hosts, ep: str, timeout: float = 3.0) -> subprocess.CompletedProcess:
    return h.run("g", [*GCS, "--connect", ep, "--timeout", str(timeout), "params", "get",
                       "OUST_M", "--json"])


def test_router_restart_mid_session(hosts, fwsim_factory) -> None:
    """The router is killed and restarted: the firmware reconnects without a restart,
    gcs commands work again (here within 30 s; bench/faults.py measures it), and
    `gcs monitor` shows the outage (link lost) instead of a stale 'ok'."""
    h = hosts("r", "f", "g")
    ep = f"tcp/{h.addr('r')}:{PORT}"
    router = _router(h)
    fw: FwsimHandle = fwsim_factory(sysid=1, connect=ep, prefix=h.prefix("f"))
    assert _get(h, ep).returncode == 0
    monitor = h.popen("g", [*GCS, "--connect", ep, "monitor", "--json", "--interval", "0.5",
                            "--no-samples", "--duration", "120"],
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[dict] = []

    def monitor_says(state: str) -> bool:
        line = monitor.stdout.readline()
        if line.startswith("{"):
            lines.append(json.loads(line))
        return bool(lines) and any(v["link"]["state"] == state for v in lines[-1]["vehicles"])

    wait_until(lambda: monitor_says("ok"), 30, "the monitor to see the firmware")
    router.kill()
    router.wait(timeout=10)
    t_down = time.monotonic()
    assert _get(h, ep, timeout=2.0).returncode == 2  # no router: a clear error
    wait_until(lambda: monitor_says("lost"), 20, "the monitor to show the outage")
    lost_after = time.monotonic() - t_down
    _router(h)
    t_up = time.monotonic()
    wait_until(lambda: _get(h, ep).returncode == 0, 30, "gcs commands to work again")
    back_after = time.monotonic() - t_up
    assert fw.alive()  # the same firmware process, reconnected by itself
    wait_until(lambda: monitor_says("ok"), 30, "the monitor to see the firmware again")
    monitor.kill()
    print(f"monitor showed the outage {lost_after:.1f} s after the kill; commands worked "
          f"{back_after:.1f} s after the restart")


def test_a_design_spread_over_firmware_on_two_hosts(hosts, fwsim_factory, tmp_path) -> None:
    h = hosts("r", "f1", "f2", "g")
    ep = f"tcp/{h.addr('r')}:{PORT}"
    _router(h)
    fws = [fwsim_factory(sysid=sysid, connect=ep, prefix=h.prefix(host))
           for sysid, host in ((1, "f1"), (2, "f2"))]
    done = h.run("g", [*GCS, "--connect", ep, "--min-firmware", "2", "design", "--quick",
                       "--out", str(tmp_path / "design"), "--no-report", "--json"],
                 timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout)
    assert result["ftc"]["rho"] and result["stability"]["stable"] in (True, False)
    ran = [len(list((fw.state_dir / "records").glob("*.rec"))) for fw in fws]
    assert all(n > 0 for n in ran), ran  # both hosts' firmware ran experiments
    print(f"records per firmware: {ran}")

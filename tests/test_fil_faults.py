"""Firmware in the loop under faults: lost frames and acknowledgements (issue 13).

Plain MAVLink over UDP through ``tests/faultrelay.py`` (a seeded relay that loses,
delays, duplicates and reorders datagrams). Under faults a command gives the right
answer or a true error, never a wrong answer reported as success.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys

import faultrelay
import pytest
from faultmatrix import run_cell
from waiting import wait_until

from ground_station.errors import LinkError
from ground_station.link import connect
from shared.records import load_record
from shared.wire import mavlink

pytestmark = pytest.mark.fil

GCS = [sys.executable, "-m", "ground_station.cli"]


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _gcs(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*GCS, *argv], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def udp_fwsim(fwsim_factory):
    """A fwsim on plain MAVLink only (udpin on a free port); ``.port`` is that port."""
    port = _udp_port()
    fw = fwsim_factory(sysid=1, zenoh=False, extra_args=["--mavlink", f"udpin:127.0.0.1:{port}"])
    fw.port = port
    fw.udp = f"udpout:127.0.0.1:{port}"
    return fw


@pytest.fixture
def relay_factory():
    """Start fault relays in front of a UDP port; all are stopped at the test's end."""
    relays: list[faultrelay.RelayProcess] = []

    def start(port: int, **faults) -> faultrelay.RelayProcess:
        r = faultrelay.spawn(port, **faults)
        relays.append(r)
        return r

    yield start
    for r in relays:
        r.stop()


def test_a_new_gcs_run_is_never_answered_with_the_previous_record(udp_fwsim, relay_factory,
                                                                  tmp_path) -> None:
    """Finding 1: run a step; set FOPID_KP 120; run the same step from a new gcs process
    whose first COMMAND_LONG is lost. Its resend (confirmation 1) equals the previous
    process's command: it was answered with the old record (KP 175.6) and exit 0."""
    first = _gcs("--mavlink", udp_fwsim.udp, "run", "step", "--duration", "0.5", "--json")
    assert first.returncode == 0, first.stderr
    assert json.loads(first.stdout)["record_id"] == 1
    done = _gcs("--mavlink", udp_fwsim.udp, "params", "set", "FOPID_KP", "120")
    assert done.returncode == 0, done.stderr
    relay = relay_factory(udp_fwsim.port, drop_first_msgid=(mavlink.MAVLINK_MSG_ID_COMMAND_LONG,))
    out = tmp_path / "second.npz"
    second = _gcs("--mavlink", relay.endpoint, "run", "step", "--duration", "0.5",
                  "--out", str(out), "--json")
    counters = relay.stop()
    assert counters["up"]["dropped_by_msgid"] == 1  # the first COMMAND_LONG was lost
    assert second.returncode == 0, second.stderr
    assert json.loads(second.stdout)["record_id"] == 2
    rec = load_record(out)
    assert rec.meta["params"]["FOPID_KP"] == 120.0


@pytest.mark.parametrize("lost", [3, 1000])
def test_a_set_whose_answers_are_lost_reports_the_truth(udp_fwsim, relay_factory,
                                                        lost) -> None:
    """Finding 2: the PARAM_VALUE answers to a set are lost (the first 3, or all of
    them: every datagram carrying 120.0). `gcs params set` exited 2 ('no PARAM_VALUE
    after 3 tries of 1 s') although the firmware held 120. Now it succeeds when any
    answer gets through, and otherwise says that the outcome is unknown."""
    value = struct.pack("<f", 120.0)
    relay = relay_factory(udp_fwsim.port, drop_down_bytes={value: lost})
    done = _gcs("--mavlink", relay.endpoint, "params", "set", "FOPID_KP", "120", "--json")
    dropped = relay.stop()["down"]["dropped_by_match"]
    held = json.loads((udp_fwsim.state_dir / "params.json").read_text())["params"]["FOPID_KP"]
    assert held == 120.0  # the set was applied in both cases
    if lost == 3:
        assert dropped == 3
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["params"]["FOPID_KP"] == 120.0
    else:
        assert dropped >= 4
        assert done.returncode == 2
        assert "whether it was set is unknown" in done.stderr, done.stderr


def test_a_resend_after_another_command_is_still_a_resend(fwsim_factory) -> None:
    """RUN_EXPERIMENT, then another command from the same link, then the run's resend
    (its acknowledgements lost): the resend is answered with the run's state. The
    firmware kept only its last command, so the resend looked new: DENIED 'busy'."""
    fw = fwsim_factory(sysid=1, clock="realtime")
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle()
        run = (0, 0.003, 3.0, 0.0, 0, 0, float("nan"))
        acks = link.expect(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 31010)
        link.send(link.mav.command_long_encode(1, 1, 31010, 0, *run), 1)
        first = acks.q.get(timeout=10)
        assert first.result == mavlink.MAV_RESULT_IN_PROGRESS
        v.set_message_interval("HEARTBEAT", 0)  # another command meanwhile
        while not acks.q.empty():
            acks.q.get()
        link.send(link.mav.command_long_encode(1, 1, 31010, 1, *run), 1)
        answer = acks.q.get(timeout=10)
        link.unexpect(acks)
        assert (answer.result, answer.result_param2) == (
            mavlink.MAV_RESULT_IN_PROGRESS, first.result_param2), answer
        v.abort()




def test_a_record_made_for_another_request_is_refused(fwsim) -> None:
    """The client checks the record it fetches against its request (meta["request"],
    meta["params"]). Here station A runs record 1; station B erases the records and
    runs its own experiment, which is record 1 again (ids restart): A's download of
    "its" record 1 must fail, not hand over B's data as A's."""
    with connect(connect=[fwsim.endpoint]) as a, connect(connect=[fwsim.endpoint]) as b:
        va, vb = a.vehicle(), b.vehicle()
        va.param_set("FOPID_KP", 150.0)
        rid = va.run_experiment("step", 0.004, 0.5, seed=1)
        assert va.fetch_record(rid).meta["params"]["FOPID_KP"] == 150.0
        b.send(b.mav.log_erase_encode(vb.sysid, 1), vb.sysid)
        wait_until(lambda: vb.log_entries() == [], 10, "the records to be erased")
        assert vb.run_experiment("step", 0.004, 0.5, seed=2) == rid
        with pytest.raises(LinkError, match=f"record {rid} is not the one asked for"):
            va.fetch_record(rid)
        assert vb.fetch_record(rid).meta["seed"] == 2  # B's own is B's


@pytest.mark.parametrize("loss", [0.0, 0.1, 0.3])
def test_no_wrong_answer_at_any_loss(udp_fwsim, relay_factory, loss) -> None:
    """The matrix: params list, set, run and record download through the relay at 0, 10
    and 30 % loss each way with 50 ms delay (plus jitter, reordering, duplicates). Every
    command gives the right result, checked against the firmware's own files, or a
    true error; never a wrong answer (tests/faultmatrix.py judges)."""
    relay = relay_factory(udp_fwsim.port, loss=loss, delay=0.05, jitter=0.01,
                          reorder=loss / 3, duplicate=loss / 6, seed=int(loss * 100))
    with connect(mavlink=relay.endpoint) as link:
        v = link.vehicle(timeout=30)
        outcomes = run_cell(v, udp_fwsim.state_dir, reps=2, seed=int(loss * 100))
    counters = relay.stop()
    wrong = [o for o in outcomes if o.verdict == "wrong"]
    assert not wrong, wrong
    ok = sum(o.verdict == "ok" for o in outcomes)
    assert ok >= len(outcomes) - 2, outcomes  # errors are true, and rare
    if loss:
        assert counters["up"]["dropped"] > 0 and counters["down"]["dropped"] > 0
    print(f"loss {loss:.0%}: " + ", ".join(f"{o.command} {o.verdict} {o.seconds:.2f} s"
                                           for o in outcomes))

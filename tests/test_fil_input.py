"""Hostile input never freezes the firmware nor delays the answers to good frames (issue 13).

Finding 7: a single zenoh put of 1 MB of 0xFD bytes to ``fwsim/1/mavlink/in`` (no
credentials needed on the default bus) left the firmware answering no
PARAM_REQUEST_READ for more than 8 s: the parser was super-linear. Now payloads above
``wire.MAX_INBOUND_PAYLOAD`` are dropped unread and counted, and each sender has its
own queue, served in turn on a byte budget (``firmware_sim/node/inbox.py``).
"""

from __future__ import annotations

import json
import time

import pytest
import zenoh
from memory_transport import MemoryTransport
from waiting import wait_until

from firmware_sim.node import Node
from firmware_sim.node.inbox import BUDGET_BYTES, QUEUE_BYTES
from firmware_sim.storage import StateDir
from shared import wire
from shared.wire import mavlink


def _peer(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


@pytest.mark.fil
def test_a_1mb_payload_of_markers_is_dropped_and_the_firmware_answers_at_once(fwsim,
                                                                              link) -> None:
    v = link.vehicle()
    before = next(v.messages(["SYS_STATUS"], timeout=3)).errors_comm
    with zenoh.open(_peer(fwsim.endpoint)) as z:
        pub = z.declare_publisher(wire.key_in(v.sysid))
        pub.put(b"\xfd" * (1 << 20))
        t0 = time.monotonic()
        # one try of 1 s each: the old parser needed ~13 s for this payload
        assert v.param_get("FOPID_KP") == pytest.approx(175.6, rel=1e-6)
        took = time.monotonic() - t0
    st = wait_until(lambda: next((s for s in v.messages(["SYS_STATUS"], timeout=3)
                                  if s.errors_comm > before), None), 10,
                    "SYS_STATUS to count the dropped payload")
    assert st.errors_comm >= before + 1
    assert fwsim.alive()
    print(f"PARAM_REQUEST_READ answered {took * 1e3:.0f} ms after the 1 MB put")


def test_good_frames_are_answered_after_one_garbage_payload_at_most(tmp_path) -> None:
    """60 garbage payloads (960 kB) from one sender are queued before one good request
    from another: the loop answers the request in its second service at the latest (the
    senders take turns, one payload each), and is woken again for the rest."""
    node = Node(1, StateDir(tmp_path))
    via = MemoryTransport()
    node.add_transport(via)
    crafted = b"\xfe\x00" * 8000  # every other byte a plausible MAVLink 1 header
    for _ in range(60):
        via.push(crafted, "udp:10.0.0.9:4000")
    mav = wire.new_mav(255, 190)
    via.push(mav.param_request_read_encode(1, 1, b"FOPID_KP", -1).pack(mav), "udp:10.0.0.1:5000")
    reader = wire.FrameReader(wire.new_mav(255, 190))
    answered = False
    services = 0
    while not answered:
        node.wakeup.clear()
        node.service()
        node.flush()
        services += 1
        got = [m for data in via.sent for _, m in reader.feed(data)]
        via.sent.clear()
        answered = any(m.get_type() == "PARAM_VALUE" and m.param_id == "FOPID_KP" for m in got)
        assert node.inbox.pending and node.wakeup.is_set()  # garbage still waits
    # the flood's first payload, then ours with (the budget allowing) the flood's next
    assert services <= 2
    assert node._readers[id(via)].junk_bytes <= 2 * max(BUDGET_BYTES, len(crafted))
    while node.inbox.pending:
        node.service()
    assert node._readers[id(via)].junk_bytes == 60 * len(crafted)
    assert node.inbox.overflow == 0


def test_a_sender_queue_is_bounded_in_bytes_and_the_rest_counted(tmp_path) -> None:
    node = Node(1, StateDir(tmp_path))
    via = MemoryTransport()
    node.add_transport(via)
    chunk = b"\x00" * 16000
    for _ in range(100):  # 1.6 MB from one sender: beyond QUEUE_BYTES
        via.push(chunk, "udp:10.0.0.9:4000")
    assert node.inbox.overflow == 100 - QUEUE_BYTES // len(chunk)
    mav = wire.new_mav(255, 190)  # another sender still gets in
    assert node.inbox.put(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav), via, "udp:b")


def test_oversize_payloads_are_dropped_unread_and_counted(tmp_path) -> None:
    node = Node(1, StateDir(tmp_path))
    via = MemoryTransport()
    node.add_transport(via)
    via.push(b"\x00" * (wire.MAX_INBOUND_PAYLOAD + 1), None)
    via.push(b"\x00" * wire.MAX_INBOUND_PAYLOAD, None)
    assert node.inbox.oversize == 1
    node.service()
    assert node._readers[id(via)].junk_bytes == wire.MAX_INBOUND_PAYLOAD
    node._send_sys_status()
    node.flush()
    reader = wire.FrameReader(wire.new_mav(255, 190))
    st = [m for d in via.sent for _, m in reader.feed(d) if m.get_type() == "SYS_STATUS"][-1]
    assert st.errors_comm >= 2  # the dropped payload and the junk span
    assert mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS & st.onboard_control_sensors_present


@pytest.mark.fil
def test_a_flood_of_garbage_does_not_starve_a_ground_station(fwsim, link) -> None:
    """While another process floods the firmware with crafted payloads, our requests are
    answered (each within the client's normal 3 tries of 1 s)."""
    v = link.vehicle()
    with zenoh.open(_peer(fwsim.endpoint)) as z:
        pub = z.declare_publisher(wire.key_in(v.sysid))
        crafted = b"\xfe\x00" * (wire.MAX_INBOUND_PAYLOAD // 2)
        for i in range(20):
            for _ in range(20):
                pub.put(crafted)
            assert v.param_set("SIM_LOAD_AMP", 100.0 + i) == 100.0 + i
    assert fwsim.alive()
    v.param_set("SIM_LOAD_AMP", 6000.0)


def test_link_identity_of_a_loopback_sender_reaches_the_resend_key(tmp_path) -> None:
    """The same COMMAND_LONG content from two senders is two requests, not a resend."""
    node = Node(1, StateDir(tmp_path))
    via = MemoryTransport()
    node.add_transport(via)
    mav = wire.new_mav(255, 190)
    cmd = mavlink.MAV_CMD_PREFLIGHT_STORAGE
    for conf, sender in ((0, "udp:a"), (1, "udp:b"), (2, "udp:b")):
        via.push(mav.command_long_encode(1, 1, cmd, conf, 1, 0, 0, 0, 0, 0, 0).pack(mav), sender)
    node.service()
    node.flush()
    reader = wire.FrameReader(wire.new_mav(255, 190))
    texts = [m.text for d in via.sent for _, m in reader.feed(d) if m.get_type() == "STATUSTEXT"]
    # done for a and for b; b's own resend (confirmation 2) is answered, not redone
    assert texts.count("PREFLIGHT_STORAGE: parameters saved") == 2, texts

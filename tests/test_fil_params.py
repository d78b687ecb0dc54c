"""Firmware in the loop: the parameter protocol and the store, through real fwsim processes."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from waiting import wait_until

from firmware_sim.params import BY_NAME, TABLE
from ground_station.errors import LinkError, RejectedError
from ground_station.link import connect
from shared import wire
from shared.wire import mavlink

pytestmark = pytest.mark.fil


@pytest.fixture
def link(shared_link):
    """The module's fwsim, parameters back at their defaults."""
    shared_link.vehicle().params_reset()
    return shared_link


def test_param_round_trip_and_list(link) -> None:
    v = link.vehicle()
    assert v.param_get("FOPID_KP") == pytest.approx(175.6, rel=1e-6)
    assert v.param_set("FOPID_KP", 123.25) == 123.25
    assert v.param_get("FOPID_KP") == 123.25
    assert v.param_set("CTL_MODE", 2) == 2
    assert isinstance(v.param_get("CTL_MODE"), int)
    values = v.param_list()
    assert list(values) == [s.name for s in TABLE]  # index order, every one
    assert values["FOPID_KP"] == 123.25 and values["CTL_MODE"] == 2


def test_read_by_index_has_count_and_index(link) -> None:
    v = link.vehicle()
    i = BY_NAME["SIM_KEXT"]
    w = link.expect(lambda m: m.get_type() == "PARAM_VALUE")
    link.send(link.mav.param_request_read_encode(v.sysid, 1, b"", i), v.sysid)
    m = w.q.get(timeout=3)
    link.unexpect(w)
    assert (wire_name(m), m.param_index, m.param_count) == ("SIM_KEXT", i, len(TABLE))
    assert m.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and m.param_value == 80e3


def wire_name(m) -> str:
    n = m.param_id
    return (n.decode() if isinstance(n, bytes) else n).rstrip("\x00")


@pytest.mark.parametrize("name,value,reason", [
    ("FOPID_KP", math.nan, "finite"),
    ("FOPID_KP", math.inf, "finite"),
    ("FOPID_LAM", 5.0, "out of range"),
    ("SIM_SLAVES", 99, "out of range"),
])
def test_refused_sets_answer_the_unchanged_value_and_why(link, name, value, reason) -> None:
    v = link.vehicle()
    before = v.param_get(name)
    since = time.monotonic()
    with pytest.raises(RejectedError, match=reason):
        v.param_set(name, value)
    assert v.param_get(name) == before
    texts = [t for _, _, t in link.statustexts(v.sysid, since)]
    assert any(f"PARAM_SET {name} rejected" in t for t in texts)


def test_unknown_names_and_non_integers(link) -> None:
    v = link.vehicle()
    with pytest.raises(RejectedError, match="unknown parameter"):
        v.param_get("NO_SUCH")
    # a raw PARAM_SET of an unknown name is answered by a STATUSTEXT only
    w = link.expect(lambda m: m.get_type() in ("STATUSTEXT", "PARAM_VALUE"))
    link.send(link.mav.param_set_encode(v.sysid, 1, b"NO_SUCH", 1.0, 9), v.sysid)
    m = w.q.get(timeout=3)
    link.unexpect(w)
    assert m.get_type() == "STATUSTEXT" and "unknown parameter" in m._text
    with pytest.raises(RejectedError, match="integer"):
        v.param_set("CTL_MODE", 1.5)


def test_batched_sets_and_gets_confirm_each_value(link) -> None:
    """param_set_many sends every PARAM_SET at once; each is confirmed by its PARAM_VALUE."""
    v = link.vehicle()
    values = {"FOPID_KP": 120.5, "FOPID_KI": 60.25, "FOPID_KD": 33.0, "FOPID_LAM": 0.7,
              "FOPID_MU": 0.3, "CTL_MODE": 2, "SIM_LEAK_T0": 1.5}
    held = v.param_set_many(values)
    assert held == {n: float(np.float32(x)) for n, x in values.items()}
    assert isinstance(held["CTL_MODE"], int)  # INT32 travels bytewise, its type learned first
    # the firmware holds them (one read each, in order) and a batched read agrees
    assert {n: v.param_get(n) for n in values} == held
    assert v.param_get_many(list(values)) == held


def test_a_batched_set_with_a_refused_value_sets_the_rest_and_says_why(link) -> None:
    v = link.vehicle()
    before = v.param_get("FOPID_LAM")
    with pytest.raises(RejectedError, match=r"PARAM_SET FOPID_LAM rejected: .*out of range"):
        v.param_set_many({"FOPID_KP": 99.5, "FOPID_LAM": 5.0, "FOPID_KD": 12.0})
    assert v.param_get_many(["FOPID_KP", "FOPID_LAM", "FOPID_KD"]) == {
        "FOPID_KP": 99.5, "FOPID_LAM": before, "FOPID_KD": 12.0}
    with pytest.raises(RejectedError, match="PARAM_SET NO_SUCH rejected: unknown parameter"):
        v.param_set_many({"FOPID_KP": 98.0, "NO_SUCH": 1.0})
    with pytest.raises(RejectedError, match="unknown parameter"):
        v.param_get_many(["FOPID_KP", "NO_SUCH"])
    with pytest.raises(RejectedError, match="integer"):
        v.param_set_many({"FOPID_KP": 97.0, "CTL_MODE": 1.5})
    assert v.param_get("FOPID_KP") != 97.0  # nothing was sent: values encode first


def test_int_params_accept_bytewise_and_cast(link) -> None:
    """QGroundControl sends INT32 bytewise, MAVProxy as a float cast: both set 3."""
    v = link.vehicle()
    for wire_value in (wire.param_to_wire(3, 6), 3.0):
        v.param_set("CTL_MODE", 0)
        w = link.expect(lambda m: m.get_type() == "PARAM_VALUE")
        link.send(link.mav.param_set_encode(v.sysid, 1, b"CTL_MODE", wire_value, 6), v.sysid)
        m = w.q.get(timeout=3)
        link.unexpect(w)
        assert wire.param_from_wire(m.param_value, m.param_type) == 3


def test_persistence_across_restart(fwsim_factory, tmp_path) -> None:
    state = tmp_path / "state"
    fw = fwsim_factory(sysid=4, state_dir=state)
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle()
        v.param_set("SIM_KEXT", 160e3)
        v.param_set("LKM_WIN", 512)
    fw.stop()
    saved = json.loads((state / "params.json").read_text())["params"]
    assert saved["SIM_KEXT"] == 160e3 and saved["LKM_WIN"] == 512
    fw2 = fwsim_factory(sysid=4, state_dir=state)
    with connect(connect=[fw2.endpoint]) as link:
        v = link.vehicle()
        assert v.param_get("SIM_KEXT") == 160e3
        assert v.param_get("LKM_WIN") == 512


def _hammer(v, k: float, stop: threading.Event, acked: list) -> None:
    """Set SIM_LOAD_AMP to k+1, k+2, ... until stopped; append each acknowledged value."""
    while not stop.is_set():
        k += 1
        try:
            acked.append(v.param_set("SIM_LOAD_AMP", k))
        except (LinkError, RejectedError):
            return


@pytest.mark.slow
def test_kill9_during_saves_loses_nothing_acknowledged(fwsim_factory, tmp_path) -> None:
    """SIGKILL while sets stream in: the store always loads, and holds at least the last
    acknowledged value (values only grow, so 'at least' is checkable)."""
    state = tmp_path / "state"
    rng = np.random.default_rng(0)
    for round_ in range(2):
        fw = fwsim_factory(sysid=5, state_dir=state)
        acked = []
        stop = threading.Event()
        with connect(connect=[fw.endpoint]) as link:
            v = link.vehicle()

            th = threading.Thread(target=_hammer, args=(v, 1000.0 * (round_ + 1), stop, acked))
            th.start()
            # kill after a random number of acknowledged saves: mid-stream, some in flight
            n_acked = int(rng.integers(3, 20))
            wait_until(lambda a=acked, n=n_acked: len(a) >= n, 30.0, f"{n_acked} acknowledged sets")
            fw.kill(signal.SIGKILL)
            stop.set()
        th.join(timeout=15)  # the link is closed: the set in flight fails at once
        assert acked, "no set was acknowledged before the kill"
        fw2 = fwsim_factory(sysid=5, state_dir=state)
        with connect(connect=[fw2.endpoint]) as link:
            got = link.vehicle().param_get("SIM_LOAD_AMP")
        assert got >= acked[-1]
        assert got <= acked[-1] + 1  # at most the one in flight
        assert not list(state.glob(".*.tmp"))
        fw2.stop()


def test_preflight_storage_reset_and_load(link, fwsim_shared) -> None:
    v = link.vehicle()
    v.param_set("FOPID_KD", 10.0)
    v.params_save()
    v.params_reset()
    assert v.param_get("FOPID_KD") == pytest.approx(169.4, rel=1e-6)
    doc = json.loads((fwsim_shared.state_dir / "params.json").read_text())
    assert doc["params"]["FOPID_KD"] == pytest.approx(169.4, rel=1e-6)
    v.param_set("FOPID_KD", 11.0)
    v.params_load()
    assert v.param_get("FOPID_KD") == 11.0  # each accepted set is stored at once


def _corrupt_store(tmp_path, previous: dict | None = None):
    state = tmp_path / "state"
    state.mkdir()
    (state / "params.json").write_text('{"version": 1, "params": {"FOPID_KP": 12')  # torn
    if previous is not None:
        (state / "params.json.prev").write_text(json.dumps({"version": 1, "params": previous}))
    return state


def _texts(link, sysid: int) -> list[str]:
    return [t for _, _, t in link.statustexts(sysid)]


def test_a_corrupt_store_is_kept_aside_said_loudly_and_never_overwritten(fwsim_factory,
                                                                          tmp_path) -> None:
    """Finding 3: fwsim started on defaults with one warning line, and the next accepted
    set overwrote the corrupt file (defaults plus that change), keeping no copy. Now the
    file is kept as params.json.corrupt-<time>; every ground-station connect gets a
    STATUSTEXT and SYS_STATUS a failing health bit; sets and runs are refused (nothing
    made from defaults passes for the user's settings) until the user chooses."""
    state = _corrupt_store(tmp_path)
    fw = fwsim_factory(sysid=6, state_dir=state)
    aside = list(state.glob("params.json.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_text().startswith('{"version": 1')
    assert "parameter store corrupt" in fw.log().lower()
    for _ in range(2):  # every connect is told
        with connect(connect=[fw.endpoint]) as link:
            v = link.vehicle()
            wait_until(lambda: any(t.startswith("PARAMETER STORE CORRUPT") for t in
                                   _texts(link, 6)), 10, "the corrupt-store notice")
            st = next(v.messages(["SYS_STATUS"], timeout=3))
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            assert st.onboard_control_sensors_present & bit
            assert not st.onboard_control_sensors_health & bit
            with pytest.raises(RejectedError, match="parameter store corrupt"):
                v.param_set("FOPID_KP", 100.0)
            with pytest.raises(RejectedError, match="parameter store corrupt"):
                v.run_experiment(0, 0.002, 0.2)
            with pytest.raises(RejectedError, match="no previous generation"):
                v.params_load()
    assert not (state / "params.json").exists()  # nothing written over or beside it
    assert aside[0].read_text().startswith('{"version": 1')
    # the user's choice: reset (gcs params reset) makes a fresh store, the fault is gone
    done = subprocess.run([sys.executable, "-m", "ground_station.cli", "--connect",
                           fw.endpoint, "params", "reset"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "PARAMETER STORE CORRUPT" in done.stderr  # the gcs command said what it met
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle()
        assert v.param_set("FOPID_KP", 100.0) == 100.0
        st = wait_until(lambda: next((s for s in v.messages(["SYS_STATUS"], timeout=3)
                                      if s.onboard_control_sensors_health
                                      & mavlink.MAV_SYS_STATUS_PREARM_CHECK), None), 10,
                        "the health bit back")
        assert st
    assert json.loads((state / "params.json").read_text())["params"]["FOPID_KP"] == 100.0
    assert aside[0].exists()


def test_a_corrupt_store_restores_its_previous_generation_on_request(fwsim_factory,
                                                                     tmp_path) -> None:
    """`gcs params load` on a corrupt store restores the previous good generation."""
    state = _corrupt_store(tmp_path, previous={"FOPID_KP": 120.0, "SIM_KEXT": 160e3})
    fw = fwsim_factory(sysid=6, state_dir=state)
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle()
        assert v.param_get("FOPID_KP") == pytest.approx(175.6, rel=1e-6)  # defaults meanwhile
        v.params_load()
        assert v.param_get("FOPID_KP") == 120.0 and v.param_get("SIM_KEXT") == 160e3
        assert v.param_set("FOPID_KD", 10.0) == 10.0
    saved = json.loads((state / "params.json").read_text())["params"]
    assert saved["FOPID_KP"] == 120.0 and saved["FOPID_KD"] == 10.0
    assert len(list(state.glob("params.json.corrupt-*"))) == 1


def test_reset_params_flag_starts_clean_and_keeps_the_corrupt_file(fwsim_factory,
                                                                   tmp_path) -> None:
    state = _corrupt_store(tmp_path)
    fw = fwsim_factory(sysid=6, state_dir=state, extra_args=["--reset-params"])
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle()
        assert v.param_set("FOPID_KP", 99.0) == 99.0
        assert v.run_experiment(0, 0.002, 0.2) == 1
    assert len(list(state.glob("params.json.corrupt-*"))) == 1


def test_one_previous_generation_is_kept(fwsim_factory, tmp_path) -> None:
    state = tmp_path / "state"
    fw = fwsim_factory(sysid=6, state_dir=state)
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle()
        v.param_set("FOPID_KP", 101.0)
        v.param_set("FOPID_KP", 102.0)
    prev = json.loads((state / "params.json.prev").read_text())["params"]
    assert prev["FOPID_KP"] == 101.0
    assert json.loads((state / "params.json").read_text())["params"]["FOPID_KP"] == 102.0


@pytest.mark.parametrize("word", ["-1.5e3", "-inf", "-1e39", "-.5", "-2E+2", "-nan"])
def test_negative_numbers_are_values_not_options(word) -> None:
    """Issue 13: `gcs params set FOPID_KP -1.5e3` (or -inf, -1e39) was refused as an
    unknown option by argparse."""
    from ground_station.cli import build_parser

    args = build_parser().parse_args(["params", "set", "FOPID_KP", word])
    assert args.pairs == ["FOPID_KP", word]


def test_out_of_range_values_reach_the_firmware_or_are_refused_clearly() -> None:
    """-1.5e3 is parsed as a value and refused by the firmware's range; 1e39 does not
    fit float32 and is refused with that reason, with no numpy RuntimeWarning
    (warnings are errors here, so a warning would be a traceback)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONWARNINGS": "error"}
    gcs = [sys.executable, "-m", "ground_station.cli", "--embedded", "params", "set"]
    done = subprocess.run([*gcs, "FOPID_KP", "-1.5e3"], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 2 and "-1500 out of range [0, 1e+06]" in done.stderr, done.stderr
    done = subprocess.run([*gcs, "FOPID_KP", "1e39"], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 2, done.stderr
    assert "does not fit in a float32" in done.stderr and "Warning" not in done.stderr

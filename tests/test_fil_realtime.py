"""A realtime fwsim that always runs: operation, faults injected live, detection on gcs monitor.

Real parts only: ``fwsim --clock realtime`` processes (the compiled loop), zenoh, the
link client, a real ``gcs monitor --json`` process and the telemetry live runner. Every
timing claim is asserted on the firmware's own clock (its tick, carried in the events
and telemetry), never on the wall clock; the link latency is a bench figure
(``bench/realtime.py``).
"""

from __future__ import annotations

import io
import json
import math
import random
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
from contract_doc import missing_json_keys
from rich.console import Console
from waiting import wait_until

from ground_station.link import connect
from shared import events, wire
from shared.events import Kind

pytestmark = [pytest.mark.fil, pytest.mark.slow]

GCS = [sys.executable, "-m", "ground_station.cli"]
WINDOW = 500  # monitor window, ticks (0.5 s): half a period of the 1 s operation sine


def _texts(link, sysid, since):
    return [(events.parse(t), t) for _, _, t in link.statustexts(sysid, since)]


def _event(link, sysid, since, kind, subject=None):
    for ev, _ in _texts(link, sysid, since):
        if ev is not None and ev.kind is kind and (subject is None or ev.subject == subject):
            return ev
    return None


class _JsonLines:
    """``gcs monitor --json`` as a process, its lines read as they come."""

    def __init__(self, endpoint: str, sysid: int) -> None:
        self.proc = subprocess.Popen(
            [*GCS, "--connect", endpoint, "monitor", "--sysid", str(sysid), "--json",
             "--interval", "0.1", "--duration", "300"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[dict] = []
        self._th = threading.Thread(target=self._read, daemon=True)
        self._th.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(json.loads(line))

    def vehicles(self) -> list[dict]:
        return [ln["vehicles"][0] for ln in list(self.lines) if ln["vehicles"]]

    def events(self) -> list[str]:
        return [e["text"] for ln in list(self.lines) for e in ln["events"]]

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        code = self.proc.wait(timeout=30)
        self._th.join(timeout=10)
        return code


def test_a_leak_injected_while_operating_is_on_gcs_monitor_within_a_window(fwsim_factory):
    fw = fwsim_factory(sysid=21, clock="realtime")
    mon = _JsonLines(fw.endpoint, 21)
    try:
        with connect(connect=[fw.endpoint]) as link:
            v = link.vehicle(21, timeout=30)
            v.param_set("LKM_WIN", WINDOW)
            for name, value in (("OPS_AMP", 0.005), ("OPS_PERIOD", 1.0), ("OPS_PROFILE", 3)):
                v.param_set(name, value)
            ops = wait_until(lambda: _event(link, 21, 0.0, Kind.OPERATION, "sine"), 30,
                             "the operation to follow the sine")
            # the gcs monitor process sees the operation and the monitor's windows
            wait_until(lambda: any(x["operation"]["state"] == "sine"
                                   and (x["operation"]["leak_t"] or 0) > ops.t + 1.0
                                   for x in mon.vehicles()), 60, "gcs monitor: operation")
            v.leak_monitor("capture")
            wait_until(lambda: any(t.startswith("LKM baseline d4") for t in mon.events()), 30,
                       "the baseline captured")
            base_t = mon.vehicles()[-1]["operation"]["leak_t"]
            # a long healthy stretch: 30 windows (15 s of the firmware's time), no alarm
            wait_until(lambda: mon.vehicles()[-1]["operation"]["leak_t"] >= base_t + 15.0, 60,
                       "30 healthy windows")
            assert not any(x["alarm"] for x in mon.vehicles())
            assert not any(events.parse(t).kind is Kind.LEAK_ALARM for t in mon.events()
                           if events.parse(t) is not None)
            # inject at a moment of no significance, somewhere in a window
            target = mon.vehicles()[-1]["sample_time"] + random.uniform(0.05, 0.5)
            wait_until(lambda: mon.vehicles()[-1]["sample_time"] >= target, 30, "the moment")
            v.param_set("SIM_LEAK_KI", 3e-8)
            got = wait_until(lambda: next((x for x in mon.vehicles() if x["alarm"]), None), 30,
                             "the alarm on gcs monitor")
            inj = _event(link, 21, 0.0, Kind.INJECTED, "SIM_LEAK_KI")
    finally:
        code = mon.stop()
    assert code in (0, 130), mon.proc.stderr.read()
    assert missing_json_keys(mon.lines[-1], "monitor") == []
    op = got["operation"]
    assert op["fault"] == {"param": "SIM_LEAK_KI", "t": inj.t, "detail": "3e-08 (was 0)"}
    # window ends the monitor reported (every one: a line each 0.1 s, a window each 0.5 s)
    ends = sorted({x["operation"]["leak_t"] for x in mon.vehicles()
                   if x["operation"]["leak_t"] is not None})
    assert np.allclose(np.diff(ends[-20:]), WINDOW / 1000)
    first_end = min(e for e in ends if e >= inj.t)  # the window the leak began in
    # alarm at the end of that window, or of the first whole window after it
    assert inj.t < op["alarm_t"] <= first_end + WINDOW / 1000 + 1e-9, (inj.t, op["alarm_t"])


def test_an_experiment_takes_the_loop_over_and_gives_it_back(fwsim_factory):
    from firmware_sim.engine import make_setup, simulate
    from firmware_sim.node.run_setup import run_args, setup_kwargs

    fw = fwsim_factory(sysid=22, clock="realtime")
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle(22, timeout=30)
        v.set_message_interval("DEBUG_FLOAT_ARRAY", 1000)
        batches = []
        sub = link.subscribe(lambda m: batches.append((m.array_id, m.time_usec)),
                             ["DEBUG_FLOAT_ARRAY"])
        v.param_set("OPS_PROFILE", 4)
        wait_until(lambda: _event(link, 22, 0.0, Kind.OPERATION, "variable_step"), 30,
                   "the operation")
        rid = v.run_experiment(0, 0.004, 1.0, esyn_pct=10)
        back = wait_until(lambda: [e for e, _ in _texts(link, 22, 0.0) if e is not None
                                   and e.kind is Kind.OPERATION
                                   and e.subject == "variable_step"][1:], 30, "operation back")
        rec = v.fetch_record(rid)
        took = _event(link, 22, 0.0, Kind.OPERATION, "experiment")

        def operation_samples_after_the_record():
            ids = [a for a, _ in list(batches)]
            return rid in ids and 0 in ids[ids.index(rid):]

        wait_until(operation_samples_after_the_record, 30, "operation samples after the record")
        sub.close()
    # the record is the experiment only: its own ticks from 0
    assert rec.n_samples == 1000 and not rec.meta["aborted"]
    np.testing.assert_array_equal(rec["t"], np.arange(1000) * 1e-3)
    assert took.detail == f"record {rid}" and took.t == rec.meta["loop_tick0"] / 1000
    assert back[0].t == took.t + 1.0
    # it started where the operation left the plant; from there the engine gives it
    # again bit for bit
    m = rec.meta  # (the arguments as they travelled: float32)
    args = run_args((m["profile"], m["amplitude"], m["duration"], m["esyn_pct"], m["seed"], 0,
                     math.nan))
    ref = simulate(make_setup(**setup_kwargs(rec.meta["params"], args),
                              x0=np.asarray(rec.meta["x0"])))
    for name, col in ref.columns().items():
        np.testing.assert_array_equal(rec[name], col, err_msg=name)
    # operation samples (array_id 0, the loop's clock) around the record's (its own clock)
    ids = [a for a, _ in batches]
    assert 0 in ids and rid in ids
    first = ids.index(rid)
    assert ids[first - 1] == 0 and 0 in ids[first:]
    assert batches[first][1] == 0 and {a for a in ids[first:] if a} == {rid}


def test_failsafe_while_operating_holds_the_position_and_the_monitor_runs_on(fwsim_factory):
    fw = fwsim_factory(sysid=23, clock="realtime")
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle(23, timeout=30)
        v.param_set("LKM_WIN", WINDOW)
        v.param_set("OPS_PROFILE", 3)
        v.set_message_interval("DEBUG_FLOAT_ARRAY", 1000)
        v.param_set("FS_GCS_TOUT", 0.5)
        link.send_heartbeat()
        link.heartbeat_enabled = False
        hold = wait_until(lambda: _event(link, 23, 0.0, Kind.OPERATION, "failsafe_hold"), 30,
                          "the failsafe hold")
        fs = _event(link, 23, 0.0, Kind.FAILSAFE)
        assert "position hold, monitor on" in fs.detail
        hb = next(m for m in v.messages(["HEARTBEAT"], timeout=5)
                  if wire.custom_mode_parts(m.custom_mode)[1] == 4)
        assert hb.system_status == wire.mavlink.MAV_STATE_CRITICAL
        # held: every operation sample after the hold has r_f at the position held
        held, d4 = [], []
        for m in v.messages(["DEBUG_FLOAT_ARRAY", "NAMED_VALUE_FLOAT"], timeout=5):
            if m.get_type() == "NAMED_VALUE_FLOAT" and m.time_boot_ms > hold.t * 1000:
                d4.append(m.time_boot_ms)
            elif m.get_type() == "DEBUG_FLOAT_ARRAY" and m.time_usec > hold.t * 1e6:
                held.append(wire.unpack_samples(m)[1]["r_f"])
            if len(d4) >= 6:  # three windows of LEAK_D4 and LEAK_DEL: the monitor runs on
                break
        position = float(hold.detail.split()[1]) / 1e3
        assert np.allclose(np.concatenate(held), position, atol=5e-7)
        link.heartbeat_enabled = True
        link.send_heartbeat()
        wait_until(lambda: _event(link, 23, 0.0, Kind.FAILSAFE_CLEARED), 10, "the failsafe gone")
        again = wait_until(lambda: [e for e, _ in _texts(link, 23, 0.0) if e is not None
                                    and e.kind is Kind.OPERATION and e.subject == "sine"
                                    and e.t > hold.t], 10, "the sine again")
        assert again
        v.param_set("FS_GCS_TOUT", 0.0)


def test_sim_settings_are_injected_live_and_the_task_table_answers(fwsim_factory):
    fw = fwsim_factory(sysid=24, clock="realtime")
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle(24, timeout=30)
        changes = {"SIM_MASS_ADD": 5.0, "SIM_SLAVES": 1, "SIM_LOAD_MODE": 1,
                   "SIM_LOAD_AMP": 2000.0, "SIM_KEXT": 160e3, "SIM_PS": 18e6}
        for name, value in changes.items():
            v.param_set(name, value)
        got = wait_until(lambda: {e.subject: e for e, _ in _texts(link, 24, 0.0)
                                  if e is not None and e.kind is Kind.INJECTED}.keys()
                         >= changes.keys() and {e.subject: e for e, _ in _texts(link, 24, 0.0)
                                                 if e is not None and e.kind is Kind.INJECTED},
                         30, "every setting injected")
        ts = [got[name].t for name in changes]
        assert ts == sorted(ts) and ts[0] > 0  # in the order set, on the loop's clock
        assert got["SIM_SLAVES"].detail == "1 (was 0)"
        # the task table, on request: the compiled tick first, with its overruns and misses
        since = link.statustexts(24)[-1][0] if link.statustexts(24) else 0.0
        v.request_message(wire.mavlink.MAVLINK_MSG_ID_STATUSTEXT)
        rows = wait_until(lambda: {e.subject: e.detail for e, _ in _texts(link, 24, since)
                                   if e is not None and e.kind is Kind.TASK}.get("rings")
                          and {e.subject: e.detail for e, _ in _texts(link, 24, since)
                               if e is not None and e.kind is Kind.TASK}, 10, "the task table")
        assert set(rows) >= {"tick", "heartbeat", "sys_status", "failsafe", "link", "rings"}
        assert rows["tick"].startswith("1000 Hz") and "missed" in rows["tick"]
        st = next(v.messages(["SYS_STATUS"], timeout=5))
        assert 0 < st.load < 1000  # the tick's share of its period, 0.1 %


def test_gcs_monitor_screen_shows_operation_fault_and_alarm(fwsim_factory):
    from ground_station.telemetry import MonitorModel, run_monitor

    fw = fwsim_factory(sysid=25, clock="realtime")
    console = Console(record=True, width=100, file=io.StringIO(), color_system=None)
    model, stop = MonitorModel(), threading.Event()
    with connect(connect=[fw.endpoint]) as link:
        v = link.vehicle(25, timeout=30)
        th = threading.Thread(target=run_monitor, kwargs=dict(
            link=link, console=console, refresh=0.1, model=model, stop=stop), daemon=True)
        th.start()
        v.param_set("OPS_PROFILE", 1)
        # a baseline far above the d4 of this motion: the first window raises the alarm
        v.param_set("LKM_BASE", 0.5)
        v.param_set("SIM_LEAK_KI", 1e-8)
        wait_until(lambda: 25 in model.vehicles and model.vehicles[25].alarm
                   and model.vehicles[25].operation.fault == "SIM_LEAK_KI", 30,
                   "alarm and fault on the screen's model")
        stop.set()
        th.join(timeout=20)
    screen = console.export_text()
    row = next(ln for ln in screen.splitlines() if "SIM_LEAK_KI" in ln)
    assert "alternating_step" in row and "1e-08 (was 0)" in row and " t " in row

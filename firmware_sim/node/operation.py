"""Realtime operation on the node: the Python side of the compiled loop's continuous run.

With ``--clock realtime`` the compiled loop (:mod:`firmware_sim.rt`) ticks from start
to exit. This mixin is what the node does about it on each pass of its Python loop
(:meth:`OperationControl.operation_pass`):

* it reads the loop's rings: operation samples become full-rate telemetry
  (``array_id`` 0, the loop's own tick), operation monitor windows feed the one
  :class:`~firmware_sim.leak_monitor.LeakMonitor` (LEAK_D4 / LEAK_DEL with the window's
  tick, alarms), the loop's events become STATUSTEXT: ``injected`` (a SIM_* set took
  effect, at that tick), ``operation`` (what the loop does now, from which tick);
* a parameter set (:meth:`_param_changed`) rebuilds the part of the operation it
  changes and queues it for the loop's next tick; while an experiment holds the loop
  the change waits for the hand-back, so an experiment keeps the settings it started
  with (its record says which) and a fault enters the operation when it resumes;
* the failsafe holds the present position in closed loop, monitor running.

Nothing here waits for the loop: a full command ring or busy slots
(:class:`~firmware_sim.rt.loop.LoopBusy`) leave the change queued for the next pass.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_sim.rt.operation import FAULT_GROUPS, GROUPS, OPS_PROFILES, groups_of
from shared import wire
from shared.events import Kind
from shared.records import RECORD_COLUMNS
from shared.wire import mavlink

_HOLD_SUBJECTS = {"profile": "hold", "failsafe": "failsafe_hold", "trip": "trip_hold"}
_TRIPS = {1: "error envelope", 2: "valve saturated too long", 3: "end stop"}


class _SampleStream:
    """Operation rows waiting to go out as whole DEBUG_FLOAT_ARRAY batches."""

    def __init__(self) -> None:
        self.first = -1  # tick of the first row held
        self.held = np.zeros((0, len(wire.SAMPLE_CHANNELS)))

    def batches(self, k: np.ndarray, chans: np.ndarray) -> list[dict]:
        """Add rows (ticks ``k``, channels) and return the whole batches now complete."""
        out: list[dict] = []
        if k.size and self.held.shape[0] and k[0] != self.first + self.held.shape[0]:
            out += self._pack(self.held.shape[0])  # a gap (an experiment ran): send the rest
        if k.size:
            if not self.held.shape[0]:
                self.first = int(k[0])
            self.held = np.concatenate([self.held, chans])
        whole = self.held.shape[0] // wire.SAMPLES_PER_BATCH * wire.SAMPLES_PER_BATCH
        return out + self._pack(whole)

    def _pack(self, n: int) -> list[dict]:
        if n <= 0:
            return []
        part, self.held = self.held[:n], self.held[n:]
        out = wire.pack_samples(self.first, 0, [part[:, i] for i in range(part.shape[1])])
        self.first += n
        return out

    def flush(self) -> list[dict]:
        """The rows held, as a last (short) batch."""
        return self._pack(self.held.shape[0])

    def clear(self) -> None:
        self.held = self.held[:0]


class OperationControl:
    """Realtime operation: parameters to the loop, the loop's rings to the link."""

    loop: Any = None  # firmware_sim.rt.loop.RealtimeLoop once it runs
    _loop_starting: Any = None  # the loop, started on another thread, not yet taken over

    def _init_operation(self) -> None:
        self._ops_dirty: dict[str, list[tuple[str, Any]]] = {}  # group -> [(name, old)]
        self._ops_failsafe_sent = False
        self._ops_stream = _SampleStream()
        self._ops_load_mark = (0, 0)  # (busy ns, ticks) at the last SYS_STATUS

    def loop_started(self, loop) -> None:
        """Called once ``loop`` ticks; the node takes it over on its next pass."""
        self._loop_starting = loop
        self.wakeup.set()

    def stop_loop(self) -> None:
        """Stop the realtime loop (at exit), whether or not the node took it over yet."""
        loop = self.loop or self._loop_starting
        if loop is not None:
            loop.stop()

    def _attach_loop(self, loop) -> None:
        self.loop = loop
        self._loop_starting = None
        self.event(Kind.LOOP, "started", f"{loop.policy}, 1 kHz, spin {loop.spin_us:g} us")
        self.engine_ready.set()  # a pending RUN_EXPERIMENT can start now
        # what was set while the loop was loading, and the reference it starts on
        self._ops_apply()
        if int(self.params["OPS_PROFILE"]):
            self._ops_reference_event(0)

    # --- parameters -> loop --------------------------------------------------------
    def _param_changed(self, name: str, old) -> None:
        """A set of ``name`` (from ``old``) was accepted and stored."""
        if self.clock != "realtime":
            return
        if name in ("LKM_THR", "LKM_BASE"):
            self._new_monitor()  # the LeakMonitor runs all the time: apply at once
        for group in groups_of([name]):
            self._ops_dirty.setdefault(group, []).append((name, old))
        self._ops_apply()

    def _params_replaced(self, old: dict) -> None:
        """PREFLIGHT_STORAGE loaded or reset the whole table."""
        for name, value in self.params.as_dict().items():
            if old.get(name) != value:
                self._param_changed(name, old.get(name))

    def _ops_apply(self) -> None:
        from firmware_sim.rt.loop import LoopBusy

        loop = self.loop
        if loop is None or self.run is not None or not self._ops_dirty:
            return  # not yet / an experiment holds the loop: at the hand-back
        params = self.params.as_dict()
        for group in groups_of(list(GROUPS)):
            changes = self._ops_dirty.get(group)
            if changes is None:
                continue
            try:
                loop.set_operation(params, [group], note=(group, changes))
            except LoopBusy:
                return  # the rest on the next pass
            except ValueError as exc:  # a setting the loop cannot hold: say so, keep running
                self.log(f"operation: {group} not changed: {exc}")
            del self._ops_dirty[group]

    # --- loop -> link --------------------------------------------------------------------
    def operation_pass(self, now: float) -> None:  # noqa: ARG002  (the pass's wall time)
        """Read the loop's rings and report (see the module docstring)."""
        if self._loop_starting is not None:
            self._attach_loop(self._loop_starting)
        loop = self.loop
        if loop is None:
            return
        if self.failsafe != self._ops_failsafe_sent:
            from firmware_sim.rt.loop import LoopBusy

            try:
                loop.failsafe(self.failsafe, note=("failsafe", self.failsafe))
                self._ops_failsafe_sent = self.failsafe
            except LoopBusy:
                pass
        with self.tasks.timed("rings"):
            out = loop.pump()
            self._ops_samples(out.rows)
            for k, rms in out.windows:
                self._monitor_events(self._monitor.feed(rms), t_ms=k)
            for ev in out.events:
                self._loop_event(ev)
        self._ops_apply()

    def _ops_samples(self, rows: np.ndarray) -> None:
        from firmware_sim.rt import layout as L

        if not self.streams.samples:
            self._ops_stream.clear()
            return
        cols = [L.SM_COL0 + RECORD_COLUMNS.index(c) for c in wire.SAMPLE_CHANNELS]
        batches = self._ops_stream.batches(rows[:, L.SM_K].astype(np.int64), rows[:, cols])
        if self.run is not None:
            # an experiment holds the loop: the operation's last rows go out before its
            # samples do, so each stream tiles its own time
            batches += self._ops_stream.flush()
        for fields in batches:
            self.send(self.mav.debug_float_array_encode(**fields))

    def _loop_event(self, ev) -> None:
        t = ev.k / 1000.0
        if ev.kind == "applied":
            group, changes = ev.note
            if group == "experiment":
                self.event(Kind.OPERATION, "experiment", f"record {changes}", t=t)
            elif group == "failsafe":
                if not changes:  # the failsafe is over: the reference again (a hold says so)
                    self._ops_reference_event(ev.k)
            elif group in FAULT_GROUPS:
                for name, old in changes:
                    self.event(Kind.INJECTED, name, f"{_num(self.params[name])} (was "
                               f"{_num(old)})", t=t)
            elif group == "reference":
                self._ops_reference_event(ev.k)
        elif ev.kind == "hold":
            detail = f"position {ev.value * 1e3:.3f} mm"
            severity = None
            if ev.reason == "trip":
                detail += f" after {_TRIPS.get(ev.code, 'a safety trip')} (set OPS_PROFILE " \
                          "to resume)"
                severity = mavlink.MAV_SEVERITY_WARNING
            self.event(Kind.OPERATION, _HOLD_SUBJECTS.get(ev.reason, "hold"), detail, t=t,
                       severity=severity)
        elif ev.kind == "underrun":
            self.log(f"realtime loop: experiment inputs ran out at tick {ev.k}")

    def _ops_reference_event(self, k: int) -> None:
        profile = int(self.params["OPS_PROFILE"])
        if profile == 0 or self.failsafe:
            return  # the loop's hold event says where it holds
        self.event(Kind.OPERATION, OPS_PROFILES[profile],
                   f"{float(self.params['OPS_AMP']) * 1e3:g} mm, period "
                   f"{float(self.params['OPS_PERIOD']):g} s", t=k / 1000.0)

    def _experiment_handed_back(self, exp) -> None:
        """An experiment the loop ran has ended: say what the operation resumed (a hold
        says so itself, with the position it holds)."""
        if getattr(exp, "start_tick", None) is not None:
            self._ops_reference_event(exp.start_tick + exp.tick)

    # --- state for HEARTBEAT / SYS_STATUS ----------------------------------------------------
    def _ops_custom_mode(self) -> int:
        ctl = int(self.params["CTL_MODE"])
        if self.loop is None:
            return ctl
        return wire.custom_mode(ctl, self.loop.ops_state(), int(self.params["OPS_PROFILE"]))

    def _ops_load(self) -> int:
        """SYS_STATUS ``load``: the loop's busy time per tick since the last one, 0.1 %."""
        if self.loop is None:
            return 0
        busy, ticks = self.loop.busy_counters()
        busy0, ticks0 = self._ops_load_mark
        self._ops_load_mark = (busy, ticks)
        if ticks <= ticks0:
            return 0
        return min(1000, int(round((busy - busy0) / ((ticks - ticks0) * 1e6) * 1000)))

    def _task_rows(self) -> list[dict]:
        """The task table: the compiled tick first (when it runs), then the Python tasks."""
        rows = self.tasks.report()
        if self.loop is not None:
            t = self.loop.timing()
            rows.insert(0, {"name": "tick", "rate_hz": 1000.0,
                            "budget_us": self.loop.budget_us, "max_us": t["tick_busy_max_us"],
                            "runs": t["realtime_ticks"], "overruns": t["tick_overruns"],
                            "missed": t["realtime_missed_ticks"],
                            "jitter_p99_us": t["realtime_jitter_p99_us"],
                            "jitter_max_us": t["realtime_jitter_max_us"]})
        return rows

    def _send_task_report(self, to=None) -> None:
        """One ``task`` event per row of the task table (REQUEST_MESSAGE of STATUSTEXT)."""
        for row in self._task_rows():
            rate = row["rate_hz"]
            detail = (f"{'on demand' if rate is None else f'{rate:g} Hz'}, budget "
                      f"{row['budget_us']:g} us, runs {row['runs']}, overruns "
                      f"{row['overruns']}, max {row['max_us']:.0f} us")
            if "missed" in row:
                detail += (f", missed {row['missed']}, jitter p99 {row['jitter_p99_us']:g} us "
                           f"max {row['jitter_max_us']:.0f} us")
            self.event(Kind.TASK, row["name"], detail, to=to)


def _num(value) -> str:
    if value is None:
        return "-"
    v = float(value)
    return f"{int(v)}" if math.isfinite(v) and v == int(v) and abs(v) < 1e9 else f"{v:g}"

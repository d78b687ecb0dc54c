"""The telemetry view behind ``gcs monitor``: a model fed MAVLink messages, and its screen.

:class:`MonitorModel` is pure: ``feed(msg, t)`` takes one pymavlink message
with the time it was received (wall clock live, the tlog stamp in a replay),
and :meth:`MonitorModel.snapshot` gives the view as a JSON-able dict. Because
the model sees nothing but messages and their stamps, a replayed tlog builds
the same view as the live session that recorded it.

:func:`render` turns a model into a rich renderable (tables, unicode-block
sparklines, an event pane); :func:`run_monitor` drives a model from a live
link, :func:`run_replay` from a tlog. Both either redraw a ``rich.live.Live``
screen or stream one JSON line per refresh.

What is shown per firmware (sysid, compid 1)
    mode (controller mode CTL_MODE: HEARTBEAT custom_mode or PARAM_VALUE; firmware
    state: HEARTBEAT system_status, critical = failsafe), gains
    rho = [Kp, Ki, Kd, lambda, mu] (PARAM_VALUE FOPID_*),
    experiment progress (COMMAND_ACK of RUN_EXPERIMENT), the last values and
    sparklines of r_f, y, e_r and u (DEBUG_FLOAT_ARRAY sample batches, see
    :func:`shared.wire.unpack_samples`), LEAK_D4 / LEAK_DEL (NAMED_VALUE_FLOAT)
    and the leakage alarm, the failsafe state, and link health: frames/s over
    the last :attr:`MonitorModel.rate_window` seconds, loss from the MAVLink
    sequence numbers, and latency: half the round trip from a request the ground
    station sent (PARAM_REQUEST_READ, see :func:`param_ping`) to its PARAM_VALUE.
    Requests count only when the model is fed the ground station's own frames too,
    as :class:`FrameTap` and a tlog do.
STATUSTEXT messages go to the event pane, with their severity (long ones, sent
in 50-byte chunks sharing an id, joined first). The leakage alarm and the
failsafe follow the firmware's own STATUSTEXTs (``LKM ALARM...`` / ``LKM alarm
cleared...``, ``FAILSAFE...`` / ``FAILSAFE cleared...``) and, for the failsafe,
the heartbeat state.

Units: SI inside (m, V, s); the screen shows mm, um (d4), V, ms.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np
from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from ground_station.controller_params import GAIN_PARAMS
from shared import wire

__all__ = [
    "SPARK_BLOCKS",
    "sparkline",
    "LinkHealth",
    "Event",
    "VehicleView",
    "MonitorModel",
    "render",
    "render_text",
    "FrameTap",
    "param_ping",
    "MonitorRun",
    "run_monitor",
    "run_replay",
]

#: eight unicode blocks, lowest first
SPARK_BLOCKS = "▁▂▃▄▅▆▇█"

#: controller modes (CTL_MODE)
CTL_MODES = {0: "FOPID", 1: "QFT", 2: "PID", 3: "open loop"}
#: firmware state from HEARTBEAT system_status (MAV_STATE)
MAV_STATES = {
    0: "uninit",
    1: "boot",
    2: "calibrating",
    3: "standby",
    4: "active",
    5: "critical",
    6: "emergency",
    7: "poweroff",
    8: "terminating",
}
#: STATUSTEXT severities (MAV_SEVERITY)
SEVERITIES = {
    0: "EMERG",
    1: "ALERT",
    2: "CRIT",
    3: "ERROR",
    4: "WARN",
    5: "NOTICE",
    6: "INFO",
    7: "DEBUG",
}
#: traces kept per firmware (the sample-batch channels)
TRACES = wire.SAMPLE_CHANNELS
_ACK_RESULTS = {
    0: "accepted",
    1: "temporarily rejected",
    2: "denied",
    3: "unsupported",
    4: "failed",
    5: "in progress",
    6: "cancelled",
}


def sparkline(
    values: Iterable[float],
    width: int = 32,
    lo: float | None = None,
    hi: float | None = None,
) -> str:
    """Draw values as a row of unicode blocks.

    The values are cut into ``width`` consecutive buckets (fewer values than
    ``width`` give one block each); each bucket's mean picks one of the eight
    :data:`SPARK_BLOCKS` on the scale ``lo..hi`` (default: the data's range).
    A flat series draws the lowest block; NaN buckets draw a space.

    Parameters
    ----------
    values : iterable of float
    width : int
        Maximum number of characters, >= 1.
    lo, hi : float, optional
        Scale limits; values outside are clipped.
    """
    if not isinstance(width, int) or width < 1:
        raise ValueError(f"sparkline width must be an integer >= 1, got {width!r}")
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    if v.ndim != 1:
        raise ValueError(f"sparkline expects a 1-D series, got shape {v.shape}")
    if v.size == 0:
        return ""
    n = min(width, v.size)
    edges = np.linspace(0, v.size, n + 1).astype(int)
    means = np.empty(n)
    for i in range(n):
        chunk = v[edges[i] : edges[i + 1]]
        finite = chunk[np.isfinite(chunk)]
        means[i] = finite.mean() if finite.size else np.nan
    finite = means[np.isfinite(means)]
    if finite.size == 0:
        return " " * n
    lo = float(finite.min()) if lo is None else float(lo)
    hi = float(finite.max()) if hi is None else float(hi)
    span = hi - lo
    out = []
    top = len(SPARK_BLOCKS) - 1
    for m in means:
        if not np.isfinite(m):
            out.append(" ")
        elif span <= 0:
            out.append(SPARK_BLOCKS[0])
        else:
            level = int(round((min(max(m, lo), hi) - lo) / span * top))
            out.append(SPARK_BLOCKS[level])
    return "".join(out)


@dataclass
class LinkHealth:
    """Link figures of one firmware, from message stamps and sequence numbers.

    Attributes
    ----------
    frames : int
        Messages received.
    lost : int
        Messages missing from the MAVLink sequence (per component, modulo 256).
    latency_s : float or None
        Last one-way latency estimate (half a request/reply round trip).
    """

    rate_window: float = 2.0
    frames: int = 0
    lost: int = 0
    latency_s: float | None = None
    rtt_s: float | None = None
    _last_seq: dict[int, int] = field(default_factory=dict)
    _stamps: deque = field(default_factory=deque)

    def frame(self, t: float, compid: int, seq: int) -> None:
        """Count one frame received at ``t`` with sequence number ``seq``."""
        last = self._last_seq.get(compid)
        if last is not None:
            gap = (seq - last - 1) % 256
            # a gap of 255 is a repeated or reordered frame, not 255 losses
            if gap != 255:
                self.lost += gap
        self._last_seq[compid] = seq
        self.frames += 1
        self._stamps.append(t)
        self._trim(t)

    def _trim(self, now: float) -> None:
        while self._stamps and self._stamps[0] < now - self.rate_window:
            self._stamps.popleft()

    def rate(self, now: float) -> float:
        """Frames per second over the last ``rate_window`` seconds before ``now``."""
        self._trim(now)
        return len(self._stamps) / self.rate_window

    @property
    def loss_pct(self) -> float:
        """Lost frames as a percentage of frames sent (received + lost)."""
        total = self.frames + self.lost
        return 100.0 * self.lost / total if total else 0.0


@dataclass(frozen=True)
class Event:
    """One STATUSTEXT (or monitor-made) event."""

    t: float
    sysid: int
    severity: int
    text: str

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "sysid": self.sysid,
            "severity": SEVERITIES.get(self.severity, str(self.severity)),
            "text": self.text,
        }


@dataclass
class VehicleView:
    """What the monitor knows about one firmware."""

    sysid: int
    history: int
    rate_window: float
    first_seen: float = math.nan
    last_seen: float = math.nan
    last_heartbeat: float = math.nan
    system_status: int | None = None
    custom_mode: int | None = None
    params: dict[str, float] = field(default_factory=dict)
    exp_state: str = "idle"
    exp_progress: float | None = None
    exp_record: int | None = None
    leak_d4: float | None = None
    leak_del: float | None = None
    alarm: bool = False
    failsafe: bool = False
    samples: int = 0
    sample_time: float | None = None
    batches_lost: int = 0
    named: dict[str, float] = field(default_factory=dict)
    health: LinkHealth = field(init=False)
    traces: dict[str, deque] = field(init=False)
    _next_usec: int | None = None

    def __post_init__(self) -> None:
        self.health = LinkHealth(rate_window=self.rate_window)
        self.traces = {name: deque(maxlen=self.history) for name in TRACES}

    @property
    def ctl_mode(self) -> str:
        mode = self.params.get("CTL_MODE")
        if mode is None:
            return "?"
        return CTL_MODES.get(int(mode), f"mode {int(mode)}")

    @property
    def state(self) -> str:
        if self.system_status is None:
            return "?"
        return MAV_STATES.get(self.system_status, str(self.system_status))

    @property
    def gains(self) -> list[float | None]:
        return [self.params.get(name) for name in GAIN_PARAMS]

    def last(self, name: str) -> float | None:
        trace = self.traces[name]
        return float(trace[-1]) if trace else None

    def to_json(self, now: float) -> dict[str, Any]:
        return {
            "sysid": self.sysid,
            "mode": self.ctl_mode,
            "state": self.state,
            "custom_mode": self.custom_mode,
            "gains": self.gains,
            "experiment": {
                "state": self.exp_state,
                "progress": self.exp_progress,
                "record_id": self.exp_record,
            },
            "r_f": self.last("r_f"),
            "y": self.last("y"),
            "e_r": self.last("e_r"),
            "u": self.last("u"),
            "sample_time": self.sample_time,
            "samples": self.samples,
            "batches_lost": self.batches_lost,
            "leak_d4": self.leak_d4,
            "leak_del": self.leak_del,
            "alarm": self.alarm,
            "failsafe": self.failsafe,
            "link": {
                "frames": self.health.frames,
                "frames_per_s": self.health.rate(now),
                "lost": self.health.lost,
                "loss_pct": self.health.loss_pct,
                "latency_ms": None
                if self.health.latency_s is None
                else 1e3 * self.health.latency_s,
                "rtt_ms": None if self.health.rtt_s is None else 1e3 * self.health.rtt_s,
                "age_s": now - self.last_seen,
            },
        }


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return str(value).rstrip("\x00")


class MonitorModel:
    """The monitor's view of every firmware it hears, fed one message at a time.

    Parameters
    ----------
    history : int
        Samples kept per trace for the sparklines (1 kHz: 2000 = the last 2 s).
    rate_window : float
        Seconds over which frames/s is counted.
    max_events : int
        STATUSTEXT events kept.
    sysids : iterable of int, optional
        Only these firmware (default: every firmware heard).
    """

    def __init__(
        self,
        *,
        history: int = 2000,
        rate_window: float = 2.0,
        max_events: int = 200,
        sysids: Iterable[int] | None = None,
    ) -> None:
        if not isinstance(history, int) or history < 1:
            raise ValueError(f"history must be an integer >= 1 samples, got {history!r}")
        if not (rate_window > 0):
            raise ValueError(f"rate_window must be > 0 seconds, got {rate_window!r}")
        if not isinstance(max_events, int) or max_events < 1:
            raise ValueError(f"max_events must be an integer >= 1, got {max_events!r}")
        self.history = history
        self.rate_window = float(rate_window)
        self.vehicles: dict[int, VehicleView] = {}
        self.events: deque[Event] = deque(maxlen=max_events)
        self.events_total = 0
        self.counts: dict[str, int] = {}
        self.now = math.nan
        self.sysids = None if sysids is None else set(sysids)
        self._pending: dict[tuple[int, str], float] = {}
        self._text_parts: dict[tuple[int, int], list[bytes]] = {}

    def vehicle(self, sysid: int) -> VehicleView:
        """The view of firmware ``sysid`` (created on first use)."""
        view = self.vehicles.get(sysid)
        if view is None:
            view = VehicleView(sysid, self.history, self.rate_window)
            self.vehicles[sysid] = view
        return view

    def event(self, t: float, sysid: int, severity: int, text: str) -> None:
        """Append an event to the pane."""
        self.events.append(Event(t, sysid, severity, text))
        self.events_total += 1

    def feed(self, msg: Any, t: float) -> None:
        """Take one message received at ``t`` (seconds; wall clock or tlog stamps).

        Firmware messages (compid 1, sysid 1..250) update that firmware's view;
        the ground station's own (sysid 255) only open latency requests; other
        components, ``BAD_DATA`` and unknown ids are ignored.
        """
        kind = msg.get_type()
        if kind in ("BAD_DATA", "UNKNOWN"):
            return
        sysid = msg.get_srcSystem()
        compid = msg.get_srcComponent()
        if sysid == wire.GCS_SYSID:
            self._from_gcs(kind, msg, t)
            return
        if compid != wire.FW_COMPID or not 1 <= sysid <= 250:
            return
        if self.sysids is not None and sysid not in self.sysids:
            return
        self.now = t if math.isnan(self.now) else max(self.now, t)
        self.counts[kind] = self.counts.get(kind, 0) + 1
        v = self.vehicle(sysid)
        if math.isnan(v.first_seen):
            v.first_seen = t
        v.last_seen = t
        v.health.frame(t, compid, msg.get_seq())
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(v, msg, t)

    def feed_all(self, items: Iterable[tuple[Any, float]]) -> None:
        """Feed ``(msg, t)`` pairs in order."""
        for msg, t in items:
            self.feed(msg, t)

    def _from_gcs(self, kind: str, msg: Any, t: float) -> None:
        # Remember when a ground station asked for a parameter, to time the answer.
        if kind == "PARAM_REQUEST_READ":
            self._pending[(int(msg.target_system), _text(msg.param_id))] = t

    # --- per-message handlers -----------------------------------------------------

    def _on_heartbeat(self, v: VehicleView, msg: Any, t: float) -> None:
        v.last_heartbeat = t
        v.custom_mode = int(msg.custom_mode)
        if msg.base_mode & wire.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            # the firmware reports CTL_MODE as its custom mode
            v.params["CTL_MODE"] = float(msg.custom_mode)
        previous = v.system_status
        v.system_status = int(msg.system_status)
        # The firmware holds position in failsafe and says so as MAV_STATE_CRITICAL.
        failsafe = v.system_status in (5, 6)
        if failsafe != v.failsafe and previous is not None:
            self.event(t, v.sysid, 4 if failsafe else 6,
                       "failsafe entered" if failsafe else "failsafe cleared")
        v.failsafe = failsafe

    def _on_param_value(self, v: VehicleView, msg: Any, t: float) -> None:
        name = _text(msg.param_id)
        try:
            value = wire.param_from_wire(msg.param_value, msg.param_type)
        except ValueError:
            value = float(msg.param_value)
        v.params[name] = float(value)
        sent = self._pending.pop((v.sysid, name), None)
        if sent is not None and t >= sent:
            v.health.rtt_s = t - sent
            v.health.latency_s = v.health.rtt_s / 2

    def _on_command_ack(self, v: VehicleView, msg: Any, t: float) -> None:
        if msg.command != wire.CMD_RUN_EXPERIMENT:
            return
        result = int(msg.result)
        if result == 5:  # IN_PROGRESS
            v.exp_state = "running"
            v.exp_progress = float(msg.progress) if msg.progress <= 100 else None
        elif result == 0:
            v.exp_state = "done"
            v.exp_progress = 100.0
            v.exp_record = int(msg.result_param2)
        else:
            v.exp_state = _ACK_RESULTS.get(result, f"result {result}")

    def _on_debug_float_array(self, v: VehicleView, msg: Any, t: float) -> None:
        decoded = wire.unpack_samples(msg)
        if decoded is None:
            return
        times, channels = decoded
        n = times.size
        if n == 0:
            return
        # Batches tile simulated time (time_usec of the next = end of this one);
        # a jump forward is lost batches, a jump back is a new experiment.
        usec = int(msg.time_usec)
        if v._next_usec is not None and usec > v._next_usec:
            missing = (usec - v._next_usec) // 1000
            v.batches_lost += int(math.ceil(missing / wire.SAMPLES_PER_BATCH))
        v._next_usec = usec + 1000 * n
        for name in TRACES:
            v.traces[name].extend(channels[name].tolist())
        v.samples += n
        v.sample_time = float(times[-1])

    def _on_named_value_float(self, v: VehicleView, msg: Any, t: float) -> None:
        name = _text(msg.name)
        value = float(msg.value)
        v.named[name] = value
        if name == "LEAK_D4":
            v.leak_d4 = value
        elif name == "LEAK_DEL":
            v.leak_del = value

    def _on_statustext(self, v: VehicleView, msg: Any, t: float) -> None:
        text = self._assemble(v.sysid, msg)
        if text is None:
            return
        lower = text.lower()
        # The on-board monitor's events read "LKM ALARM leakage suspected: ..." and
        # "LKM alarm cleared: ..." (firmware_sim.leak_monitor.LeakMonitor).
        if "alarm" in lower and ("lkm" in lower or "leak" in lower):
            v.alarm = "clear" not in lower
        if "failsafe" in lower:
            v.failsafe = not any(w in lower for w in ("clear", "exit", "left", "off", "end"))
        self.event(t, v.sysid, int(msg.severity), text)

    def _assemble(self, sysid: int, msg: Any) -> str | None:
        """Join a long STATUSTEXT sent in 50-byte chunks sharing an ``id`` (None until done)."""
        raw = msg.text if isinstance(msg.text, bytes) else str(msg.text).encode()
        raw = raw.rstrip(b"\x00")
        if not getattr(msg, "id", 0):
            return _text(raw)
        key = (sysid, int(msg.id))
        parts = self._text_parts.setdefault(key, [])
        parts.append(raw)
        if len(raw) < 50:
            del self._text_parts[key]
            return _text(b"".join(parts))
        return None

    # --- output ----------------------------------------------------------------------

    def snapshot(self, now: float | None = None) -> dict[str, Any]:
        """The whole view as a JSON-able dict (what ``--json`` prints)."""
        now = self.now if now is None else now
        return {
            "t": now,
            "vehicles": [self.vehicles[s].to_json(now) for s in sorted(self.vehicles)],
            "events_total": self.events_total,
            "counts": dict(sorted(self.counts.items())),
        }


# --- rendering -------------------------------------------------------------------------


def _fmt(value: float | None, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value * scale:.{digits}f}"


def _gains_text(gains: list[float | None]) -> str:
    if all(g is None for g in gains):
        return "-"
    return " ".join("-" if g is None else f"{g:.4g}" for g in gains)


def _spark_width(width: int | None) -> int:
    # what is left of a terminal of `width` columns after the fixed signal columns
    return 32 if width is None else max(6, min(48, (width - 54) // 3))


def render(model: MonitorModel, now: float | None = None, *, width: int | None = None,
           events: int = 8, title: str = "gcs monitor") -> Group:
    """The monitor screen for ``model`` as a rich renderable.

    Three tables (firmware state; gains and link health; signals with
    sparklines sized to ``width`` terminal columns) and the event pane, each
    fitting 80 columns.
    """
    now = model.now if now is None else now
    spark = _spark_width(width)
    fw = Table(title=f"{title}: {len(model.vehicles)} firmware", expand=False)
    for col, just in (("sys", "right"), ("mode", "left"), ("experiment", "left"),
                      ("d4 um", "right"), ("del %", "right"), ("alarm", "center"),
                      ("failsafe", "center")):
        fw.add_column(col, justify=just, no_wrap=True)
    ln = Table(title="gains and link", expand=False)
    for col, just in (("sys", "right"), ("Kp Ki Kd lam mu", "left"), ("fr/s", "right"),
                      ("loss %", "right"), ("lat ms", "right"), ("age s", "right")):
        ln.add_column(col, justify=just, no_wrap=True)
    sig = Table(title=f"signals: last sample, sparklines over {model.history / 1000:g} s "
                "(y on the r_f..y scale, u on +-10 V)", expand=False)
    for col in ("sys", "r_f mm", "y mm", "y", "e_r mm", "e_r", "u V", "u"):
        sig.add_column(col, justify="right" if col.endswith(("mm", "V", "sys")) else "left",
                       no_wrap=True)
    for sysid in sorted(model.vehicles):
        v = model.vehicles[sysid]
        j = v.to_json(now)
        exp = v.exp_state
        if v.exp_state == "running" and v.exp_progress is not None:
            exp = f"running {v.exp_progress:.0f}%"
        elif v.exp_state == "done" and v.exp_record is not None:
            exp = f"done #{v.exp_record}"
        fw.add_row(
            str(sysid), f"{v.ctl_mode} {v.state}", exp,
            _fmt(v.leak_d4, 1e6, 2), _fmt(v.leak_del, 1.0, 1),
            Text("ALARM", style="bold red") if v.alarm else Text("ok", style="green"),
            Text("FAILSAFE", style="bold red") if v.failsafe else Text("ok", style="green"),
        )
        lat = j["link"]["latency_ms"]
        ln.add_row(
            str(sysid), _gains_text(v.gains), f"{j['link']['frames_per_s']:.0f}",
            f"{v.health.loss_pct:.1f}", "-" if lat is None else f"{lat:.1f}",
            _fmt(j["link"]["age_s"], 1.0, 1),
        )
        y, r = v.traces["y"], v.traces["r_f"]
        lo = hi = None
        if y:
            both = np.concatenate([np.asarray(y), np.asarray(r)])
            lo, hi = float(np.nanmin(both)), float(np.nanmax(both))
        sig.add_row(
            str(sysid), _fmt(v.last("r_f"), 1e3), _fmt(v.last("y"), 1e3),
            Text(sparkline(y, spark, lo, hi), style="cyan"),
            _fmt(v.last("e_r"), 1e3), Text(sparkline(v.traces["e_r"], spark), style="yellow"),
            _fmt(v.last("u"), 1.0, 2),
            Text(sparkline(v.traces["u"], spark, -10.0, 10.0), style="magenta"),
        )
    lines = Text()
    for i, ev in enumerate(list(model.events)[-events:]):
        if i:
            lines.append("\n")
        style = "red" if ev.severity <= 3 else ("yellow" if ev.severity == 4 else "")
        age = now - ev.t if math.isfinite(now) else math.nan
        lines.append(f"-{age:6.1f}s sys {ev.sysid:<3} {SEVERITIES.get(ev.severity, '?'):<6} ",
                     style="dim")
        lines.append(ev.text, style=style)
    if not model.events:
        lines.append("(no events)", style="dim")
    pane = Panel(lines, title=f"events ({model.events_total})", expand=False)
    return Group(fw, ln, sig, pane)


def render_text(model: MonitorModel, now: float | None = None, *, width: int = 160,
                **kwargs: Any) -> str:
    """The screen as plain text (what a terminal of ``width`` columns shows)."""
    console = Console(record=True, width=width, file=_NullFile(), color_system=None)
    console.print(render(model, now, width=width, **kwargs))
    return console.export_text()


class _NullFile:
    def write(self, s: str) -> int:
        return len(s)

    def flush(self) -> None:
        pass


# --- drivers ---------------------------------------------------------------------------


def _emit_json(model: MonitorModel, out: TextIO, now: float, seen_events: int) -> int:
    snap = _clean_nan(model.snapshot(now))
    new = model.events_total - seen_events
    snap["events"] = [e.to_json() for e in list(model.events)[-new:]] if new > 0 else []
    out.write(json.dumps(snap, allow_nan=False, default=_json_default) + "\n")
    out.flush()
    return model.events_total


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def _clean_nan(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean_nan(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean_nan(v) for v in obj]
    return obj


# --- live feed -------------------------------------------------------------------------


class FrameTap:
    """Sees every frame a :class:`~ground_station.link.Link` sends and receives.

    The link hands each frame, with its stamp, to ``link.tlog`` (the ``--tlog``
    recorder). The tap takes that place: it passes every frame on to what was
    there before (the link's recorder, or another tap), writes it to its own
    ``recorder`` if it has one, and decodes a copy for the monitor. So the
    monitor is fed exactly the frames and stamps its recorder holds, and a
    replay of that tlog builds the same view.
    """

    def __init__(self, recorder: Any = None, previous: Any = None) -> None:
        self.recorder = recorder
        self.previous = previous
        self._reader = wire.FrameReader(wire.new_mav(wire.GCS_SYSID, wire.GCS_COMPID))
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._frozen = False
        self.frames = 0

    @classmethod
    def install(cls, link: Any, recorder: Any = None) -> FrameTap:
        """Put a tap in ``link``'s frame-recorder slot and return it.

        ``recorder`` (a :class:`ground_station.tlog_writer.TlogWriter`), if
        given, records what this tap feeds its monitor.
        """
        tap = cls(recorder, link.tlog)
        link.tlog = tap
        return tap

    def write(self, frame: bytes, t: float | None = None) -> None:
        """Take one frame (the recorder's interface), stamped now unless ``t`` is given."""
        # A tlog keeps whole microseconds and is read back as usec * 1e-6: stamp the
        # model with that very number, and hand recorders a time that truncates to it.
        usec = int((time.time() if t is None else t) * 1e6)
        t_rec = (usec + 0.5) * 1e-6
        if self.previous is not None:
            self.previous.write(frame, t_rec)
        with self._lock:
            if self._frozen:
                return
            if self.recorder is not None:
                self.recorder.write(frame, t_rec)
            pairs = self._reader.feed(frame, whole=True)
            self.frames += 1
            for _, msg in pairs:
                self._queue.put((msg, usec * 1.0e-6))

    def freeze(self) -> None:
        """Take no more frames: what was recorded is then exactly what was queued."""
        with self._lock:
            self._frozen = True

    def uninstall(self, link: Any) -> None:
        """Give ``link`` back what its recorder slot held, and close our recorder."""
        self.freeze()
        link.tlog = self.previous
        if self.recorder is not None:
            self.recorder.close()

    def drain(self, model: MonitorModel) -> int:
        """Feed every message taken so far to ``model`` (in arrival order)."""
        n = 0
        while True:
            try:
                msg, t = self._queue.get_nowait()
            except queue.Empty:
                return n
            model.feed(msg, t)
            n += 1

    def close(self) -> None:
        """The link closes while the tap is in place: close what it writes to."""
        self.freeze()
        for rec in (self.previous, self.recorder):
            if rec is not None:
                rec.close()


def param_ping(link: Any, sysid: int, name: str = "FOPID_KP") -> None:
    """Ask firmware ``sysid`` for one parameter without waiting for the answer.

    The PARAM_VALUE that answers refreshes the view's gains and, paired with
    this request in the model, gives the link latency.
    """
    link.send(
        wire.mavlink.MAVLink_param_request_read_message(
            sysid, wire.FW_COMPID, name.encode(), -1),
        sysid,
    )


def _setup_vehicle(link: Any, sysid: int, samples: bool, notes: list[str],
                   on_ready: Callable[[int], None] | None) -> None:
    """Switch on the telemetry the screen needs and ask for the gains (own thread)."""
    from ground_station.errors import GcsError

    try:
        vehicle = link.vehicle(sysid, timeout=5.0)
        # mode and state at once, not at the next 1 Hz heartbeat
        vehicle.request_message(wire.mavlink.MAVLINK_MSG_ID_HEARTBEAT)
        if samples:
            vehicle.set_message_interval("DEBUG_FLOAT_ARRAY", 1000.0)
        vehicle.set_message_interval("NAMED_VALUE_FLOAT", 1.0)
        for name in GAIN_PARAMS:
            param_ping(link, sysid, name)
    except GcsError as exc:
        notes.append(f"sys {sysid}: telemetry not switched on: {exc}")
    if on_ready is not None:
        on_ready(sysid)


@dataclass
class MonitorRun:
    """What a monitor run leaves: the model, and how it was fed."""

    model: MonitorModel
    lines: int = 0
    tap: FrameTap | None = None
    notes: list[str] = field(default_factory=list)


@contextlib.contextmanager
def _screen(console: Console | None, json_out: TextIO | None):
    """A rich Live screen on ``console`` (None under ``--json``)."""
    if json_out is not None:
        yield None
        return
    console = console or Console()
    with Live(console=console, auto_refresh=False, transient=False,
              redirect_stdout=False, redirect_stderr=False) as live:
        yield live
    if not console.is_terminal:
        # off a terminal rich prints the last screen once, without a final newline
        console.line()


def run_monitor(
    link: Any,
    *,
    duration: float | None = None,
    sysid: int | None = None,
    json_out: TextIO | None = None,
    console: Console | None = None,
    refresh: float = 0.25,
    json_interval: float = 1.0,
    ping_interval: float = 1.0,
    samples: bool = True,
    tlog: Any = None,
    model: MonitorModel | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[int], None] | None = None,
) -> MonitorRun:
    """Watch the firmware on ``link`` until ``duration`` wall seconds have passed.

    Every firmware the link finds (liveliness on zenoh, heartbeats on plain
    MAVLink), or only ``sysid``, gets its sample batches and monitor values
    switched on and its gains asked for; then the screen is redrawn every
    ``refresh`` s (rich Live on ``console``), or, with ``json_out``, one JSON
    line (:meth:`MonitorModel.snapshot` plus the new ``events``) is written
    every ``json_interval`` s and once at the end.

    Parameters
    ----------
    link : ground_station.link.Link
        An open link; a :class:`FrameTap` is installed in it.
    duration : float, optional
        Wall seconds to run (None: until ``stop`` is set or Ctrl-C).
    samples : bool
        Switch on the full-rate sample batches (SET_MESSAGE_INTERVAL).
    tlog : path, optional
        Record to this tlog exactly the frames the monitor is fed (from the
        moment it starts to its last screen), so ``run_replay`` of it rebuilds
        the same model.
    stop : threading.Event, optional
        Set it to end the run (from another thread).
    on_ready : callable, optional
        Called with each firmware's sysid once its telemetry is switched on.
    """
    for name, value in (("refresh", refresh), ("json_interval", json_interval),
                        ("ping_interval", ping_interval)):
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} must be a finite number of seconds > 0, got {value!r}")
    if duration is not None and not (duration >= 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be a finite number of seconds >= 0, got {duration!r}")
    model = model or MonitorModel(sysids=None if sysid is None else [sysid])
    recorder = None
    if tlog is not None:
        from ground_station.tlog_writer import TlogWriter

        recorder = TlogWriter(tlog)
    tap = FrameTap.install(link, recorder)
    run = MonitorRun(model, tap=tap)
    stop = stop or threading.Event()
    started: set[int] = set()
    t_start = time.monotonic()
    next_json = t_start + json_interval
    next_ping = t_start + ping_interval
    seen_events = 0
    with _screen(console, json_out) as live:
        while True:
            now_mono = time.monotonic()
            for s in link.vehicles():
                if s not in started and (sysid is None or s == sysid):
                    started.add(s)
                    threading.Thread(
                        target=_setup_vehicle, args=(link, s, samples, run.notes, on_ready),
                        daemon=True, name=f"monitor-setup-{s}").start()
            if now_mono >= next_ping:
                next_ping += ping_interval
                for s in sorted(started):
                    try:
                        param_ping(link, s)
                    except Exception as exc:  # a send failure shows as silence, not a crash
                        run.notes.append(f"sys {s}: ping failed: {exc}")
            done = stop.is_set() or (duration is not None and now_mono - t_start >= duration)
            if done:
                tap.freeze()
            tap.drain(model)
            now = time.time()
            if live is not None:
                live.update(_live_view(model, now, run.notes, live.console.width),
                            refresh=True)
            elif done or now_mono >= next_json:
                next_json += json_interval
                seen_events = _emit_json(model, json_out, now, seen_events)
                run.lines += 1
            if done:
                break
            stop.wait(refresh)
    tap.uninstall(link)
    if not model.vehicles:
        name = getattr(getattr(link, "transport", None), "name", "the link")
        which = "firmware" if sysid is None else f"firmware sysid {sysid}"
        run.notes.append(f"no {which} heard on {name} (is fwsim running? same "
                         "--connect/--listen/--mavlink?)")
    return run


def _live_view(model: MonitorModel, now: float, notes: list[str], width: int) -> Group:
    view = render(model, now, width=width)
    if notes:
        return Group(view, Text("\n".join(notes[-3:]), style="dim"))
    return view


def run_replay(
    path: Any,
    *,
    speed: float = 1.0,
    step: float | None = None,
    wait_step: Callable[[float], bool] | None = None,
    duration: float | None = None,
    sysid: int | None = None,
    json_out: TextIO | None = None,
    console: Console | None = None,
    refresh: float = 0.25,
    skip: int = 0,
    model: MonitorModel | None = None,
) -> MonitorRun:
    """Replay a tlog through the monitor: the screen (or JSON lines) as it was live.

    Log time drives everything: the screen is redrawn (or a JSON line written)
    every ``refresh`` seconds of log time, paced at ``speed`` log seconds per
    wall second, or after each ``step`` seconds of log time when stepping
    (``wait_step(log_time)`` returns False to stop; by default it waits for
    Enter on stdin). The last frame drawn shows the whole log.

    Parameters
    ----------
    path : path
        The ``.tlog``.
    skip : int
        Leave out the first ``skip`` messages of the log.
    """
    from ground_station.tlog import iter_tlog, replay

    model = model or MonitorModel(sysids=None if sysid is None else [sysid])
    run = MonitorRun(model)
    seen = [0]

    def items():
        for i, item in enumerate(iter_tlog(path)):
            if i >= skip:
                yield item

    with _screen(console, json_out) as live:
        def show(t_log: float) -> None:
            if live is not None:
                live.update(render(model, t_log, width=live.console.width,
                                   title="gcs monitor (replay)"), refresh=True)
            else:
                seen[0] = _emit_json(model, json_out, t_log, seen[0])
                run.lines += 1

        stopped = [False]

        def stepper(t_log: float) -> bool:
            show(t_log)
            go_on = (wait_step or _wait_enter)(t_log)
            stopped[0] = not go_on
            return go_on

        replay(
            items(), lambda it: model.feed(it.msg, it.t), speed=speed, step=step,
            wait_step=stepper if step is not None else None,
            on_tick=show if step is None else None, tick=refresh, duration=duration,
        )
        if step is not None and not stopped[0] and not math.isnan(model.now):
            show(model.now)  # the end of the log
    return run


def _wait_enter(t_log: float) -> bool:
    """Wait for Enter on stdin; end of input (or 'q') stops the replay."""
    line = sys.stdin.readline()
    return bool(line) and line.strip().lower() != "q"

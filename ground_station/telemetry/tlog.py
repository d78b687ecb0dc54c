"""Reading and replaying ``.tlog`` telemetry logs.

A tlog is what MAVProxy, QGroundControl and ``gcs --tlog`` write: each MAVLink
frame preceded by its receive time, a big-endian ``uint64`` of microseconds
since the Unix epoch. pymavlink's ``mavlogdump.py`` reads the same files; this
module reads them through the same parser (:func:`pymavlink.mavutil.mavlink_connection`
on a file name), so what ``gcs`` sees in a log is what ``mavlogdump.py`` counts.
The writer lives in :mod:`ground_station.telemetry.tlog_writer`.

Conventions
-----------
- Times are the tlog's receive stamps, in seconds since the Unix epoch (float).
- Corrupt stretches are skipped (robust parsing) and counted as ``BAD_DATA``;
  they are left out of what is returned unless asked for.
- Replay paces the log on a wall clock (``speed`` times faster than recorded)
  or steps through it a slice of log time at a time; either way each message
  is handed over with its recorded stamp, so whatever consumes a replay sees
  exactly what it saw live.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# The project speaks MAVLink 2 only; choose the v2 dialect modules before
# pymavlink picks v1 (it would switch on the first v2 frame anyway).
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from ground_station.errors import GcsError  # noqa: E402

__all__ = [
    "TlogError",
    "TlogMessage",
    "iter_tlog",
    "read_tlog",
    "message_counts",
    "replay",
    "samples_from_messages",
]


class TlogError(GcsError):
    """A tlog file is missing, unreadable or holds no MAVLink frame."""


@dataclass(frozen=True)
class TlogMessage:
    """One message of a tlog.

    Attributes
    ----------
    t : float
        Receive time stamped in the log, seconds since the Unix epoch.
    msg : pymavlink message
        The decoded message (``get_type()``, ``get_srcSystem()``, fields...).
    """

    t: float
    msg: Any

    @property
    def type(self) -> str:
        """The message type name, e.g. ``"HEARTBEAT"``."""
        return self.msg.get_type()


def _check_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise TlogError(f"tlog file {str(p)!r} does not exist")
    if not p.is_file():
        raise TlogError(f"expected a tlog file, got {str(p)!r} which is not a regular file")
    return p


def iter_tlog(
    path: str | os.PathLike,
    *,
    types: Iterable[str] | None = None,
    include_bad: bool = False,
) -> Iterator[TlogMessage]:
    """Yield the messages of a tlog in file order.

    Parameters
    ----------
    path : path
        The ``.tlog`` file.
    types : iterable of str, optional
        Only these message types (e.g. ``{"HEARTBEAT", "STATUSTEXT"}``).
    include_bad : bool
        Also yield the ``BAD_DATA`` pseudo-messages for corrupt bytes.

    Raises
    ------
    TlogError
        The file is missing, or it is not empty and holds no valid MAVLink frame.
    """
    p = _check_path(path)
    wanted = None if types is None else set(types)
    size = p.stat().st_size
    conn = mavutil.mavlink_connection(str(p), robust_parsing=True)
    good = 0
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if not include_bad:
                    continue
            else:
                good += 1
            if wanted is not None and kind not in wanted:
                continue
            yield TlogMessage(float(msg._timestamp), msg)
    finally:
        conn.close()
    if size > 0 and good == 0:
        raise TlogError(
            f"expected a MAVLink tlog (8-byte time stamp + MAVLink frame, repeated), "
            f"but {str(p)!r} ({size} bytes) holds no valid MAVLink frame"
        )


def read_tlog(
    path: str | os.PathLike, *, types: Iterable[str] | None = None
) -> list[TlogMessage]:
    """All messages of a tlog as a list (see :func:`iter_tlog`)."""
    return list(iter_tlog(path, types=types))


def message_counts(path: str | os.PathLike) -> Counter[str]:
    """Count the valid messages of a tlog by type, as ``mavlogdump.py`` lists them."""
    return Counter(m.type for m in iter_tlog(path))


def replay(
    messages: Iterable[TlogMessage],
    sink: Callable[[TlogMessage], None],
    *,
    speed: float = 1.0,
    step: float | None = None,
    wait_step: Callable[[float], bool] | None = None,
    on_tick: Callable[[float], None] | None = None,
    tick: float = 0.25,
    duration: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Hand the messages of a log to ``sink`` at their recorded pace.

    Parameters
    ----------
    messages : iterable of TlogMessage
        In log order (e.g. :func:`iter_tlog`).
    sink : callable
        Called with each message.
    speed : float
        Log seconds per wall second (1 = as recorded, 10 = ten times faster,
        ``math.inf`` = no waiting). Ignored when stepping.
    step : float, optional
        Step through the log instead: after each ``step`` seconds of log time
        call ``wait_step(log_time)``; it returns False to stop.
    wait_step : callable, optional
        Required with ``step`` (e.g. wait for the Enter key).
    on_tick : callable, optional
        Called with the current log time every ``tick`` seconds of log time
        (and once at the end), e.g. to redraw a screen.
    tick : float
        Log seconds between ``on_tick`` calls.
    duration : float, optional
        Stop after this many wall seconds.
    clock, sleep : callable
        Wall clock and sleep (replaceable to make pacing testable).

    Returns
    -------
    int
        The number of messages handed to ``sink``.
    """
    if not (speed > 0):
        raise TlogError(f"replay speed must be > 0 (log seconds per wall second), got {speed!r}")
    if step is not None:
        if not (step > 0 and math.isfinite(step)):
            raise TlogError(f"replay step must be a finite number of seconds > 0, got {step!r}")
        if wait_step is None:
            raise TlogError("replay with step= needs wait_step= to wait between steps")
    if not (tick > 0 and math.isfinite(tick)):
        raise TlogError(f"replay tick must be a finite number of seconds > 0, got {tick!r}")
    n = 0
    wall0 = clock()
    t0 = None
    next_tick = None
    next_step = None
    last_t = None
    for item in messages:
        if t0 is None:
            t0 = item.t
            next_tick = t0 + tick
            next_step = t0 + step if step is not None else None
        if duration is not None and clock() - wall0 >= duration:
            break
        # Ticks and steps fall due before the message that passes them, so a
        # screen drawn at log time T shows exactly the messages stamped < T.
        while on_tick is not None and item.t >= next_tick:
            on_tick(next_tick)
            next_tick += tick
        if next_step is not None and item.t >= next_step:
            if not wait_step(next_step):
                return n
            while item.t >= next_step:
                next_step += step
        elif step is None and math.isfinite(speed):
            due = wall0 + (item.t - t0) / speed
            delay = due - clock()
            if delay > 0:
                sleep(delay)
        sink(item)
        last_t = item.t
        n += 1
    if on_tick is not None and last_t is not None:
        on_tick(last_t)
    return n


def samples_from_messages(
    items: Iterable[TlogMessage], sysid: int | None = None
) -> dict[int, dict[str, Any]]:
    """Gather the full-rate sample batches of a log per firmware.

    Returns ``{sysid: {"t": array, "record": array, "r_f": array, "y": ...,
    "e_r": ..., "u": ..., "named": {NAME: (t_rx array, value array)}}}``: the
    samples on their simulated time axis (DEBUG_FLOAT_ARRAY,
    :func:`shared.wire.unpack_samples`; each experiment starts again at 0),
    the record id each sample belongs to (the batch's ``array_id``), and the
    NAMED_VALUE_FLOAT series (LEAK_D4, LEAK_DEL...) on the log's receive time,
    relative to the first message of that firmware.
    """
    import numpy as np

    from shared import wire

    acc: dict[int, dict[str, Any]] = {}
    for item in items:
        msg = item.msg
        src = msg.get_srcSystem()
        if msg.get_srcComponent() != wire.FW_COMPID or (sysid is not None and src != sysid):
            continue
        kind = msg.get_type()
        entry = acc.setdefault(
            src, {"t0": item.t,
                  "chunks": {c: [] for c in ("t", "record", *wire.SAMPLE_CHANNELS)},
                  "named": {}}
        )
        if kind == "DEBUG_FLOAT_ARRAY":
            decoded = wire.unpack_samples(msg)
            if decoded is None:
                continue
            t, channels = decoded
            entry["chunks"]["t"].append(t)
            entry["chunks"]["record"].append(np.full(t.size, float(msg.array_id)))
            for c in wire.SAMPLE_CHANNELS:
                entry["chunks"][c].append(channels[c])
        elif kind == "NAMED_VALUE_FLOAT":
            name = msg.name.decode(errors="replace") if isinstance(msg.name, bytes) else msg.name
            series = entry["named"].setdefault(name.rstrip("\x00"), ([], []))
            series[0].append(item.t - entry["t0"])
            series[1].append(float(msg.value))
    out: dict[int, dict[str, Any]] = {}
    for src, entry in sorted(acc.items()):
        res: dict[str, Any] = {}
        for c, chunks in entry["chunks"].items():
            res[c] = np.concatenate(chunks) if chunks else np.zeros(0)
        res["named"] = {k: (np.asarray(a), np.asarray(b)) for k, (a, b) in entry["named"].items()}
        out[src] = res
    return out

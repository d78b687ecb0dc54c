"""Reading and replaying tlogs, checked against pymavlink's own ``mavlogdump.py``.

Logs here are written by hand in the tlog layout (8-byte big-endian
microsecond stamp, then one MAVLink 2 frame) so the reader is checked against
the format itself; ``tests/test_monitor_cli.py`` checks logs written by
``gcs --tlog`` against real fwsim processes.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from ground_station.errors import GcsError
from ground_station.telemetry.tlog import (
    TlogError,
    TlogMessage,
    iter_tlog,
    message_counts,
    read_tlog,
    replay,
    samples_from_messages,
)
from shared import wire

M = wire.mavlink
MAVLOGDUMP = Path(sys.executable).with_name("mavlogdump.py")
T0_US = 1_765_000_000_000_000


def mavlogdump_counts(path: Path) -> Counter:
    """Message counts by type as pymavlink's mavlogdump.py reads the file."""
    out = subprocess.run(
        [sys.executable, str(MAVLOGDUMP), "--format", "json", "--no-bad-data", "--robust",
         str(path)],
        capture_output=True, text=True, check=True, timeout=60,
    ).stdout
    return Counter(json.loads(line)["meta"]["type"] for line in out.splitlines() if line.strip())


def write_tlog(path: Path, frames: list[tuple[int, bytes]]) -> Path:
    with path.open("wb") as fh:
        for usec, frame in frames:
            fh.write(struct.pack(">Q", usec) + frame)
    return path


def firmware_frames(sysid: int = 3, n_batches: int = 5) -> tuple[list[tuple[int, bytes]], dict]:
    """Heartbeats, sample batches, monitor values and a STATUSTEXT, 10 ms apart."""
    mav = wire.new_mav(sysid, wire.FW_COMPID)
    rng = np.random.default_rng(1)
    n = n_batches * wire.SAMPLES_PER_BATCH
    chans = [rng.normal(size=n) * 1e-3 for _ in wire.SAMPLE_CHANNELS]
    msgs = [M.MAVLink_heartbeat_message(0, 0, 0, 0, 3, 3)]
    msgs += [M.MAVLink_debug_float_array_message(**f) for f in wire.pack_samples(0, 2, chans)]
    msgs += [M.MAVLink_named_value_float_message(1, b"LEAK_D4", 1e-5),
             M.MAVLink_named_value_float_message(2, b"LEAK_DEL", 12.5),
             M.MAVLink_statustext_message(4, b"leak alarm", 0, 0),
             M.MAVLink_heartbeat_message(0, 0, 0, 0, 3, 3)]
    frames = []
    for i, m in enumerate(msgs):
        frames.append((T0_US + 10_000 * i, m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return frames, dict(zip(wire.SAMPLE_CHANNELS, chans, strict=True))


def test_read_matches_mavlogdump_and_keeps_stamps(tmp_path):
    frames, _ = firmware_frames()
    path = write_tlog(tmp_path / "a.tlog", frames)
    items = read_tlog(path)
    assert len(items) == len(frames)
    assert [it.t for it in items] == pytest.approx([us * 1e-6 for us, _ in frames], abs=1e-6)
    assert all(isinstance(it, TlogMessage) for it in items)
    assert items[0].type == "HEARTBEAT" and items[0].msg.get_srcSystem() == 3
    counts = message_counts(path)
    assert counts == {"HEARTBEAT": 2, "DEBUG_FLOAT_ARRAY": 5, "NAMED_VALUE_FLOAT": 2,
                      "STATUSTEXT": 1}
    assert counts == mavlogdump_counts(path)


def test_types_filter(tmp_path):
    frames, _ = firmware_frames()
    path = write_tlog(tmp_path / "a.tlog", frames)
    kinds = {it.type for it in iter_tlog(path, types={"STATUSTEXT", "HEARTBEAT"})}
    assert kinds == {"STATUSTEXT", "HEARTBEAT"}


def test_corrupt_stretch_is_skipped(tmp_path):
    frames, _ = firmware_frames()
    # flip a payload byte of the third frame: its CRC fails, the others survive
    usec, bad = frames[2]
    bad = bytearray(bad)
    bad[12] ^= 0xFF
    frames[2] = (usec, bytes(bad))
    path = write_tlog(tmp_path / "c.tlog", frames)
    counts = message_counts(path)
    assert sum(counts.values()) == len(frames) - 1
    assert counts["DEBUG_FLOAT_ARRAY"] == 4
    assert any(it.type == "BAD_DATA" for it in iter_tlog(path, include_bad=True))


def test_samples_rebuilt_from_log_equal_the_sent_float32_values(tmp_path):
    frames, chans = firmware_frames(sysid=8)
    path = write_tlog(tmp_path / "s.tlog", frames)
    per = samples_from_messages(read_tlog(path))
    assert list(per) == [8]
    got = per[8]
    np.testing.assert_allclose(got["t"], np.arange(got["t"].size) * 1e-3, atol=1e-12)
    for name, values in chans.items():
        np.testing.assert_array_equal(got[name], values.astype(np.float32).astype(np.float64))
    tt, vv = got["named"]["LEAK_DEL"]
    assert list(vv) == [12.5] and tt[0] == pytest.approx(0.07, abs=1e-6)
    assert samples_from_messages(read_tlog(path), sysid=9) == {}


def test_missing_empty_and_foreign_files(tmp_path):
    with pytest.raises(TlogError, match="does not exist"):
        read_tlog(tmp_path / "nope.tlog")
    with pytest.raises(TlogError, match="not a regular file"):
        read_tlog(tmp_path)
    (tmp_path / "empty.tlog").write_bytes(b"")
    assert read_tlog(tmp_path / "empty.tlog") == []
    (tmp_path / "text.tlog").write_text("this is not a telemetry log\n" * 20)
    with pytest.raises(TlogError, match="holds no valid MAVLink frame") as err:
        read_tlog(tmp_path / "text.tlog")
    assert isinstance(err.value, GcsError)


class FakeClock:
    """A wall clock that only moves when slept on, so pacing is exact."""

    def __init__(self) -> None:
        self.now = 0.0
        self.slept = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.now += dt


def _items(stamps):
    mav = wire.new_mav(1, 1)
    rx = wire.new_mav(255, 190)
    out = []
    for t in stamps:
        msg = rx.parse_buffer(M.MAVLink_heartbeat_message(0, 0, 0, 0, 3, 3).pack(mav))[0]
        out.append(TlogMessage(t, msg))
    return out


def test_replay_paces_at_speed():
    items = _items([10.0, 10.5, 11.0, 13.0])
    clock = FakeClock()
    delivered = []
    n = replay(items, lambda it: delivered.append((clock(), it.t)), speed=2.0,
               clock=clock, sleep=clock.sleep)
    assert n == 4
    # each message leaves at (t - t0) / speed on the wall clock
    assert [w for w, _ in delivered] == pytest.approx([0.0, 0.25, 0.5, 1.5])
    fast = FakeClock()
    replay(items, lambda it: None, speed=float("inf"), clock=fast, sleep=fast.sleep)
    assert fast.slept == []


def test_replay_ticks_see_only_earlier_messages_and_steps_can_stop():
    items = _items([0.0, 0.1, 0.2, 0.35, 0.9])
    seen = []
    ticks = []
    clock = FakeClock()
    replay(items, lambda it: seen.append(it.t), speed=float("inf"),
           on_tick=lambda t: ticks.append((t, len(seen))), tick=0.25, clock=clock,
           sleep=clock.sleep)
    # ticks at 0.25, 0.5, 0.75 and a last one at the end (0.9)
    assert ticks == [(0.25, 3), (0.5, 4), (0.75, 4), (0.9, 5)]
    # steps at 0.3 (3 delivered, go on) and 0.6 (4 delivered, stop there)
    steps = []
    n = replay(items, lambda it: None, step=0.3,
               wait_step=lambda t: steps.append(t) or len(steps) < 2)
    assert steps == pytest.approx([0.3, 0.6]) and n == 4


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"speed": 0.0}, "speed must be > 0"),
     ({"speed": -1.0}, "speed must be > 0"),
     ({"step": 0.0, "wait_step": bool}, "step must be a finite number"),
     ({"step": 1.0}, "needs wait_step"),
     ({"tick": float("nan")}, "tick must be")],
)
def test_replay_rejects_bad_pacing(kwargs, match):
    with pytest.raises(TlogError, match=match):
        replay([], lambda it: None, **kwargs)

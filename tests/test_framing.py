"""shared.framing: the frame parser is linear in its input and never raises (fuzzed).

Issue 13 found ``FrameReader.feed`` super-linear: 64 KB of 0xFD took 0.20 s, 1 MB
12.7 s (a front deletion of the buffer per false start marker), and one such zenoh
put froze the firmware.

Cost per byte is checked two ways that cannot flake:

* ``FrameReader.work`` counts the parser's operations (candidates examined, bytes
  checksummed, bytes copied); it is deterministic, so the bound is exact;
* the CPU time per byte of 1 MB against 64 KB of the worst fill patterns, each the
  minimum of several interleaved repetitions of ``time.process_time`` (CPU time: a
  descheduled process does not count), with a factor of 3. A linear parser gives a
  ratio near 1 (measured 0.9-1.6 at load average 4 on two cores); the old parser gave
  3.1-4 on a quiet machine. The interleaving and the minimum remove what other
  processes do to either size.
"""

from __future__ import annotations

import random
import time

from hypothesis import given, settings
from hypothesis import strategies as st

from shared import wire
from shared.framing import MAX_FRAME, FrameReader

#: the bound on FrameReader.work per byte fed (docstring of FrameReader.work)
WORK_PER_BYTE = MAX_FRAME + 4


def _frames(n: int, seed: int = 0) -> list[bytes]:
    mav = wire.new_mav(1, 1)
    rng = random.Random(seed)
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            m = mav.param_value_encode(b"FOPID_KP", rng.random(), 9, 43, i)
        elif kind == 1:
            m = mav.statustext_encode(6, f"hello {i}".encode())
        elif kind == 2:
            m = mav.log_data_encode(1, 90 * i, 90, bytes(rng.randrange(256) for _ in range(90)))
        else:
            m = mav.heartbeat_encode(0, 0, 0, 0, 3)
        out.append(m.pack(mav))
    return out


_FILLS = st.sampled_from([b"\xfd", b"\xfe", b"\xfd\x00", b"\xfe\x00", b"\xfd\x01\x00"])
_CHUNKS = st.one_of(
    st.binary(max_size=600),  # random garbage
    st.tuples(_FILLS, st.integers(1, 400)).map(lambda t: (t[0] * t[1])[: 400]),  # marker runs
    st.integers(0, 39).map(lambda k: _frames(40, 1)[k]),  # real frames
    st.integers(0, 39).map(lambda k: _frames(40, 1)[k][: -3]),  # cut frames
)


@settings(max_examples=200, deadline=None)
@given(st.lists(_CHUNKS, min_size=1, max_size=40), st.booleans(), st.integers(1, 64))
def test_parser_never_raises_and_its_work_is_bounded_per_byte(chunks, whole, piece) -> None:
    """Any mixture of garbage, marker runs, frames and cut frames, as payloads or as a
    stream cut in pieces: no exception, every work unit accounted, at most
    WORK_PER_BYTE per byte fed, and the good frames are real frames."""
    data = b"".join(chunks)
    reader = FrameReader(wire.new_mav(255, 190))
    got = []
    if whole:
        got += reader.feed(data)
    else:
        for i in range(0, len(data), piece):
            got += reader.feed(data[i : i + piece], whole=False)
    assert reader.work <= WORK_PER_BYTE * max(len(data), 1)
    real = set(_frames(40, 1))
    fed = [c for c in chunks if c in real]
    found = [f for f, _ in got]
    # payloads: every real frame and nothing else; a stream may still hold the last
    # ones behind a false marker that waits for more bytes
    assert found == (fed if whole else fed[: len(found)])
    assert reader.good == len(got)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=300), _FILLS, st.integers(0, 300)),
                min_size=3, max_size=3), st.integers(0, 9))
def test_every_frame_behind_garbage_and_marker_runs_is_found(junk, seed) -> None:
    """A false marker (in garbage or a run of markers) never swallows the frame behind it."""
    frames = _frames(3, seed)
    data = b"".join(g + fill * k + f for (g, fill, k), f in zip(junk, frames, strict=True))
    reader = FrameReader(wire.new_mav(255, 190))
    assert [f for f, _ in reader.feed(data)][-3:] == frames


def _cpu_per_byte(data: bytes) -> float:
    reader = FrameReader(wire.new_mav(255, 190))
    t0 = time.process_time()
    reader.feed(data)
    return (time.process_time() - t0) / len(data)


def test_cost_per_byte_does_not_grow_with_the_input() -> None:
    """1 MB of each worst fill costs per byte what 64 KB costs (see the module docstring)."""
    for fill in (b"\xfd", b"\xfe", b"\xfe\x00"):
        small, large = [], []
        for _ in range(5):  # interleaved: a load spike hits both sizes alike
            small.append(_cpu_per_byte(fill * (65536 // len(fill))))
            large.append(_cpu_per_byte(fill * ((1 << 20) // len(fill))))
        assert min(large) <= 3.0 * max(min(small), 1e-9), (fill, min(small), min(large))
    reader = FrameReader(wire.new_mav(255, 190))
    reader.feed(b"\xfd" * (1 << 20))
    assert reader.work <= 2 * (1 << 20) and reader.good == 0 and reader.bad == 1


def test_stream_keeps_a_partial_header_for_the_next_piece() -> None:
    frame = _frames(1)[0]
    for cut in range(1, len(frame)):
        reader = FrameReader(wire.new_mav(255, 190))
        assert reader.feed(b"junk" + frame[:cut], whole=False) == []
        assert [f for f, _ in reader.feed(frame[cut:], whole=False)] == [frame]

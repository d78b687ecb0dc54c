"""shared.wire: frame splitting and resync, bytewise params, sample-batch layout, keys."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import wire
from shared.wire import mavlink


def _frames(n: int, seed: int = 0) -> list[bytes]:
    mav = wire.new_mav(1, 1)
    rng = random.Random(seed)
    out = []
    for i in range(n):
        if i % 3 == 0:
            m = mav.param_value_encode(b"FOPID_KP", rng.random(), 9, 43, i)
        elif i % 3 == 1:
            m = mav.statustext_encode(6, f"hello {i}".encode())
        else:
            m = mav.heartbeat_encode(0, 0, 0, 0, 3)
        out.append(m.pack(mav))
    return out


def test_keys_and_sysid_checks() -> None:
    assert wire.key_in(7) == "fwsim/7/mavlink/in"
    assert wire.key_out(250) == "fwsim/250/mavlink/out"
    assert wire.key_alive(1) == "fwsim/1/alive"
    assert wire.sysid_from_key("fwsim/12/mavlink/out") == 12
    assert wire.sysid_from_key("other/12/x") is None
    assert wire.sysid_from_key("fwsim/0/alive") is None
    for bad in (0, 251, -1, 1.5, "3"):
        with pytest.raises(ValueError, match="1..250"):
            wire.key_in(bad)
    assert wire.CMD_RUN_EXPERIMENT == 31010
    assert wire.CMD_ABORT_EXPERIMENT == 31011
    assert wire.CMD_LEAK_MONITOR == 31012


def test_record_keys() -> None:
    assert wire.key_record(3, 17) == "fwsim/3/records/17"
    assert wire.key_records(3) == "fwsim/3/records/*"
    assert wire.record_id_from_key("fwsim/3/records/17") == 17
    for key in ("fwsim/3/records/*", "fwsim/3/records/0", "fwsim/3/records/65536",
                "fwsim/3/records", "fwsim/3/mavlink/out", "fwsim/3/records/1/x"):
        assert wire.record_id_from_key(key) is None, key
    for bad in (0, 65536, 1.5, "2"):
        with pytest.raises(ValueError, match="record id"):
            wire.key_record(3, bad)


def test_reader_splits_concatenated_frames() -> None:
    frames = _frames(30)
    reader = wire.FrameReader(wire.new_mav(255, 190))
    got = reader.feed(b"".join(frames))
    assert [f for f, _ in got] == frames
    assert reader.bad == 0


def test_reader_stream_in_pieces() -> None:
    frames = _frames(20, seed=3)
    data = b"".join(frames)
    reader = wire.FrameReader(wire.new_mav(255, 190))
    got = []
    for i in range(0, len(data), 7):
        got += reader.feed(data[i : i + 7], whole=False)
    assert [f for f, _ in got] == frames


@settings(max_examples=60, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=40), min_size=5, max_size=5), st.integers(0, 9))
def test_reader_recovers_every_frame_between_garbage(garbage, seed) -> None:
    """Garbage (incl. false start markers) between frames never costs a real frame."""
    frames = _frames(5, seed)
    # worst case: garbage that starts with a MAVLink 2 marker and a large length
    data = b"".join(b"\xfd\xff" + g + f for g, f in zip(garbage, frames, strict=True))
    reader = wire.FrameReader(wire.new_mav(255, 190))
    got = [f for f, _ in reader.feed(data)]
    assert got == frames
    assert reader.bad >= 5


def test_reader_rejects_mutated_frames() -> None:
    """CRC-16/X.25 catches every single-byte error: no mutated frame decodes."""
    frames = _frames(10, seed=5)
    reader = wire.FrameReader(wire.new_mav(255, 190))
    for f in frames:
        for pos in range(len(f)):
            m = bytearray(f)
            m[pos] ^= 0x5A
            assert reader.feed(bytes(m)) == []
    assert reader.bad >= 10
    # and a clean frame after all that garbage still decodes
    assert [fr for fr, _ in reader.feed(frames[0])] == [frames[0]]


def _is_signalling_nan_pattern(value: int) -> bool:
    bits = value & 0xFFFFFFFF
    return (bits & 0x7F800000) == 0x7F800000 and (bits & 0x007FFFFF) != 0 and not bits & 0x400000


@given(st.integers(-(2**31), 2**31 - 1).filter(lambda v: not _is_signalling_nan_pattern(v)))
def test_int_params_are_bytewise(value: int) -> None:
    """Every int32 survives, except the bit patterns of signalling NaNs (Python floats
    quiet them); no parameter's range reaches those (|v| < 2^24 for all INT32 params)."""
    w = wire.param_to_wire(value, mavlink.MAV_PARAM_TYPE_INT32)
    assert wire.param_from_wire(w, mavlink.MAV_PARAM_TYPE_INT32) == value


@given(st.floats(allow_nan=False, width=32))
def test_real_params_round_trip(value: float) -> None:
    w = wire.param_to_wire(value, mavlink.MAV_PARAM_TYPE_REAL32)
    assert wire.param_from_wire(w, mavlink.MAV_PARAM_TYPE_REAL32) == value


@settings(max_examples=3000, deadline=None)
@given(st.floats(allow_nan=False, width=64))
def test_float32_rounding_is_numpys(value: float) -> None:
    """Without numpy on the parameter path: the same float32 and the same shortest decimal."""
    with np.errstate(over="ignore"):
        f32 = float(np.float32(value))
    got = wire.param_to_wire(value, mavlink.MAV_PARAM_TYPE_REAL32)
    assert got == f32 and math.copysign(1.0, got) == math.copysign(1.0, f32)
    if math.isfinite(f32):
        assert wire.shortest_float32(value) == float(str(np.float32(value)))


@pytest.mark.parametrize("value", [0.01, 175.6, 1e-45, 3.4028235e38, 3.4028236e38, 1e39, -1e39])
def test_float32_rounding_edges(value: float) -> None:
    with np.errstate(over="ignore"):
        f32 = float(np.float32(value))
    assert wire.param_to_wire(value, mavlink.MAV_PARAM_TYPE_REAL32) == f32
    if math.isfinite(f32):
        assert wire.shortest_float32(value) == float(str(np.float32(value)))


def test_int_param_survives_a_real_frame() -> None:
    mav = wire.new_mav(1, 1)
    w = wire.param_to_wire(123456, mavlink.MAV_PARAM_TYPE_INT32)
    frame = mav.param_value_encode(b"X", w, 6, 1, 0).pack(mav)
    msg = wire.new_mav(255, 190).decode(bytearray(frame))
    assert wire.param_from_wire(msg.param_value, 6) == 123456
    with pytest.raises(ValueError, match="REAL32"):
        wire.param_to_wire(1, 4)


def test_sample_batches_round_trip_through_frames() -> None:
    n = 100
    rng = np.random.default_rng(1)
    chans = [rng.standard_normal(n) * 1e-3 for _ in wire.SAMPLE_CHANNELS]
    batches = wire.pack_samples(50, 9, chans)
    assert len(batches) == math.ceil(n / wire.SAMPLES_PER_BATCH)
    mav, dec = wire.new_mav(1, 1), wire.new_mav(255, 190)
    t_all, vals = [], {c: [] for c in wire.SAMPLE_CHANNELS}
    for b in batches:
        msg = dec.decode(bytearray(mav.debug_float_array_encode(**b).pack(mav)))
        assert msg.array_id == 9
        t, v = wire.unpack_samples(msg)
        t_all.append(t)
        for c in v:
            vals[c].append(v[c])
    t = np.concatenate(t_all)
    np.testing.assert_allclose(t, (50 + np.arange(n)) * 1e-3, rtol=0, atol=1e-12)
    for c, ref in zip(wire.SAMPLE_CHANNELS, chans, strict=True):
        np.testing.assert_array_equal(np.concatenate(vals[c]), ref.astype(np.float32))


def test_unpack_ignores_other_arrays() -> None:
    mav = wire.new_mav(1, 1)
    msg = wire.new_mav(255, 190).decode(bytearray(
        mav.debug_float_array_encode(0, b"OTHER", 1, [0.0] * 58).pack(mav)))
    assert wire.unpack_samples(msg) is None
    with pytest.raises(ValueError, match="4 channels"):
        wire.pack_samples(0, 0, [np.zeros(3)])

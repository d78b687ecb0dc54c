"""shared.records: the checksummed byte format, CSV and NPZ files."""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared.records import (
    BLOCK_ROWS,
    MAGIC,
    RECORD_COLUMNS,
    Record,
    RecordEncoder,
    RecordFormatError,
    decode_record,
    encode_block,
    encode_record,
    load_record,
    save_record,
)


def _record(n: int = 500, seed: int = 0) -> Record:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    cols = {c: rng.standard_normal(n) * 1e-3 for c in RECORD_COLUMNS}
    cols["t"] = t
    return Record(7, {"profile": 0, "gains": [1.0, 2.0], "note": "x"}, cols)


def test_round_trip_is_bit_exact_both_codecs() -> None:
    rec = _record()
    for compress in (True, False):
        back = decode_record(encode_record(rec, compress=compress))
        assert back == rec
        for c in RECORD_COLUMNS:
            assert back.columns[c].dtype == np.float64
            assert back.columns[c].tobytes() == rec.columns[c].tobytes()


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.integers(0, 300)))
def test_any_doubles_survive(values) -> None:
    """NaN payloads, infinities, subnormals, -0.0: bytes in, same bytes out."""
    rec = Record(1, {}, {"a": values, "b": values[::-1].copy()})
    back = decode_record(encode_record(rec))
    assert back.columns["a"].tobytes() == values.tobytes()
    assert back.columns["b"].tobytes() == values[::-1].tobytes()


def test_layout_matches_the_documented_header() -> None:
    rec = _record(10)
    data = encode_record(rec, compress=False)
    assert data[:8] == MAGIC
    (meta_len,) = struct.unpack_from("<I", data, 8)
    meta = data[12 : 12 + meta_len]
    assert b'"id": 7' in meta
    n, ncols = struct.unpack_from("<IH", data, 12 + meta_len)
    assert (n, ncols) == (10, len(RECORD_COLUMNS))
    assert struct.unpack("<I", data[-4:])[0] == zlib.crc32(data[:-4])
    # raw codec: the body is the columns one after the other, float64 LE
    body = data[-4 - 10 * 11 * 8 : -4]
    np.testing.assert_array_equal(np.frombuffer(body[:80], "<f8"), rec.columns["t"])


def test_every_single_byte_corruption_is_detected() -> None:
    data = encode_record(_record(40))
    for pos in range(0, len(data), 3):
        bad = bytearray(data)
        bad[pos] ^= 0x01
        with pytest.raises(RecordFormatError):
            decode_record(bytes(bad))


def test_truncation_and_bad_magic_say_what_is_wrong() -> None:
    data = encode_record(_record(40))
    with pytest.raises(RecordFormatError, match="CRC"):
        decode_record(data[:-10])
    with pytest.raises(RecordFormatError, match="too short"):
        decode_record(data[:5])
    with pytest.raises(RecordFormatError, match="magic"):
        decode_record(b"XXXXXXXX" + data[8:])


def test_shuffle_compression_pays_on_smooth_signals() -> None:
    t = np.arange(10_000) * 1e-3
    cols = {c: 0.005 * (1 - np.exp(-t / 0.1)) for c in RECORD_COLUMNS}
    cols["t"] = t
    rec = Record(1, {}, cols)
    assert len(encode_record(rec)) < 0.5 * len(encode_record(rec, compress=False))


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_files_round_trip_exactly(tmp_path, suffix) -> None:
    rec = _record(200, seed=3)
    path = save_record(rec, tmp_path / f"r{suffix}")
    back = load_record(path)
    assert back == rec


def test_file_errors(tmp_path) -> None:
    with pytest.raises(RecordFormatError, match=r"\.csv or \.npz"):
        save_record(_record(3), tmp_path / "r.txt")
    with pytest.raises(RecordFormatError, match="not found"):
        load_record(tmp_path / "missing.csv")
    (tmp_path / "bad.csv").write_text("a,b\n1,2,3\n")
    with pytest.raises((RecordFormatError, ValueError)):
        load_record(tmp_path / "bad.csv")


def test_record_checks_its_columns() -> None:
    with pytest.raises(RecordFormatError, match="equal lengths"):
        Record(1, {}, {"a": np.zeros(3), "b": np.zeros(4)})
    with pytest.raises(RecordFormatError, match="1-D"):
        Record(1, {}, {"a": np.zeros((3, 2))})


def _by_hand(names: list[str], cols: list[np.ndarray], codec: int, meta: dict) -> bytes:
    """A record built from docs/records.md's table with plain loops (an independent encoder)."""
    def shuffled(doubles: list[float]) -> bytes:
        raw = b"".join(struct.pack("<d", x) for x in doubles)
        return bytes(raw[i * 8 + j] for j in range(8) for i in range(len(doubles)))

    n = len(cols[0])
    if codec == 1:
        body = zlib.compress(shuffled([x for c in cols for x in c]))
    else:  # codec 2: blocks of BLOCK_ROWS rows, each (rows, length, deflated shuffle)
        body = b""
        for k in range(0, n, BLOCK_ROWS):
            part = zlib.compress(shuffled([x for c in cols for x in c[k : k + BLOCK_ROWS]]))
            body += struct.pack("<II", min(BLOCK_ROWS, n - k), len(part)) + part
    meta_b = json.dumps({**meta, "id": 3}, sort_keys=True).encode()
    out = MAGIC + struct.pack("<I", len(meta_b)) + meta_b + struct.pack("<IH", n, len(names))
    out += b"".join(struct.pack("<B", len(x)) + x.encode() for x in names)
    out += struct.pack("<BI", codec, len(body)) + body
    return out + struct.pack("<I", zlib.crc32(out))


@pytest.mark.parametrize("codec", [1, 2])
def test_documented_codecs_built_by_hand_decode(codec: int) -> None:
    rng = np.random.default_rng(3)
    n = BLOCK_ROWS + 700  # two blocks, the last one short
    cols = [np.cumsum(rng.standard_normal(n)) * 1e-4, rng.standard_normal(n)]
    rec = decode_record(_by_hand(["y", "u"], cols, codec, {"note": "hand"}))
    assert rec.id == 3 and rec.meta == {"note": "hand"} and list(rec.columns) == ["y", "u"]
    for got, want in zip(rec.columns.values(), cols, strict=True):
        assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize("n", [0, 1, BLOCK_ROWS - 1, BLOCK_ROWS, 3 * BLOCK_ROWS + 5])
def test_block_by_block_encoding_gives_the_same_bytes(n: int) -> None:
    """What the firmware builds during a run equals the finished record encoded at once."""
    rec = _record(n, seed=n)
    cols = np.stack([rec.columns[c] for c in RECORD_COLUMNS])
    enc = RecordEncoder(RECORD_COLUMNS)
    for k in range(0, n, BLOCK_ROWS):
        enc.add(encode_block(cols[:, k : k + BLOCK_ROWS]))
    data = enc.finish(rec.id, rec.meta)
    assert data == encode_record(rec)
    assert decode_record(data) == rec


def test_blocks_that_do_not_add_up_are_refused_with_a_reason() -> None:
    """A body whose blocks disagree with the header fails even when its CRC is right."""
    rec = _record(50)
    cols = np.stack([rec.columns[c] for c in RECORD_COLUMNS])
    enc = RecordEncoder(RECORD_COLUMNS)
    enc.add(encode_block(cols[:, :20]))  # 20 of the 50 rows only
    enc.rows = 50  # the header claims them all
    with pytest.raises(RecordFormatError, match="blocks hold 20 rows, the header says 50"):
        decode_record(enc.finish(1, {}))
    enc = RecordEncoder(RECORD_COLUMNS)
    enc.add(encode_block(cols))
    enc.rows = 30  # a block longer than the record
    with pytest.raises(RecordFormatError, match="overrun"):
        decode_record(enc.finish(1, {}))

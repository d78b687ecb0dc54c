"""bench/link.py runs end to end with small sizes and prints its figures in both forms."""

from __future__ import annotations

import json

import pytest
from benches import load_bench

pytestmark = [pytest.mark.fil, pytest.mark.slow]


def _bench():
    return load_bench("link")


def test_bench_link_small(capsys) -> None:
    bench = _bench()
    args = ["--rtt-samples", "20", "--fleet", "2", "--fleet-seconds", "1",
            "--jitter-seconds", "1", "--warmup", "0.5", "--json"]
    assert bench.main(args) == 0
    figs = json.loads(capsys.readouterr().out)
    for name in ("param_rtt_ms_p50", "param_rtt_ms_p99", "param_rtt_ms_p50_udp",
                 "param_rtt_ms_p99_udp", "record_download_s", "fleet_samples_per_s",
                 "realtime_jitter_p99_us", "realtime_jitter_max_us", "missed_ticks"):
        assert name in figs, name
    assert figs["fleet_samples_lost"]["value"] == 0  # reliable zenoh: nothing dropped
    assert 0 < figs["record_download_s"]["value"] < 5
    assert figs["param_rtt_ms_p50"]["value"] <= figs["param_rtt_ms_p99"]["value"]
    bench.report({k: (v["value"], v["unit"]) for k, v in figs.items()})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(figs)
    assert all(ln.startswith("bench: ") and " = " in ln for ln in lines)
    assert any(ln.startswith("bench: fleet_samples_lost = 0 samples") for ln in lines)

"""bench/link.py runs end to end with small sizes and prints its figures in both forms."""

from __future__ import annotations

import json

import pytest
from benches import load_bench

pytestmark = [pytest.mark.fil, pytest.mark.slow]


def _bench(name: str = "link"):
    return load_bench(name)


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


def test_bench_faults_small(capsys) -> None:
    """bench/faults.py end to end, one round at 30 % loss and one router restart."""
    bench = _bench("faults")
    assert bench.main(["--reps", "1", "--loss", "30", "--restarts", "1", "--json"]) == 0
    figs = json.loads(capsys.readouterr().out)
    for c in ("params_list", "params_set", "run", "download"):
        assert figs[f"faults_{c}_wrong_pct_loss30"]["value"] == 0
        assert figs[f"faults_{c}_s_p50_loss30"]["unit"] == "s"
    assert 0 < figs["router_reconnect_s"]["value"] < 60
    assert figs["parse_per_byte_ratio_fd"]["unit"] == "x"

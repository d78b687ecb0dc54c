"""Benchmark: one sample of the on-board wavelet monitor (compiled), beside PyWavelets.

Prints

    bench: monitor_sample_ns = N ns          streaming db8 bank, level 4, window 1000
    bench: monitor_pywt_sample_ns = N ns     pywt.wavedec(window, 'db8', level=5) per window,
                                             divided by the window length, same data
    bench: monitor_pywt_ratio = R x          pywt time over on-board time

Usage: ``python bench/monitor.py [--seconds S] [--json]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pywt

from firmware_sim.leak_monitor import monitor_init, monitor_run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figures import best_seconds, report, with_units  # noqa: E402  (bench/ is not a package)


def measure(seconds: float = 600.0, repeats: int = 5) -> dict[str, float]:
    """Time the monitor over ``seconds`` of 1 kHz data; best of ``repeats``."""
    n = int(seconds * 1000)
    rng = np.random.default_rng(0)
    # encoder-scale noise on a slow wander: the kind of e_r the firmware sees
    x = 3.2e-5 * np.round(rng.standard_normal(n)) + 1e-4 * np.sin(np.arange(n) / 700.0)
    monitor_run(monitor_init(4, 1000, 0), x[:2000])  # compile (or load the cache) first
    best = best_seconds(lambda state: monitor_run(state, x), repeats,
                        lambda: (monitor_init(4, 1000, 0),))
    on_board_ns = best / n * 1e9

    windows = x[: (n // 1000) * 1000].reshape(-1, 1000)
    n_pywt = min(windows.shape[0], 200)

    def pywt_windows() -> None:
        for w in windows[:n_pywt]:
            d4 = pywt.wavedec(w, "db8", level=5)[2]
            np.sqrt(np.mean(d4**2))

    best_py = best_seconds(pywt_windows, repeats)
    pywt_ns = best_py / (n_pywt * 1000) * 1e9
    return {
        "monitor_sample_ns": on_board_ns,
        "monitor_pywt_sample_ns": pywt_ns,
        "monitor_pywt_ratio": pywt_ns / on_board_ns,
    }


UNITS = {"monitor_sample_ns": "ns", "monitor_pywt_sample_ns": "ns", "monitor_pywt_ratio": "x"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="simulated seconds of data")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if not args.seconds >= 2.0:
        parser.error(f"--seconds must be >= 2 (two windows), got {args.seconds}")
    figures = measure(args.seconds)
    report(with_units(figures, UNITS), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Link benchmarks: parameter round trip, record download, fleet telemetry, realtime jitter.

Prints ``bench: NAME = VALUE UNIT`` lines (``--json``: one JSON object instead):

* ``param_rtt_ms_p50`` / ``_p99``: PARAM_SET -> PARAM_VALUE over zenoh (loopback TCP;
  the firmware stores the value, fsync included, before it answers), and
  ``param_read_rtt_ms_p50`` (PARAM_REQUEST_READ, no storage) to tell the two costs apart;
  ``param_rtt_ms_p50_udp`` / ``param_rtt_ms_p99_udp`` the same over plain MAVLink UDP;
* ``fwsim_lockstep_rt_factor``: simulated seconds per wall second of a 60 s lockstep
  experiment through a real fwsim, command to final ACK (scheduler, link servicing and
  record storage included), best of 3; ``loop_rt_factor`` the same experiment (the
  firmware's own setup from its default parameters) run in this process by
  ``Experiment.advance`` alone, as bench/loop.py does, best of 3, interleaved with the
  fwsim runs; ``lockstep_loop_ratio`` = fwsim / in-process (target >= 0.9);
* ``record_download_s``: a 10 s record (all 11 columns) fetched and CRC-checked the way
  ``Vehicle.fetch_record`` does by default (over zenoh: one get on ``fwsim/N/records/ID``),
  median of 5; ``record_download_log_s`` the same record over the MAVLink log protocol
  (90-byte LOG_DATA frames, what MAVLink tools use), and ``record_download_speedup``
  their ratio (log / get), measured side by side;
* ``fleet_samples_per_s``: full-rate DEBUG_FLOAT_ARRAY samples per second received by one
  gcs from N firmware (default 10) running realtime experiments at once, with
  ``fleet_samples_lost`` (expected minus received);
* ``realtime_jitter_p99_us`` / ``_max_us`` / ``missed_ticks``: tick lateness of a
  ``--clock realtime`` fwsim over a ``--jitter-seconds`` experiment (default 30).

Run: ``.venv/bin/python bench/link.py [--json] [--fleet 10] [--jitter-seconds 30]``.
"""

from __future__ import annotations

import argparse
import re
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ground_station.embedded import spawn_fwsim
from ground_station.link import connect
from shared import wire
from shared.wire import mavlink

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figures import report  # noqa: E402  (bench/ is not a package)


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


WARMUP_S = 2.0  # the firmware loads its compiled engine in the background at start


def _rtts(v, n: int, op: str = "set") -> np.ndarray:
    """Round trips in ms: ``set`` = PARAM_SET of a new value (the firmware stores it,
    fsync included, before it answers), ``get`` = PARAM_REQUEST_READ (no storage)."""
    v.param_set("FOPID_KP", 100.0)  # learn the type, warm the path
    time.sleep(WARMUP_S)  # let the firmware's background engine warm-up finish
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        if op == "set":
            v.param_set("FOPID_KP", 100.0 + (i % 50))
        else:
            v.param_get("FOPID_KP")
        out.append((time.perf_counter() - t0) * 1e3)
    return np.asarray(out)


def bench_lockstep(v, seconds: float, repeats: int) -> dict:
    """The same lockstep experiment through fwsim and in this process, interleaved."""
    from firmware_sim.engine import Experiment, make_setup
    from firmware_sim.node import run_args, setup_kwargs

    p = (4, 0.005, seconds, 0.0, 0, 0, float("nan"))  # RUN_EXPERIMENT's seven params
    setup = make_setup(**setup_kwargs(v.param_list(), run_args(p)))
    Experiment(setup).advance(setup.n_ticks)  # compile / load the cache
    fw, local = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        v.run_experiment(4, 0.005, seconds)
        fw.append(time.perf_counter() - t0)
        exp = Experiment(setup)
        t0 = time.perf_counter()
        exp.advance(setup.n_ticks)
        local.append(time.perf_counter() - t0)
    fw_rt, loop_rt = seconds / min(fw), seconds / min(local)
    return {"fwsim_lockstep_rt_factor": (fw_rt, "x"), "loop_rt_factor": (loop_rt, "x"),
            "lockstep_loop_ratio": (fw_rt / loop_rt, "")}


def bench_params_and_download(n: int) -> dict:
    res = {}
    with tempfile.TemporaryDirectory() as d:
        fw = spawn_fwsim(sysid=1, state_dir=d)
        try:
            with connect(connect=[fw.endpoint]) as link:
                v = link.vehicle()
                r = _rtts(v, n)
                res["param_rtt_ms_p50"] = (float(np.percentile(r, 50)), "ms")
                res["param_rtt_ms_p99"] = (float(np.percentile(r, 99)), "ms")
                r = _rtts(v, n, "get")
                res["param_read_rtt_ms_p50"] = (float(np.percentile(r, 50)), "ms")
                res.update(bench_lockstep(v, 60.0, 3))
                rid = v.run_experiment(4, 0.005, 10.0)
                times = {"auto": [], "log": []}
                v.fetch_record(rid)  # warm-up: the record codec's imports
                for _ in range(5):  # interleaved, so load hits both alike
                    for via in times:
                        t0 = time.perf_counter()
                        rec = v.fetch_record(rid, via=via)
                        times[via].append(time.perf_counter() - t0)
                        assert rec.n_samples == 10000
                get_s, log_s = (statistics.median(times[k]) for k in ("auto", "log"))
                res["record_download_s"] = (get_s, "s")
                res["record_download_log_s"] = (log_s, "s")
                res["record_download_speedup"] = (log_s / get_s, "x")
                res["record_bytes"] = (len(v.fetch_record_bytes(rid)), "B")
        finally:
            fw.stop()
    with tempfile.TemporaryDirectory() as d:
        port = _udp_port()
        fw = spawn_fwsim(sysid=1, state_dir=d, zenoh=False,
                         extra_args=["--mavlink", f"udpin:127.0.0.1:{port}"])
        try:
            with connect(mavlink=f"udpout:127.0.0.1:{port}") as link:
                r = _rtts(link.vehicle(), n)
                res["param_rtt_ms_p50_udp"] = (float(np.percentile(r, 50)), "ms")
                res["param_rtt_ms_p99_udp"] = (float(np.percentile(r, 99)), "ms")
        finally:
            fw.stop()
    return res


def bench_fleet(n_fw: int, seconds: float) -> dict:
    dirs = [tempfile.mkdtemp(prefix=f"fleet{i}-") for i in range(n_fw)]
    fws = []
    try:
        for i in range(n_fw):
            fws.append(spawn_fwsim(sysid=i + 1, state_dir=dirs[i], clock="realtime"))
        eps = [f.endpoint for f in fws]
        counts = {i + 1: 0 for i in range(n_fw)}
        lock = threading.Lock()

        def on_batch(m) -> None:
            dec = wire.unpack_samples(m)
            # the experiments' samples only: a realtime fwsim streams its operation's
            # samples too (array_id 0) before and after the run
            if dec is not None and m.array_id != 0:
                with lock:
                    counts[m.get_srcSystem()] += len(dec[0])

        with connect(connect=eps) as link:
            link.wait_vehicles(n_fw, timeout=30)
            vs = [link.vehicle(i + 1) for i in range(n_fw)]
            for v in vs:
                v.set_message_interval(mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY, 1000)
            sub = link.subscribe(on_batch, ["DEBUG_FLOAT_ARRAY"])
            errors = []

            def run(v) -> None:
                try:
                    v.run_experiment(3, 0.003, seconds)
                except Exception as exc:  # reported, not hidden
                    errors.append(f"{v}: {exc}")

            t0 = time.perf_counter()
            threads = [threading.Thread(target=run, args=(v,)) for v in vs]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            wall = time.perf_counter() - t0
            time.sleep(0.5)
            sub.close()
        expected = n_fw * int(round(seconds * 1000))
        got = sum(counts.values())
        res = {
            "fleet_samples_per_s": (got / wall, "samples/s"),
            "fleet_samples_lost": (expected - got, "samples"),
            "fleet_firmware": (n_fw, "processes"),
        }
        if errors:
            res["fleet_errors"] = (len(errors), "runs")
        return res
    finally:
        for f in fws:
            f.stop()


def bench_jitter(seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        fw = spawn_fwsim(sysid=1, state_dir=d, clock="realtime")
        try:
            with connect(connect=[fw.endpoint]) as link:
                link.vehicle().run_experiment(3, 0.003, seconds)
        finally:
            fw.stop()  # the jitter summary is written at exit
            text = fw.log()
    res = {}
    for key, unit in (("realtime_jitter_p99_us", "us"), ("realtime_jitter_max_us", "us"),
                      ("missed_ticks", "ticks")):
        m = re.search(rf"{key}=([0-9.]+)", text)
        if m:
            res[key] = (float(m.group(1)), unit)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object")
    ap.add_argument("--rtt-samples", type=int, default=300)
    ap.add_argument("--fleet", type=int, default=10, help="firmware in the fleet test")
    ap.add_argument("--fleet-seconds", type=float, default=5.0)
    ap.add_argument("--jitter-seconds", type=float, default=30.0)
    ap.add_argument("--warmup", type=float, default=WARMUP_S,
                    help="seconds to let a fresh fwsim load its engine before timing")
    args = ap.parse_args(argv)
    globals()["WARMUP_S"] = args.warmup
    res = bench_params_and_download(args.rtt_samples)
    if args.fleet > 0:
        res.update(bench_fleet(args.fleet, args.fleet_seconds))
    if args.jitter_seconds > 0:
        res.update(bench_jitter(args.jitter_seconds))
    report(res, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

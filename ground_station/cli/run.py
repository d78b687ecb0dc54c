"""``gcs run PROFILE``: one experiment on the firmware, its record downloaded and saved."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ground_station.cli.common import add_link_options, console, emit, open_link, progress
from ground_station.errors import GcsError
from shared.wire import PROFILE_IDS

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "run", help="run one experiment (RUN_EXPERIMENT) and fetch its record",
        description="Run one experiment on the firmware, wait with progress, download the "
        "record over the MAVLink log protocol (CRC-checked) and optionally save it.")
    p.add_argument("profile", help=f"profile name or id: {', '.join(PROFILE_IDS)} (0..6)")
    p.add_argument("--amplitude", type=float, default=0.005, help="m (default 0.005)")
    p.add_argument("--duration", type=float, default=5.0, help="s (default 5)")
    p.add_argument("--esyn", type=float, default=0.0, help="synthetic error, %% of reference")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default 0)")
    p.add_argument("--source-record", type=int, default=0,
                   help="record id whose r - y drives the special profile (5)")
    p.add_argument("--leak-ki", type=float, default=float("nan"),
                   help="leakage K_i override for this run (m^3/s/sqrt(Pa); default: SIM_LEAK_KI)")
    p.add_argument("--out", metavar="FILE", help="save the record (.csv or .npz)")
    add_link_options(p)
    return p


def summary(columns: dict) -> dict:
    """A few plain numbers about a record (final position, error RMS, valve peak)."""
    import numpy as np

    e = np.asarray(columns["e_r"])
    return {
        "y_final_m": float(columns["y"][-1]) if e.size else math.nan,
        "e_r_rms_m": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
        "u_max_abs_v": float(np.max(np.abs(columns["u"]))) if e.size else math.nan,
        "q_leak_mean_lpm": float(np.mean(columns["Q_leak"])) if e.size else math.nan,
    }


def _save(rec, path: str, sysid: int) -> None:
    from shared.records import RecordFormatError, save_record

    try:
        save_record(rec, path)
    except (RecordFormatError, OSError) as exc:
        # the firmware still holds the record: say how to get it back
        raise GcsError(f"cannot save record to {path!r}: {exc}; record {rec.id} stays on "
                       f"firmware {sysid} (gcs plot {rec.id} --sysid {sysid})") from exc


def _abort_on_interrupt(v) -> None:
    try:
        v.abort()
    except GcsError as exc:
        print(f"gcs run: interrupted; could not abort the run on firmware {v.sysid}: {exc}",
              file=sys.stderr)
    else:
        print(f"gcs run: interrupted; the run on firmware {v.sysid} was aborted",
              file=sys.stderr)


def check_out(out: str) -> None:
    """Refuse an ``--out`` that could not be written *before* the experiment runs."""
    if not out.lower().endswith((".csv", ".npz")):
        raise GcsError(f"--out must end in .csv or .npz, got {out!r}")
    path = Path(out)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise GcsError(f"--out {out!r} is a directory: expected a file name ending .csv or .npz")
    if not parent.is_dir():
        raise GcsError(f"--out {out!r}: folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise GcsError(f"--out {out!r}: not writable")


def run(args: argparse.Namespace) -> int:
    from ground_station.link import CommandFailed

    if args.out:
        check_out(args.out)
    with open_link(args) as link:
        v = link.vehicle()
        with progress(args) as bar:
            task = bar.add_task(f"firmware {v.sysid}: {args.profile}", total=1.0)
            try:
                rid = v.run_experiment(
                    args.profile, args.amplitude, args.duration, esyn_pct=args.esyn,
                    seed=args.seed, source_record=args.source_record, leak_ki=args.leak_ki,
                    progress=lambda f: bar.update(task, completed=f))
            except KeyboardInterrupt:
                # Ctrl-C ends the experiment too: it once ran on to its end on the firmware
                _abort_on_interrupt(v)
                raise
            except CommandFailed as exc:
                if args.out and exc.record_id:
                    # an aborted run keeps its partial record: save it for diagnosis
                    _save(v.fetch_record(exc.record_id), args.out, v.sysid)
                    raise GcsError(f"{exc}; saved to {args.out}") from exc
                raise
        rec = v.fetch_record(rid)
    if args.out:
        _save(rec, args.out, v.sysid)
    data = {"sysid": v.sysid, "record_id": rid, "n_samples": rec.n_samples,
            "profile": rec.meta.get("profile_name"), "out": args.out,
            **summary(rec.columns)}

    def render() -> None:
        c = console()
        c.print(f"firmware {v.sysid}: record {rid}, {rec.n_samples} samples"
                + (f", saved to {args.out}" if args.out else ""))
        for k in ("y_final_m", "e_r_rms_m", "u_max_abs_v", "q_leak_mean_lpm"):
            c.print(f"  {k:18s} {data[k]:.6g}")

    emit(args, data, render)
    return 0

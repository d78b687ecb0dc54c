"""``gcs plot SOURCE``: PNG plots of a record or a telemetry log.

SOURCE is a record file (``.csv``/``.npz``), a ``.tlog``, or a record id
(an integer) fetched from a firmware over the link. The figure panels are
described in :mod:`ground_station.telemetry.plots`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ground_station.cli import common

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "plot",
        help="PNG plots of a record (.csv/.npz or a record id) or a .tlog",
        description="Plot a record (tracking, error, valve command, pressures, leakage flow) "
        "or a telemetry log (samples and the leakage monitor per firmware) to PNG.",
    )
    p.add_argument("source", metavar="RECORD|TLOG",
                   help="record file (.csv/.npz), telemetry log (.tlog), or a record id "
                   "to fetch from the firmware (--sysid picks which)")
    p.add_argument("--out", "-o", metavar="FILE.png", default=None,
                   help="PNG to write (default: SOURCE with .png, or record-ID.png)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    common.add_link_options(p)
    return p


def _record_id(source: str) -> int | None:
    try:
        rid = int(source)
    except ValueError:
        return None
    return rid if not Path(source).exists() else None


def run(args: argparse.Namespace) -> int:
    from ground_station.telemetry import plots  # matplotlib: only when plotting

    rid = _record_id(args.source)
    if rid is not None:
        out = Path(args.out or f"record-{rid}.png")
        with common.open_link(args) as link:
            vehicle = link.vehicle(args.sysid) if args.sysid is not None else link.vehicle()
            rec = vehicle.fetch_record(rid)
        png = plots.plot_record(rec, out)
        data = {"source": args.source, "kind": "record", "record_id": rid,
                "samples": rec.n_samples, "png": str(png)}
    else:
        src = Path(args.source)
        out = Path(args.out) if args.out else src.with_suffix(".png")
        kind = "tlog" if src.suffix.lower() in plots.TLOG_SUFFIXES else "record"
        png = plots.plot_file(src, out, sysid=getattr(args, "sysid", None))
        data = {"source": str(src), "kind": kind, "png": str(png)}
    common.emit(args, data, lambda: print(f"wrote {data['png']} ({data['kind']} {data['source']})"))
    return 0

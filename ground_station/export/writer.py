"""Write an export folder: ``ctl_fx.h``, ``ctl_fx.c``, the harness and its check vectors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ground_station.export.bounds import RangeReport, worst_case
from ground_station.export.c_doc import render_comment
from ground_station.export.c_text import render_header, render_source
from ground_station.export.harness import CC_COMMAND, MAIN_C, MAKEFILE, render_readme
from ground_station.export.sources import MODE_NAMES, ControllerSource
from ground_station.export.tables import FxController, build_fx
from ground_station.export.vectors import check_vectors

__all__ = ["write_export", "title_of", "summary"]

#: the documented input range of an export, um (1 m; the stroke is +-0.305 m)
IN_MAX_UM = 1_000_000


def title_of(fx: FxController) -> str:
    """One line naming the controller: ``FOPID + prefilter, fixed point, 1 kHz``."""
    name = MODE_NAMES[fx.mode].upper()
    pf = " + prefilter" if fx.kwargs["prefilter"] is not None else ""
    es = f" + e_syn {fx.kwargs['esyn_pct']:g} %" if fx.kwargs["esyn_pct"] else ""
    return f"{name}{pf}{es}, fixed point, 1 kHz"


def _f32(values) -> list[float]:
    """REAL32 parameters as the shortest decimal of the same float32 (0.01, not 0.0099999998)."""
    return [float(str(np.float32(v))) for v in values]


def summary(fx: FxController, report: RangeReport) -> dict[str, Any]:
    """The controller and its worst cases as plain JSON values.

    Values from the firmware's REAL32 parameters (gains, Oustaloup band, prefilter)
    are given as the shortest decimal that is the same float32, as ``gcs params`` does.
    """
    kw = fx.kwargs
    pf = kw["prefilter"]
    fopid = fx.mode == 0
    wb, wh = _f32([kw["wb"], kw["wh"]])
    return {
        "mode": MODE_NAMES[fx.mode],
        "origin": fx.source.origin,
        "gains": _f32(kw["gains"]) if fopid else None,
        "pid": list(fx.controller.info["pid"]) if fx.mode == 2 else None,
        "oustaloup": {"wb": wb, "wh": wh, "m_prime": kw["m_prime"]} if fopid else None,
        "prefilter": None if pf is None else {"k": _f32([pf[0]])[0], "zeros": _f32(pf[1]),
                                              "poles": _f32(pf[2])},
        "esyn_pct": kw["esyn_pct"],
        "u_max_v": fx.u_max_v,
        "sections": {"prefilter": len(fx.prefilter.sections),
                     "controller": len(fx.controller.sections)},
        "worst_case": {
            "in_max_um": report.in_max_um,
            "min_headroom_bits": min(n.headroom_bits for n in report.nodes if not n.rail),
            "rail_nodes": [n.name for n in report.nodes if n.rail],
            "over_rail_nodes": [n.name for n in report.saturating if not n.rail],
            "nodes": [{"name": n.name, "format": n.fmt, "acc_lsb": n.acc, "out_lsb": n.out,
                       "rail": n.rail, "headroom_bits": None if n.rail else n.headroom_bits}
                      for n in report.nodes],
        },
    }


def write_export(source: ControllerSource, out: str | Path,
                 in_max_um: int = IN_MAX_UM) -> dict[str, Any]:
    """Build ``source``'s controller and write the export folder ``out``.

    Returns
    -------
    dict
        ``out``, ``files`` (paths written), ``controller`` (:func:`summary`),
        ``check_vectors`` (ticks), ``build`` (the harness commands).
    """
    fx = build_fx(source)
    report = worst_case(fx, in_max_um)
    title = title_of(fx)
    vec = check_vectors(source)
    texts = {
        "ctl_fx.h": render_header(fx, in_max_um, title),
        "ctl_fx.c": render_source(fx, render_comment(fx, report, title, source.origin)),
        "main.c": MAIN_C,
        "Makefile": MAKEFILE,
        "README.md": render_readme(title, source.origin, vec.ref_um.size,
                                   vec.n_at_limit(fx.u_max_q40), in_max_um),
        "check_in.txt": vec.input_text(),
        "check_out.txt": vec.output_text(),
    }
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for name, text in texts.items():
        path = folder / name
        path.write_text(text)
        files.append(str(path))
    return {
        "out": str(folder),
        "files": files,
        "title": title,
        "controller": summary(fx, report),
        "check_vectors": {"ticks": int(vec.ref_um.size),
                          "at_valve_limit": vec.n_at_limit(fx.u_max_q40)},
        "build": {"make": f"make -C {folder} check", "cc": CC_COMMAND},
    }

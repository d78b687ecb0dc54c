"""``gcs params list|get|set|save|load|reset``: the firmware's parameters."""

from __future__ import annotations

import argparse
import math

from ground_station.cli.common import add_link_options, console, emit, open_link
from ground_station.errors import GcsError

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "params", help="list, get, set, save or load firmware parameters",
        description="The firmware's parameters over the MAVLink parameter protocol. "
        "Accepted sets are stored by the firmware at once; save/load/reset use "
        "MAV_CMD_PREFLIGHT_STORAGE.")
    add_link_options(p)
    sub = p.add_subparsers(dest="params_action", metavar="ACTION")
    sub.required = True
    for name, text in (("list", "every parameter"), ("save", "write the store"),
                       ("load", "reload from the store"), ("reset", "defaults, saved")):
        add_link_options(sub.add_parser(name, help=text, description=text))
    g = sub.add_parser("get", help="one or more parameters", description="read parameters")
    g.add_argument("names", nargs="+", metavar="NAME")
    add_link_options(g)
    s = sub.add_parser("set", help="set NAME VALUE [NAME VALUE ...]",
                       description="set parameters; a refused value exits 2 with the reason")
    s.add_argument("pairs", nargs="+", metavar="NAME VALUE")
    add_link_options(s)
    return p


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise GcsError(f"expected a number for the value, got {text!r}") from None


def _fmt(v) -> str:
    return str(v) if isinstance(v, int) else f"{v:.7g}"


def _shortest(values: dict) -> dict:
    """REAL32 parameters as the shortest decimal that is the same float32.

    The wire carries float32: 0.01 came back as 0.009999999776482582 in the JSON.
    The shortest decimal that rounds to the same float32 (what ``str(np.float32(v))``
    prints; :func:`shared.wire.shortest_float32`) is the decimal a user typed whenever it fits.
    """
    from shared.wire import shortest_float32

    return {n: v if isinstance(v, int) or not math.isfinite(v) else shortest_float32(v)
            for n, v in values.items()}


def run(args: argparse.Namespace) -> int:
    action = args.params_action
    if action == "set" and len(args.pairs) % 2:
        raise GcsError(f"params set takes NAME VALUE pairs, got {len(args.pairs)} words")
    if action == "set":
        # every value checked before the first is sent: a bad one must not leave half set
        pairs = [(n, _number(val)) for n, val in zip(args.pairs[::2], args.pairs[1::2],
                                                       strict=True)]
    with open_link(args) as link:
        v = link.vehicle()
        if action == "list":
            values = v.param_list()
            data = {"sysid": v.sysid, "params": values}
        elif action == "get":
            values = v.param_get_many(args.names)  # all in flight at once
            data = {"sysid": v.sysid, "params": values}
        elif action == "set":
            values = {n: v.param_set(n, val) for n, val in pairs}
            data = {"sysid": v.sysid, "params": values}
        else:
            {"save": v.params_save, "load": v.params_load, "reset": v.params_reset}[action]()
            values = {}
            data = {"sysid": v.sysid, "action": action, "ok": True}

    def render() -> None:
        if not values:
            console().print(f"firmware {v.sysid}: parameters {action} done")
            return
        from rich.table import Table

        table = Table(title=f"firmware {v.sysid} parameters", show_lines=False)
        table.add_column("name")
        table.add_column("value", justify="right")
        for name, val in values.items():
            table.add_row(name, _fmt(val))
        console().print(table)

    if "params" in data:
        data["params"] = _shortest(data["params"])
    emit(args, data, render)
    return 0

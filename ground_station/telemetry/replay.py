"""``gcs monitor --replay``: a recorded tlog through the same model and screen."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any, TextIO

from rich.console import Console

from ground_station.telemetry.live import MonitorRun, _screen, emit_json
from ground_station.telemetry.model import MonitorModel
from ground_station.telemetry.screen import render

__all__ = ["run_replay"]


def run_replay(
    path: Any,
    *,
    speed: float = 1.0,
    step: float | None = None,
    wait_step: Callable[[float], bool] | None = None,
    duration: float | None = None,
    sysid: int | None = None,
    json_out: TextIO | None = None,
    console: Console | None = None,
    refresh: float = 0.25,
    skip: int = 0,
    model: MonitorModel | None = None,
) -> MonitorRun:
    """Replay a tlog through the monitor: the screen (or JSON lines) as it was live.

    Log time drives everything: the screen is redrawn (or a JSON line written)
    every ``refresh`` seconds of log time, paced at ``speed`` log seconds per
    wall second, or after each ``step`` seconds of log time when stepping
    (``wait_step(log_time)`` returns False to stop; by default it waits for
    Enter on stdin). The last frame drawn shows the whole log.

    Parameters
    ----------
    path : path
        The ``.tlog``.
    skip : int
        Leave out the first ``skip`` messages of the log.
    """
    from ground_station.telemetry.tlog import iter_tlog, replay

    model = model or MonitorModel(sysids=None if sysid is None else [sysid])
    run = MonitorRun(model)
    seen = [0]

    def items():
        for i, item in enumerate(iter_tlog(path)):
            if i >= skip:
                yield item

    with _screen(console, json_out) as live:
        def show(t_log: float) -> None:
            if live is not None:
                live.update(render(model, t_log, width=live.console.width,
                                   title="gcs monitor (replay)"), refresh=True)
            else:
                seen[0] = emit_json(model, json_out, t_log, seen[0])
                run.lines += 1

        stopped = [False]

        def stepper(t_log: float) -> bool:
            show(t_log)
            go_on = (wait_step or _wait_enter)(t_log)
            stopped[0] = not go_on
            return go_on

        replay(
            items(), lambda it: model.feed(it.msg, it.t), speed=speed, step=step,
            wait_step=stepper if step is not None else None,
            on_tick=show if step is None else None, tick=refresh, duration=duration,
        )
        if step is not None and not stopped[0] and not math.isnan(model.now):
            show(model.now)  # the end of the log
    return run


def _wait_enter(t_log: float) -> bool:
    """Wait for Enter on stdin; end of input (or 'q') stops the replay."""
    line = sys.stdin.readline()
    return bool(line) and line.strip().lower() != "q"

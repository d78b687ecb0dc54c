"""Ctrl-C for real: a ``gcs`` process interrupted while experiments run on the firmware."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

from ground_station.link import Link
from shared import wire

__all__ = ["interrupt_gcs_mid_run"]


def interrupt_gcs_mid_run(args: Sequence[str], link: Link, *, need: int = 1,
                          ready: Callable[[], bool] = lambda: True,
                          timeout: float = 90.0) -> tuple[int, str]:
    """Run ``gcs ARGS``, SIGINT it once ``ready()`` holds and experiments it started are
    under way on ``need`` firmware; return (exit status, stderr).

    "Under way" is a RUN_EXPERIMENT IN_PROGRESS ack at 2 % or more from that firmware,
    seen on ``link`` (every ground station on the bus sees every ack) after ``ready()``
    first held.
    """
    running: set[int] = set()
    armed = [False]

    def on_ack(msg) -> None:
        if (armed[0] and msg.command == wire.CMD_RUN_EXPERIMENT and msg.progress >= 2
                and msg.result == wire.mavlink.MAV_RESULT_IN_PROGRESS):
            running.add(msg.get_srcSystem())

    proc = subprocess.Popen(
        [sys.executable, "-m", "ground_station.cli", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        with link.subscribe(on_ack, ["COMMAND_ACK"]):
            deadline = time.monotonic() + timeout
            while len(running) < need:
                armed[0] = armed[0] or ready()
                if proc.poll() is not None:
                    raise AssertionError(f"gcs ended ({proc.returncode}) before the "
                                         f"interrupt: {proc.communicate()[1][-2000:]}")
                if time.monotonic() > deadline:
                    raise AssertionError(f"runs under way on {sorted(running)}, not on "
                                         f"{need} firmware, within {timeout:g} s")
                time.sleep(0.05)  # poll interval
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err

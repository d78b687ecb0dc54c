"""The firmware's slow tasks as a table (ArduPilot ``AP_Scheduler`` style).

Each task has a name, a rate and a time budget; :meth:`TaskTable.run_due` runs
every task whose time has come and counts, per task, its runs, the runs that
took longer than the budget (*overruns*) and the longest run. A task's rate can
change while the firmware runs (SET_MESSAGE_INTERVAL); a rate of None switches
it off. Times are wall-clock seconds (``time.monotonic``): the slow tasks talk
to people and other programs, whose time is the wall's.

A task the loop runs on demand rather than at a rate (servicing the link when frames
arrive, reading the realtime loop's rings) is timed with :meth:`TaskTable.timed`; its
rate reads None ("on demand"). The realtime loop's own 1 kHz tick is compiled and
timed in compiled code; the node adds it to the report (``node/operation.py``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

__all__ = ["Task", "TaskTable"]


@dataclass
class Task:
    """One slow task.

    Attributes
    ----------
    name : str
        What it is (shown in reports).
    period_s : float or None
        Seconds between runs; None = off.
    action : callable
        ``action(now)``, ``now`` in monotonic seconds.
    budget_us : float
        A run longer than this is an overrun.
    """

    name: str
    period_s: float | None
    action: Callable[[float], None]
    budget_us: float = 1000.0
    next_due: float = 0.0
    last_run: float | None = None
    runs: int = 0
    overruns: int = 0
    max_us: float = 0.0

    @property
    def rate_hz(self) -> float | None:
        """Runs per second, or None when off."""
        return None if not self.period_s else 1.0 / self.period_s


class TaskTable:
    """Runs a list of :class:`Task` at their rates and keeps their timing."""

    def __init__(self, tasks: list[Task]) -> None:
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"task names must be unique, got {names}")
        self.tasks = {t.name: t for t in tasks}

    def __getitem__(self, name: str) -> Task:
        return self.tasks[name]

    def set_period(self, name: str, period_s: float | None) -> None:
        """Change a task's period (None: off); the new rate starts with a run now."""
        task = self.tasks[name]
        task.period_s = period_s
        task.next_due = 0.0

    def run_due(self, now: float) -> None:
        """Run every task that is due at ``now``, in table order."""
        for task in self.tasks.values():
            if not task.period_s or now < task.next_due:
                continue
            # the next run is a period after this one, not after a late start: a task
            # that falls behind skips ahead instead of running in a burst
            following = task.next_due + task.period_s
            task.next_due = following if following > now else now + task.period_s
            with self.timed(task.name):
                task.action(now)
            task.last_run = now

    def add(self, task: Task) -> None:
        """One more task (a name not yet in the table)."""
        if task.name in self.tasks:
            raise ValueError(f"task names must be unique, {task.name!r} is taken")
        self.tasks[task.name] = task

    @contextlib.contextmanager
    def timed(self, name: str) -> Iterator[None]:
        """Count one run of task ``name`` (runs, longest, overruns) around a block."""
        task = self.tasks[name]
        start = time.perf_counter()
        try:
            yield
        finally:
            took_us = (time.perf_counter() - start) * 1e6
            task.runs += 1
            task.max_us = max(task.max_us, took_us)
            if took_us > task.budget_us:
                task.overruns += 1

    def report(self) -> list[dict[str, float | int | str | None]]:
        """Per task: name, rate (Hz), budget and longest run (us), runs, overruns."""
        return [
            {"name": t.name, "rate_hz": t.rate_hz, "budget_us": t.budget_us,
             "max_us": round(t.max_us, 1), "runs": t.runs, "overruns": t.overruns}
            for t in self.tasks.values()
        ]

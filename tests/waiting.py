"""Waiting for conditions in tests: poll with a deadline, never a fixed sleep.

A test that sleeps a fixed time either wastes it or races the thing it waits for.
:func:`wait_until` polls a condition and fails with a message naming what did not
happen; the deadline is a generous bound for a loaded machine, not a timing
assertion (a passing test returns as soon as the condition holds).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

__all__ = ["wait_until"]

T = TypeVar("T")


def wait_until(condition: Callable[[], T], timeout: float = 30.0, what: str = "the condition",
               interval: float = 0.02) -> T:
    """Return the first truthy value of ``condition()``, polling every ``interval`` s.

    Parameters
    ----------
    condition : callable
        Called until it returns a truthy value, which is returned.
    timeout : float
        Seconds before giving up (a bound for a loaded machine, not an expectation).
    what : str
        Named in the failure message.
    interval : float
        Seconds between polls.

    Raises
    ------
    AssertionError
        If ``condition()`` is still falsy after ``timeout`` seconds.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)

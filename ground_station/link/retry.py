"""How the link retries: one policy for every request answered by a message.

Every client request that one message answers (PARAM_REQUEST_READ / PARAM_SET ->
PARAM_VALUE, LOG_REQUEST_LIST -> LOG_ENTRY) is sent up to ``tries`` times, waiting
``per_try`` seconds for its answer each time. On a link that loses a fraction p of
the datagrams each way, one try succeeds with probability (1 - p)^2, so all of them
fail with (1 - (1 - p)^2)^tries: at p = 0.3 and 10 tries, 0.12 %; at p = 0.1, 1e-7.
What happens after that is each caller's business, but it must be the truth: a
PARAM_SET whose answers were all lost is read back before it is reported
(:mod:`ground_station.link.params`). ``bench/faults.py`` measures the resulting
success rate and time per command at 0, 10 and 30 % loss.

Other paths (batched sets, whole-record transfers) use the same policy and the
same :func:`answers` loop, so they inherit its behaviour under loss.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

__all__ = ["RetryPolicy", "REQUEST", "answers"]


@dataclass(frozen=True)
class RetryPolicy:
    """``tries`` sends of a request, ``per_try`` seconds of waiting for its answer each."""

    tries: int
    per_try: float

    @property
    def budget(self) -> float:
        """The longest the whole exchange can take, s."""
        return self.tries * self.per_try

    def describe(self) -> str:
        return f"{self.tries} tries of {self.per_try:g} s"


#: requests answered by one message; 0.6 s is six round trips of a 50 ms-delay link
REQUEST = RetryPolicy(tries=10, per_try=0.6)


def answers(waiter, send: Callable[[], None], policy: RetryPolicy = REQUEST) -> Iterator:
    """Send, then yield each message ``waiter`` receives; resend after ``per_try`` s of
    nothing, at most ``tries`` sends. The caller returns (or breaks) on the answer it
    takes; the iterator simply ends when the tries are spent."""
    for _ in range(policy.tries):
        send()
        deadline = time.monotonic() + policy.per_try
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                yield waiter.q.get(timeout=remaining)
            except queue.Empty:
                break

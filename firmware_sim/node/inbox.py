"""The firmware's input queue: bounded, fair between senders, parsed on a budget.

Transports push payloads from their own threads (:meth:`Inbox.put`); the loop
takes them (:meth:`Inbox.take`) between ticks. Three rules keep garbage from
hurting anyone else (issue 13: one 1 MB put froze the firmware for > 8 s):

* a payload larger than :data:`shared.wire.MAX_INBOUND_PAYLOAD` is dropped at once,
  unread, and counted (``oversize``);
* each sender (transport + link identity, ``shared.transport.Transport``) has its
  own queue of at most :data:`QUEUE_BYTES` (all queues together :data:`TOTAL_BYTES`;
  beyond, new payloads are dropped and counted, ``overflow``), and :meth:`take` serves
  the queues in turn, one payload each, so
  a good frame waits behind at most one payload of each other sender, however many
  a flooding sender has queued;
* :meth:`take` stops once it has handed out :data:`BUDGET_BYTES` (at least one
  payload; the loop comes back at once: :attr:`pending` tells it), which bounds the
  parsing done between two ticks to max(BUDGET_BYTES, one payload) x the parser's
  worst cost per byte (``shared.framing``): 0.4 us per byte of crafted input, 2-11 ns
  per byte of plain garbage (``bench/faults.py``), so at most ~7 ms for one 16 KiB
  payload of the worst kind.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Iterator
from typing import Any

from shared import wire

__all__ = ["Inbox", "QUEUE_BYTES", "TOTAL_BYTES", "BUDGET_BYTES"]

#: bytes a sender may have waiting (64 maximal payloads); beyond that its new ones are
#: dropped. Bytes, not payloads: a burst of small frames is a normal client's
QUEUE_BYTES = 1 << 20
#: bytes all senders together may have waiting (memory is bounded whatever the number
#: of senders, whose identities anyone may invent)
TOTAL_BYTES = 8 << 20
#: bytes handed to the parser per :meth:`Inbox.take` (one service of the loop)
BUDGET_BYTES = 4096


class Inbox:
    """Per-sender payload queues, served round robin on a byte budget."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queues: collections.OrderedDict[tuple, collections.deque] = \
            collections.OrderedDict()
        self.oversize = 0
        self.overflow = 0
        self._bytes: dict[tuple, int] = {}
        self._total = 0

    def put(self, data: bytes, via: Any, sender: str | None, whole: bool = True) -> bool:
        """Queue one payload; False when it was dropped (too big, or the queue full)."""
        if whole and len(data) > wire.MAX_INBOUND_PAYLOAD:
            self.oversize += 1
            return False
        key = (id(via), sender)
        n = len(data)
        with self._lock:
            if self._bytes.get(key, 0) + n > QUEUE_BYTES or self._total + n > TOTAL_BYTES:
                self.overflow += 1
                return False
            q = self._queues.get(key)
            if q is None:
                q = self._queues[key] = collections.deque()
            q.append((data, via, sender))
            self._bytes[key] = self._bytes.get(key, 0) + n
            self._total += n
        return True

    @property
    def pending(self) -> bool:
        """True while any payload waits."""
        with self._lock:
            return any(self._queues.values())

    def take(self, budget: int = BUDGET_BYTES) -> Iterator[tuple[bytes, Any, str | None]]:
        """Payloads ``(data, via, sender)``, one per sender in turn, until ``budget``
        bytes were handed out or nothing waits (the first payload always comes)."""
        spent = 0
        while spent < budget:
            with self._lock:
                item = None
                for key in list(self._queues):
                    q = self._queues[key]
                    if q:
                        item = q.popleft()
                        self._bytes[key] -= len(item[0])
                        self._total -= len(item[0])
                        self._queues.move_to_end(key)  # the next turn is someone else's
                        break
                    del self._queues[key]  # an empty queue: forget the sender
                    del self._bytes[key]
            if item is None:
                return
            spent += len(item[0])
            yield item

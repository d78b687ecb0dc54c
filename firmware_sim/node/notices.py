"""Ground-station connects, and what the firmware tells every station that connects.

Some states must reach whoever looks, not only whoever was there when they began: a
corrupt parameter store, experiment overrides the firmware reverted itself after
their ground station went away (issue 13). A STATUSTEXT sent once is easily missed
(the station was not there yet, or the datagram was lost), so these are *notices*:
repeated to every ground station that connects while they hold, and ``gcs`` prints
them on stderr (:data:`shared.events.CONNECT_NOTICES`).

A *connect* is the first frame from a ground station not heard for :data:`GAP`
seconds, keyed by its link identity (``shared.transport.Transport``: sender) or, when
the transport cannot tell, by (transport, sysid, compid).
"""

from __future__ import annotations

from dataclasses import dataclass

from shared.events import Kind

__all__ = ["GAP", "Notice", "Peers"]

#: s of silence after which a ground station's next frame is a new connect
GAP = 10.0


@dataclass
class Notice:
    """A notice: its event, and until when (monotonic s; None = until cleared)."""

    kind: Kind
    detail: str
    until: float | None = None


class Peers:
    """Ground stations heard from, and when last: tells a connect from a session going on."""

    def __init__(self) -> None:
        self._last: dict[object, float] = {}

    def heard(self, key: object, now: float) -> bool:
        """Note a frame from ``key``; True when it is a connect (new, or back after GAP)."""
        last = self._last.get(key)
        self._last[key] = now
        if len(self._last) > 1024:  # senders long gone: forget them
            self.prune(now)
        return last is None or now - last > GAP

    def last_heard(self, key: object) -> float | None:
        """When ``key`` was last heard (monotonic s), None if never."""
        return self._last.get(key)

    def prune(self, now: float) -> None:
        """Forget the stations silent for longer than GAP."""
        self._last = {k: t for k, t in self._last.items() if now - t <= GAP}

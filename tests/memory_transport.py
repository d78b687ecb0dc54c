"""An in-memory transport for tests of an in-process Node: payloads in and out, no network.

It is a real :class:`shared.transport.Transport` (the node cannot tell it from zenoh):
:meth:`MemoryTransport.push` delivers a payload as a transport thread would, with the
sender's link identity; what the node sends is kept in ``sent``.
"""

from __future__ import annotations

from shared.transport import Transport

__all__ = ["MemoryTransport"]


class MemoryTransport(Transport):
    """Whole payloads in (:meth:`push`) and out (``sent``), in memory."""

    def __init__(self) -> None:
        super().__init__()
        self.sent: list[bytes] = []

    def send(self, data: bytes, sysid: int | None = None) -> None:
        self.sent.append(data)

    def close(self) -> None:
        pass

    def push(self, data: bytes, sender: str | None = None) -> None:
        """Deliver ``data`` to the receiver, from ``sender``."""
        self._deliver(data, None, sender)

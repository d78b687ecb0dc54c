"""A run's record compressed while the run goes on, so it is stored right after its last tick.

Deflating a whole record after the run cost as long as the run's own ticks (a 60 s
record: 5.3 MB of doubles, 40-70 ms of zlib against 70 ms of compiled ticks), and the
final COMMAND_ACK waits for the stored record. :class:`RecordStream` hands each block
of :data:`shared.records.BLOCK_ROWS` finished rows to one worker thread as soon as the
engine has run it (numpy and zlib release the GIL, so it deflates on the other core
while the loop ticks on); :meth:`RecordStream.finish` then only encodes the last,
partial block and puts the record together. The bytes are those of
:func:`shared.records.encode_record` for the finished record.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from shared.records import BLOCK_ROWS, RecordEncoder, encode_block

__all__ = ["RecordStream"]

_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def _worker() -> ThreadPoolExecutor:
    """The one compression thread of this process (made on first use)."""
    global _pool
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="record-deflate")
        return _pool


class RecordStream:
    """The blocks of one run's record, deflated as the run produces them.

    Parameters
    ----------
    names : sequence of str
        The record's columns (the experiment's, in its order).
    """

    def __init__(self, names) -> None:
        self.names = tuple(names)
        self._blocks: list[Future] = []
        self._rows = 0  # rows handed to the worker

    def feed(self, exp: Any) -> None:
        """Hand every completed, not yet handed block of ``exp``'s rows to the worker.

        The rows are read-only views (``exp.rows``): the engine writes only rows past
        its tick, so the worker reads finished memory.
        """
        while exp.tick - self._rows >= BLOCK_ROWS:
            rows = exp.rows(self._rows, self._rows + BLOCK_ROWS, self.names)
            self._blocks.append(_worker().submit(encode_block, list(rows.values())))
            self._rows += BLOCK_ROWS

    def finish(self, record_id: int, meta: dict, exp: Any) -> bytes:
        """The record's bytes: the worker's blocks, the last rows, ``meta`` and the CRC."""
        enc = RecordEncoder(self.names)
        for block in self._blocks:
            enc.add(block.result())
        if exp.tick > self._rows:
            rows = exp.rows(self._rows, exp.tick, self.names)
            enc.add(encode_block(list(rows.values())))
        return enc.finish(record_id, meta)

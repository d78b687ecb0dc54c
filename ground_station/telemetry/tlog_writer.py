"""``--tlog FILE``: record every MAVLink frame a gcs command sends and receives.

The format is pymavlink's telemetry log: for each frame, an 8-byte big-endian
count of microseconds since the Unix epoch, then the raw frame bytes. pymavlink
(``mavutil.mavlink_connection("x.tlog")``) and ``mavlogdump.py`` read it.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

__all__ = ["TlogWriter"]


class TlogWriter:
    """Append frames to a .tlog file; thread-safe (the link writes from several threads)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._fh = self.path.open("ab")
        except OSError as exc:
            from ground_station.errors import GcsError

            raise GcsError(f"cannot open tlog file {str(self.path)!r}: {exc.strerror}") from exc
        self._lock = threading.Lock()
        self.frames = 0

    def write(self, frame: bytes, t: float | None = None) -> None:
        """Record one whole frame with its wall-clock time (now by default)."""
        stamp = int((time.time() if t is None else t) * 1e6)
        with self._lock:
            if self._fh.closed:
                return
            self._fh.write(struct.pack(">Q", stamp) + frame)
            self.frames += 1

    def close(self) -> None:
        with self._lock:
            if not self._fh.closed:
                self._fh.flush()
                self._fh.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

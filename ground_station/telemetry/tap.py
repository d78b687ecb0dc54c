"""FrameTap: every frame the link sends and receives, to the model (and a tlog)."""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

from ground_station.telemetry.model import MonitorModel
from shared import wire

__all__ = ["FrameTap"]


class FrameTap:
    """Sees every frame a :class:`~ground_station.link.Link` sends and receives.

    The link hands each frame, with its stamp, to ``link.tlog`` (the ``--tlog``
    recorder). The tap takes that place: it passes every frame on to what was
    there before (the link's recorder, or another tap), writes it to its own
    ``recorder`` if it has one, and decodes a copy for the monitor. So the
    monitor is fed exactly the frames and stamps its recorder holds, and a
    replay of that tlog builds the same view.
    """

    def __init__(self, recorder: Any = None, previous: Any = None) -> None:
        self.recorder = recorder
        self.previous = previous
        self._reader = wire.FrameReader(wire.new_mav(wire.GCS_SYSID, wire.GCS_COMPID))
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._frozen = False
        self.frames = 0

    @classmethod
    def install(cls, link: Any, recorder: Any = None) -> FrameTap:
        """Put a tap in ``link``'s frame-recorder slot and return it.

        ``recorder`` (a :class:`ground_station.telemetry.tlog_writer.TlogWriter`), if
        given, records what this tap feeds its monitor.
        """
        tap = cls(recorder, link.tlog)
        link.tlog = tap
        return tap

    def write(self, frame: bytes, t: float | None = None) -> None:
        """Take one frame (the recorder's interface), stamped now unless ``t`` is given."""
        # A tlog keeps whole microseconds and is read back as usec * 1e-6: stamp the
        # model with that very number, and hand recorders a time that truncates to it.
        usec = int((time.time() if t is None else t) * 1e6)
        t_rec = (usec + 0.5) * 1e-6
        if self.previous is not None:
            self.previous.write(frame, t_rec)
        with self._lock:
            if self._frozen:
                return
            if self.recorder is not None:
                self.recorder.write(frame, t_rec)
            pairs = self._reader.feed(frame, whole=True)
            self.frames += 1
            for _, msg in pairs:
                self._queue.put((msg, usec * 1.0e-6))

    def freeze(self) -> None:
        """Take no more frames: what was recorded is then exactly what was queued."""
        with self._lock:
            self._frozen = True

    def uninstall(self, link: Any) -> None:
        """Give ``link`` back what its recorder slot held, and close our recorder."""
        self.freeze()
        link.tlog = self.previous
        if self.recorder is not None:
            self.recorder.close()

    def drain(self, model: MonitorModel) -> int:
        """Feed every message taken so far to ``model`` (in arrival order)."""
        n = 0
        while True:
            try:
                msg, t = self._queue.get_nowait()
            except queue.Empty:
                return n
            model.feed(msg, t)
            n += 1

    def close(self) -> None:
        """The link closes while the tap is in place: close what it writes to."""
        self.freeze()
        for rec in (self.previous, self.recorder):
            if rec is not None:
                rec.close()

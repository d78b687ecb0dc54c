"""Records from the firmware: one zenoh get, or the MAVLink log protocol; CRC-checked.

Over zenoh a record is fetched whole from the firmware's queryable
``fwsim/N/records/ID`` (one reply); over plain MAVLink, or from a firmware that does
not answer the get, over the log protocol (90-byte LOG_DATA frames, gaps
re-requested). Both give the same checksummed bytes, and :meth:`LogClient.fetch_record`
checks them the same way whichever way they came.
"""

from __future__ import annotations

import numbers
import queue
import time
from typing import TYPE_CHECKING

from ground_station.errors import GcsError, LinkError
from ground_station.link import retry
from shared import wire

if TYPE_CHECKING:  # numpy and the record codec load with the first record fetched
    import numpy as np

    from shared.records import Record


#: how a record travels: ``auto`` (zenoh get when the link is zenoh, else the log
#: protocol), ``zenoh`` (the get only), ``log`` (the MAVLink log protocol only)
RECORD_VIA = ("auto", "zenoh", "log")


class LogClient:
    """Records from the firmware: one zenoh get, or the MAVLink log protocol; CRC-checked."""

    # --- records -------------------------------------------------------------------
    def log_entries(self, timeout: float | None = None) -> list[dict]:
        """LOG_REQUEST_LIST: every record as {id, size, time_utc}.

        Resent by the link's retry policy (:mod:`ground_station.link.retry`) until
        every entry came (``timeout`` s per try instead, when given); entries from
        earlier tries are kept.
        """
        policy = retry.REQUEST if timeout is None else retry.RetryPolicy(3, timeout / 3)
        entries: dict[int, dict] = {}
        total = None
        w = self.link.expect(lambda m: self._from_me(m) and m.get_type() == "LOG_ENTRY")
        send = lambda: self._send(self.link.mav.log_request_list_encode(  # noqa: E731
            self.sysid, wire.FW_COMPID, 0, 0xFFFF))
        try:
            for m in retry.answers(w, send, policy):
                total = m.num_logs
                if m.id:
                    entries[m.id] = {"id": m.id, "size": m.size, "time_utc": m.time_utc}
                if len(entries) >= total:
                    return [entries[k] for k in sorted(entries)]
        finally:
            self.link.unexpect(w)
        got = "nothing" if total is None else f"{len(entries)} of {total} entries"
        raise LinkError(f"no LOG_ENTRY list from firmware {self.sysid}: {got} after "
                        f"{policy.describe()}")

    def _log_size(self, record_id: int) -> int:
        """Size of a record from LOG_ENTRY. Entries about other ids (answers to other
        ground stations) are ignored; an empty entry (id 0) means "not there" unless
        the entry asked for comes within 0.3 s after it."""
        w = self.link.expect(lambda m: self._from_me(m) and m.get_type() == "LOG_ENTRY"
                             and m.id in (0, record_id))
        send = lambda: self._send(self.link.mav.log_request_list_encode(  # noqa: E731
            self.sysid, wire.FW_COMPID, record_id, record_id))
        try:
            for m in retry.answers(w, send):
                if m.id == record_id:
                    return int(m.size)
                empty = m
                break
            else:
                raise LinkError(f"no LOG_ENTRY for record {record_id} from firmware "
                                f"{self.sysid} after {retry.REQUEST.describe()}")
            deadline = time.monotonic() + 0.3
            while (remaining := deadline - time.monotonic()) > 0:
                try:
                    m = w.q.get(timeout=remaining)
                except queue.Empty:
                    break
                if m.id == record_id:
                    return int(m.size)
        finally:
            self.link.unexpect(w)
        raise GcsError(f"firmware {self.sysid} has no record {record_id} "
                       f"({empty.num_logs} records, last id {empty.last_log_num})")

    def fetch_record_bytes(self, record_id: int, idle_timeout: float = 3.0,
                           via: str = "auto") -> bytes:
        """Download a record's raw bytes (``via``: see :data:`RECORD_VIA`).

        Raises
        ------
        GcsError
            Bad id or ``via``; the firmware has no such record.
        LinkError
            No answer (``via="zenoh"``: no queryable answered).
        """
        if not isinstance(record_id, numbers.Integral) or not 1 <= int(record_id) <= 0xFFFF:
            raise GcsError(f"record id must be an integer in 1..65535, got {record_id!r}")
        if via not in RECORD_VIA:
            raise GcsError(f"via must be one of {RECORD_VIA}, got {via!r}")
        record_id = int(record_id)
        get = getattr(self.link.transport, "get_record", None)
        if via != "log" and get is not None:
            try:
                data = get(self.sysid, record_id, timeout=max(idle_timeout, 1.0))
            except LookupError as exc:
                raise GcsError(f"firmware {self.sysid}: {exc}") from None
            if data is not None:
                return data
        if via == "zenoh":
            raise LinkError(f"record {record_id}: no answer from fwsim/{self.sysid}/records "
                            f"on {self.link.transport.name}")
        return self._fetch_record_log(record_id, idle_timeout)

    def _fetch_record_log(self, record_id: int, idle_timeout: float) -> bytes:
        """A record's bytes over the MAVLink log protocol (gaps re-requested)."""
        import numpy as np

        size = self._log_size(record_id)
        chunk = 90
        n_chunks = (size + chunk - 1) // chunk
        buf = bytearray(size)
        have = np.zeros(n_chunks, dtype=bool)
        w = self.link.expect(
            lambda m: self._from_me(m) and m.get_type() == "LOG_DATA" and m.id == record_id)
        mav = self.link.mav
        try:
            self._send(mav.log_request_data_encode(
                self.sysid, wire.FW_COMPID, record_id, 0, 0xFFFFFFFF))
            got = 0
            last = time.monotonic()
            retries = 0
            while got < n_chunks:
                try:
                    m = w.q.get(timeout=0.3)
                except queue.Empty:
                    if time.monotonic() - last > idle_timeout or retries > 20:
                        raise LinkError(
                            f"record {record_id} from firmware {self.sysid}: {got} of "
                            f"{n_chunks} chunks, then silence for {idle_timeout:g} s") from None
                    retries += 1
                    for lo, hi in _missing_ranges(have):
                        self._send(mav.log_request_data_encode(
                            self.sysid, wire.FW_COMPID, record_id, lo * chunk,
                            (hi - lo) * chunk))
                    continue
                last = time.monotonic()
                if m.count == 0 or m.ofs % chunk or m.ofs >= size:
                    continue
                k = m.ofs // chunk
                if not have[k]:
                    n = min(m.count, size - m.ofs)
                    buf[m.ofs : m.ofs + n] = bytes(m.data[:n])
                    have[k] = True
                    got += 1
            self._send(mav.log_request_end_encode(self.sysid, wire.FW_COMPID))
        finally:
            self.link.unexpect(w)
        return bytes(buf)

    def fetch_record(self, record_id: int, via: str = "auto") -> Record:
        """Download and verify record ``record_id`` (``via``: see :data:`RECORD_VIA`).

        The one path of every record, whichever way its bytes came: CRC-32 end to
        end, then the record must be the one asked for (its id) and, for a record
        this client asked for, answer that request
        (:meth:`~ground_station.link.commands.CommandClient.verify_record`).

        Raises
        ------
        LinkError
            Corrupt bytes, or a record that is not the one asked for.
        """
        from shared.records import RecordFormatError, decode_record

        data = self.fetch_record_bytes(record_id, via=via)
        try:
            rec = decode_record(data)
        except RecordFormatError as exc:
            raise LinkError(f"record {record_id} from firmware {self.sysid} corrupt: {exc}") \
                from exc
        if rec.id != int(record_id):
            raise LinkError(f"asked firmware {self.sysid} for record {record_id}, "
                            f"got record {rec.id}")
        self.verify_record(rec)  # ours must answer our request (CommandClient)
        return rec


def _missing_ranges(have: np.ndarray) -> list[tuple[int, int]]:
    import numpy as np

    missing = np.flatnonzero(~have)
    if missing.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(missing) > 1)
    starts = np.concatenate([[missing[0]], missing[breaks + 1]])
    ends = np.concatenate([missing[breaks] + 1, [missing[-1] + 1]])
    return list(zip(starts.tolist(), ends.tolist(), strict=True))

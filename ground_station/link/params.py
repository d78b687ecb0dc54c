"""The parameter protocol, client side: get, set (read back), list, store.

:meth:`ParamClient.param_get_many` and :meth:`ParamClient.param_set_many` put many
requests in flight at once (one payload), each still answered by its own
PARAM_VALUE; whatever is not answered within one attempt goes through the
one-at-a-time :meth:`~ParamClient.param_get` / :meth:`~ParamClient.param_set`
with their retries and read-back, so a batch answers as truly as single calls do.
"""

from __future__ import annotations

import math
import queue
import struct
import time
from collections.abc import Callable, Iterable, Mapping

from ground_station.errors import GcsError, LinkError, RejectedError
from ground_station.link import retry
from shared import events, wire
from shared.events import Kind
from shared.signing import is_refusal
from shared.wire import mavlink


class ParamClient:
    """The parameter protocol, client side: get, set (read back), list, store."""

    # --- parameters --------------------------------------------------------------
    def _param_exchange(self, name: str, request, what: str,
                        accept: Callable[[object], bool] | None = None) -> object | None:
        """Send ``request()`` until a PARAM_VALUE for ``name`` that ``accept``s comes.

        Every ground station on the bus sees every PARAM_VALUE: one that does not
        match (another station's set, a late answer) is kept aside and returned when
        nothing better came after all tries; None when nothing came at all. A refusal
        STATUSTEXT returns the unchanged PARAM_VALUE that follows it, marked with
        ``_refusal`` (:class:`RejectedError` if that one is lost).
        """
        def pred(m) -> bool:
            if not self._from_me(m):
                return False
            if m.get_type() == "PARAM_VALUE":
                return wire.text_field(m.param_id) == name
            return m.get_type() == "STATUSTEXT" and (
                _about(events.parse(m._text), name) or is_refusal(m._text, what)
            )

        w = self.link.expect(pred)
        stray = None
        try:
            for msg in retry.answers(w, lambda: self._send(request())):
                if msg.get_type() == "STATUSTEXT":
                    # for a refused value the unchanged PARAM_VALUE follows: take it too
                    try:
                        follow = w.q.get(timeout=0.3)
                        if follow.get_type() == "PARAM_VALUE":
                            follow._refusal = msg._text
                            return follow
                    except queue.Empty:
                        pass
                    raise RejectedError(f"firmware {self.sysid}: {msg._text}")
                if accept is None or accept(msg):
                    return msg
                stray = msg
        finally:
            self.link.unexpect(w)
        return stray

    def _param_batch(self, requests: Mapping[str, object], what: str,
                     accept: Mapping[str, Callable[[object], bool]] | None = None,
                     ) -> dict[str, object]:
        """Send every request at once; the answering PARAM_VALUE per name, one attempt.

        The batched form of :meth:`_param_exchange`'s first attempt: a name's answer is
        its first PARAM_VALUE that ``accept[name]`` takes, or, after a refusal
        STATUSTEXT for it, the (unchanged) PARAM_VALUE that follows, marked with
        ``_refusal``. Names without an answer are simply absent: the caller retries them.
        """
        names = set(requests)

        def pred(m) -> bool:
            if not self._from_me(m):
                return False
            if m.get_type() == "PARAM_VALUE":
                return wire.text_field(m.param_id) in names
            return m.get_type() == "STATUSTEXT" and f"{what} " in m._text and " rejected" in m._text

        got: dict[str, object] = {}
        refusals: dict[str, str] = {}
        w = self.link.expect(pred)
        try:
            self.link.send_many(list(requests.values()), self.sysid)
            deadline = time.monotonic() + retry.REQUEST.per_try
            while len(got) < len(names) and (remaining := deadline - time.monotonic()) > 0:
                try:
                    msg = w.q.get(timeout=remaining)
                except queue.Empty:
                    break
                if msg.get_type() == "STATUSTEXT":
                    for name in names - set(got):
                        if msg._text.startswith(f"{what} {name} rejected"):
                            refusals[name] = msg._text
                    continue
                name = wire.text_field(msg.param_id)
                if name in got:
                    continue
                if name in refusals:
                    msg._refusal = refusals[name]
                    got[name] = msg
                elif accept is None or accept[name](msg):
                    got[name] = msg
        finally:
            self.link.unexpect(w)
        return got

    def _decode_value(self, msg) -> float | int:
        name = wire.text_field(msg.param_id)
        self._types[name] = msg.param_type
        return wire.param_from_wire(msg.param_value, msg.param_type)

    def _learn_types(self, names: Iterable[str]) -> None:
        """Read the parameters whose type is not known yet (INT32 values travel bytewise).

        Raises
        ------
        RejectedError
            ``PARAM_SET NAME rejected: unknown parameter`` for a name the firmware lacks.
        """
        unknown = [n for n in names if n not in self._types]
        if not unknown:
            return
        try:
            self.param_get_many(unknown)  # in order: each read answered learns a type
        except RejectedError as exc:
            name = next(n for n in unknown if n not in self._types)  # the one refused
            raise RejectedError(f"firmware {self.sysid}: PARAM_SET {name} rejected: "
                                f"unknown parameter") from exc

    def _encode_value(self, name: str, value: float) -> float:
        """``value`` as ``name``'s PARAM_SET float (its type known); RejectedError if it cannot."""
        ptype = self._types[name]
        try:
            wire_value = wire.param_to_wire(value, ptype)
        except (TypeError, ValueError, OverflowError, struct.error) as exc:
            raise RejectedError(f"{name}: cannot encode {value!r} as its type: {exc}") from exc
        if math.isfinite(value) and not math.isfinite(wire_value):
            # it would travel as inf and be refused as "not finite": say what is wrong
            raise RejectedError(f"{name}: {value:g} does not fit in a float32 "
                                f"(|x| <= {wire.FLOAT32_MAX:g}), the type it travels in")
        if ptype == mavlink.MAV_PARAM_TYPE_INT32 and isinstance(value, float) and (
            not math.isfinite(value) or value != round(value)
        ):
            raise RejectedError(f"{name} is an integer parameter, got {value!r}")
        return wire_value

    def param_get(self, name: str) -> float | int:
        """Current value of parameter ``name`` (int for INT32 parameters).

        Raises
        ------
        RejectedError
            Unknown parameter (the firmware's STATUSTEXT is the message).
        LinkError
            No answer.
        """
        _check_name(name)
        enc = self.link.mav.param_request_read_encode
        msg = self._param_exchange(
            name, lambda: enc(self.sysid, wire.FW_COMPID, name.encode(), -1),
            "PARAM_REQUEST_READ")
        if msg is None:
            raise LinkError(f"no PARAM_VALUE for {name!r} from firmware {self.sysid} after "
                            f"{retry.REQUEST.describe()}")
        return self._decode_value(msg)

    def param_set(self, name: str, value: float) -> float | int:
        """Set ``name`` to ``value``; returns the value the firmware now holds.

        When every answer to the set is lost, the value is read back before anything
        is reported: a set that was applied is a success (issue 13: it was reported
        failed), one that was not is an error saying so, and only when the read gets
        no answer either is the outcome unknown, and the error says that.

        Raises
        ------
        RejectedError
            The firmware refused (NaN, out of range, unknown name, unsigned): its reason;
            or it holds another value after the set.
        LinkError
            No answer to the set nor to the read back: whether it was set is unknown.
        """
        _check_name(name)
        self._learn_types([name])
        ptype = self._types[name]
        wire_value = self._encode_value(name, value)
        enc = self.link.mav.param_set_encode
        want = wire.param_from_wire(wire_value, ptype)
        msg = self._param_exchange(
            name, lambda: enc(self.sysid, wire.FW_COMPID, name.encode(), wire_value, ptype),
            "PARAM_SET",
            accept=lambda m: wire.param_from_wire(m.param_value, m.param_type) == want)
        if msg is None or (getattr(msg, "_refusal", None) is None
                           and self._decode_value(msg) != want):
            msg = self._read_back(name, want, sent=msg is None)
        got = self._decode_value(msg)
        if not (got == want):
            reason = getattr(msg, "_refusal", None)
            if reason:
                raise RejectedError(f"firmware {self.sysid}: {reason} (value stays {got:g})")
            raise RejectedError(
                f"firmware {self.sysid}: PARAM_SET {name}: it holds {got:g}, not {want:g} "
                f"(set by another ground station meanwhile?)")
        self._confirmed(name, got)
        return got

    def _confirmed(self, name: str, value: float | int) -> None:
        """A set the firmware confirmed: records asked for from now on must show it."""
        self.held[name] = value
        if self.overriding:
            self._overridden.add(name)

    def param_get_many(self, names: Iterable[str]) -> dict[str, float | int]:
        """Current values of ``names``, read all at once (see the module docstring).

        Raises
        ------
        RejectedError, LinkError
            As :meth:`param_get`, for the first name that fails.
        """
        names = list(dict.fromkeys(names))
        for name in names:
            _check_name(name)
        if len(names) == 1:
            return {names[0]: self.param_get(names[0])}
        enc = self.link.mav.param_request_read_encode
        got = self._param_batch(
            {n: enc(self.sysid, wire.FW_COMPID, n.encode(), -1) for n in names},
            "PARAM_REQUEST_READ")
        return {n: self._decode_value(got[n]) if n in got else self.param_get(n) for n in names}

    def param_set_many(self, values: Mapping[str, float]) -> dict[str, float | int]:
        """Set every ``name: value`` at once; returns the values the firmware now holds.

        All PARAM_SETs are in flight together, each confirmed by its own PARAM_VALUE
        holding the value asked for; a name without that confirmation within one
        attempt is set again by :meth:`param_set` (retries, read-back). Every value
        is encoded before the first is sent.

        Raises
        ------
        RejectedError
            The firmware refused a value (its reason), or one cannot be encoded; the
            others of the batch are set.
        """
        values = dict(values)
        for name in values:
            _check_name(name)
        self._learn_types(values)
        wire_values = {n: self._encode_value(n, v) for n, v in values.items()}
        want = {n: wire.param_from_wire(w, self._types[n]) for n, w in wire_values.items()}
        enc = self.link.mav.param_set_encode
        got = self._param_batch(
            {n: enc(self.sysid, wire.FW_COMPID, n.encode(), w, self._types[n])
             for n, w in wire_values.items()},
            "PARAM_SET",
            accept={n: (lambda m, x=x: wire.param_from_wire(m.param_value, m.param_type) == x)
                    for n, x in want.items()})
        out: dict[str, float | int] = {}
        refused = []
        for name, value in values.items():
            if name not in got:
                out[name] = self.param_set(name, value)  # one at a time: retries, read-back
                continue
            out[name] = self._decode_value(got[name])
            if out[name] == want[name]:
                self._confirmed(name, out[name])
            else:
                refused.append(f"{getattr(got[name], '_refusal', None) or name} "
                               f"(value stays {out[name]:g})")
        if refused:
            raise RejectedError(f"firmware {self.sysid}: " + "; ".join(refused))
        return out

    def _read_back(self, name: str, want: float | int, sent: bool):
        """The PARAM_VALUE of a read after a set that got no (matching) answer."""
        enc = self.link.mav.param_request_read_encode
        msg = self._param_exchange(
            name, lambda: enc(self.sysid, wire.FW_COMPID, name.encode(), -1),
            "PARAM_REQUEST_READ")
        if msg is None:
            raise LinkError(
                f"firmware {self.sysid}: PARAM_SET {name} {want:g}: "
                f"{'no answer' if sent else 'no matching answer'} after "
                f"{retry.REQUEST.describe()}, nor to reading it back: whether it was set "
                f"is unknown (read it with gcs params get {name})")
        return msg

    def param_list(self, timeout: float = 10.0) -> dict[str, float | int]:
        """Every parameter, in index order (missing ones re-requested by index)."""
        values: dict[int, tuple[str, float | int]] = {}
        count = None

        def pred(m) -> bool:
            return self._from_me(m) and m.get_type() == "PARAM_VALUE"

        w = self.link.expect(pred)
        deadline = time.monotonic() + timeout
        try:
            self._send(self.link.mav.param_request_list_encode(self.sysid, wire.FW_COMPID))
            while count is None or len(values) < count:
                try:
                    m = w.q.get(timeout=0.5)
                except queue.Empty:
                    if time.monotonic() > deadline:
                        raise LinkError(
                            f"param list from firmware {self.sysid}: got {len(values)} of "
                            f"{count if count is not None else '?'} within {timeout:g} s"
                        ) from None
                    if count is None:
                        self._send(self.link.mav.param_request_list_encode(
                            self.sysid, wire.FW_COMPID))
                    else:
                        for i in range(count):
                            if i not in values:
                                self._send(self.link.mav.param_request_read_encode(
                                    self.sysid, wire.FW_COMPID, b"", i))
                    continue
                count = m.param_count
                if 0 <= m.param_index < count:
                    values[m.param_index] = (wire.text_field(m.param_id), self._decode_value(m))
        finally:
            self.link.unexpect(w)
        return dict(values[i] for i in sorted(values))

    def params_save(self) -> None:
        """MAV_CMD_PREFLIGHT_STORAGE p1=1: write the parameters to the firmware's store."""
        self.command(mavlink.MAV_CMD_PREFLIGHT_STORAGE, 1)

    def params_load(self) -> None:
        """MAV_CMD_PREFLIGHT_STORAGE p1=0: reload the parameters from the firmware's store."""
        self.command(mavlink.MAV_CMD_PREFLIGHT_STORAGE, 0)

    def params_reset(self) -> None:
        """MAV_CMD_PREFLIGHT_STORAGE p1=2: defaults, saved."""
        self.command(mavlink.MAV_CMD_PREFLIGHT_STORAGE, 2)


def _check_name(name: str) -> None:
    if not isinstance(name, str) or not name or len(name) > 16:
        raise GcsError(f"parameter name must be 1..16 characters, got {name!r}")


def _about(event: events.Event | None, name: str) -> bool:
    """True if the firmware's event refuses a request about parameter ``name``."""
    return (event is not None and event.subject == name
            and event.kind in (Kind.PARAM_REJECTED, Kind.PARAM_UNKNOWN))

"""MAVLink 2 message signing: key derivation, outgoing signatures, incoming checks.

The key is SHA-256 of the passphrase text with surrounding whitespace stripped,
exactly what MAVProxy's ``signing setup PASSPHRASE`` makes, so MAVProxy can talk
to a signed fwsim. Outgoing frames are signed by pymavlink (``sign_outgoing``);
incoming frames are checked here, not by pymavlink, so that the three ways a
frame can fail (unsigned, wrong signature, replayed timestamp) are told apart
and counted separately. See docs/security.md.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from shared import events
from shared.events import Kind
from shared.wire import frame_is_signed

__all__ = [
    "key_from_passphrase",
    "load_key_file",
    "enable_signing",
    "signing_timestamp",
    "SignatureChecker",
    "SIG_OK",
    "SIG_UNSIGNED",
    "SIG_BAD",
    "SIG_REPLAY",
    "refusal_text",
    "is_refusal",
]

SIG_OK = "ok"
SIG_UNSIGNED = "unsigned"
SIG_BAD = "bad"
SIG_REPLAY = "replay"

#: why each refusing verdict refuses, as the firmware says it
_REFUSAL_REASONS = {
    SIG_UNSIGNED: "signing required",
    SIG_BAD: "bad signature (wrong key?)",
    SIG_REPLAY: "replayed signature",
}


def refusal_text(verdict: str, msg_type: str) -> str:
    """The STATUSTEXT a firmware sends for a frame its signature check refused.

    ``"refused VERDICT MSG: reason"``: the lead is what :func:`is_refusal` keys on,
    the reason tells the three refusals apart for people.
    """
    return events.text(Kind.REFUSED, verdict, f"{msg_type}: {_REFUSAL_REASONS[verdict]}")


def is_refusal(text: str, msg_type: str) -> bool:
    """True when ``text`` is the firmware refusing a ``msg_type`` frame for its signature."""
    event = events.parse(text)
    return (event is not None and event.kind is Kind.REFUSED and event.subject in _REFUSAL_REASONS
            and event.detail.startswith(f"{msg_type}:"))

_EPOCH_2015 = 1420070400  # MAVLink signing timestamps count 10 us units from 2015-01-01
#: a stream first seen may lag our clock by at most this (10 us units): one minute,
#: as pymavlink and the MAVLink spec suggest
_NEW_STREAM_WINDOW = 6_000_000


def key_from_passphrase(passphrase: str) -> bytes:
    """32-byte key: SHA-256 of the whitespace-stripped passphrase (MAVProxy's rule)."""
    if not isinstance(passphrase, str):
        raise TypeError(f"passphrase must be str, got {type(passphrase).__name__}")
    text = passphrase.strip()
    if not text:
        raise ValueError("signing passphrase is empty (after stripping whitespace)")
    return hashlib.sha256(text.encode("utf-8")).digest()


def load_key_file(path: str | Path) -> bytes:
    """Read a passphrase file and derive its key.

    Raises
    ------
    ValueError
        If the file is missing, unreadable or empty, saying which.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"cannot read signing key file {str(p)!r}: {exc.strerror}") from exc
    try:
        return key_from_passphrase(text)
    except ValueError as exc:
        raise ValueError(f"signing key file {str(p)!r}: {exc}") from exc


def signing_timestamp(now: float | None = None) -> int:
    """Current MAVLink signing timestamp (10 us units since 2015-01-01 UTC)."""
    now = time.time() if now is None else now
    return int((now - _EPOCH_2015) * 100_000)


def enable_signing(mav, key: bytes, link_id: int = 0) -> None:
    """Make a pymavlink ``MAVLink`` object sign everything it packs with ``key``.

    Incoming checks are left to :class:`SignatureChecker` (pymavlink's own
    check is kept off so failures can be classified).
    """
    if len(key) != 32:
        raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
    mav.signing.secret_key = key
    mav.signing.link_id = link_id & 0xFF
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp())


@dataclass
class SignatureChecker:
    """Checks the signature block of incoming frames and counts the outcomes.

    A frame is ``ok`` when its 6-byte signature equals the first 6 bytes of
    SHA-256(key + frame without signature) and its timestamp is strictly newer
    than the last one accepted on its stream (link id, sysid, compid); a stream
    first seen must not lag our clock by more than one minute. A good
    signature with a stale timestamp is a ``replay``.
    """

    key: bytes
    counts: dict[str, int] = field(
        default_factory=lambda: {SIG_OK: 0, SIG_UNSIGNED: 0, SIG_BAD: 0, SIG_REPLAY: 0}
    )
    _streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def check(self, frame: bytes) -> str:
        """Classify one whole frame (and remember its timestamp if it is good)."""
        if not frame_is_signed(frame) or len(frame) < 10 + 2 + 13:
            self.counts[SIG_UNSIGNED] += 1
            return SIG_UNSIGNED
        body, sig = frame[:-6], frame[-6:]
        want = hashlib.sha256(self.key + body).digest()[:6]
        if not hmac.compare_digest(want, sig):
            self.counts[SIG_BAD] += 1
            return SIG_BAD
        link_id = frame[-13]
        tlow, thigh = struct.unpack("<IH", frame[-12:-6])
        stamp = tlow | (thigh << 32)
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None:
            if stamp <= last:
                self.counts[SIG_REPLAY] += 1
                return SIG_REPLAY
        elif stamp + _NEW_STREAM_WINDOW < signing_timestamp():
            self.counts[SIG_REPLAY] += 1
            return SIG_REPLAY
        self._streams[stream] = stamp
        self.counts[SIG_OK] += 1
        return SIG_OK

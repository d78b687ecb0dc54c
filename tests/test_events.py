"""shared.events: every kind's text parses back to itself, and nothing else is taken for one."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared import events, wire
from shared.events import Kind
from shared.signing import is_refusal, refusal_text

_SUBJECT = st.text(st.characters(whitelist_categories=("Lu", "Ll", "Nd"), whitelist_characters="_"),
                   min_size=1, max_size=16)
_DETAIL = st.text(st.characters(blacklist_categories=("Cs",)), max_size=80)


def _needs_subject(kind: Kind) -> bool:
    return "{subject}" in events._FORMATS[kind][0]


def _needs_detail(kind: Kind) -> bool:
    return "{detail}" in events._FORMATS[kind][0]


@given(st.sampled_from(list(Kind)), _SUBJECT, _DETAIL, st.integers(0, 10**10))
def test_every_kind_round_trips(kind, subject, detail, tick):
    subject = subject if _needs_subject(kind) else ""
    detail = detail if _needs_detail(kind) else ""
    t = tick / 1000 if "{t}" in events._FORMATS[kind][0] else None  # firmware time, ms ticks
    ev = events.parse(events.text(kind, subject, detail, t))
    assert ev == events.Event(kind, subject, detail, t)


def test_firmware_time_is_given_exactly_where_the_format_has_it():
    assert events.text(Kind.INJECTED, "SIM_LEAK_KI", "3e-08 (was 0)", t=12.3456) == \
        "SIM SIM_LEAK_KI injected at t 12.346 s: 3e-08 (was 0)"
    with pytest.raises(ValueError, match="needed"):
        events.text(Kind.OPERATION, "sine", "5 mm")
    with pytest.raises(ValueError, match="not used"):
        events.text(Kind.RUN_DONE, 3, t=1.0)


def test_the_firmware_wordings_users_know_are_kept():
    assert events.text(Kind.PARAM_REJECTED, "FOPID_KP", "NaN") == "PARAM_SET FOPID_KP rejected: NaN"
    assert events.text(Kind.RUN_DONE, 7) == "RUN_EXPERIMENT done: record 7"
    assert events.parse("RUN_EXPERIMENT denied: busy: record 3 running") == events.Event(
        Kind.COMMAND_DENIED, "RUN_EXPERIMENT", "busy: record 3 running")
    assert events.parse("LKM ALARM leakage suspected: d4 change -72.5% (thr 10.0%)").kind \
        is Kind.LEAK_ALARM
    assert events.parse("LKM alarm cleared: by reset").kind is Kind.LEAK_CLEARED
    assert events.parse("FAILSAFE cleared: ground-station link back").kind \
        is Kind.FAILSAFE_CLEARED
    assert events.parse("FAILSAFE: no GCS heartbeat for 3 s, valve hold").kind is Kind.FAILSAFE


@pytest.mark.parametrize("text", ["", "hello", "failsafe mentioned in passing",
                                  "an alarm about leaks, cleared", "PARAM_SET rejected"])
def test_free_text_is_no_event(text):
    assert events.parse(text) is None


def test_signing_refusals_are_events_too():
    text = refusal_text("bad", "PARAM_SET")
    assert events.parse(text).kind is Kind.REFUSED
    assert is_refusal(text, "PARAM_SET") and not is_refusal(text, "COMMAND_LONG")


def test_a_subject_with_spaces_or_a_missing_subject_is_refused():
    with pytest.raises(ValueError, match="no spaces"):
        events.text(Kind.PARAM_REJECTED, "A B", "x")
    with pytest.raises(ValueError, match="needs a subject"):
        events.text(Kind.RUN_DONE)


@given(st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=300),
       st.integers(1, 0xFFFF))
def test_statustext_split_and_join_round_trip_through_real_frames(text, text_id):
    mav = wire.new_mav(1, wire.FW_COMPID)
    reader = wire.FrameReader(wire.new_mav(wire.GCS_SYSID, wire.GCS_COMPID))
    joiner = wire.StatusTextJoiner()
    whole = []
    for chunk, cid, seq in wire.split_statustext(text, text_id):
        assert len(chunk) <= wire.STATUSTEXT_LEN
        frame = mav.statustext_encode(6, chunk, cid, seq).pack(mav)
        for _, msg in reader.feed(frame):
            if (joined := joiner.add(1, msg)) is not None:
                whole.append(joined)
    assert whole == [text]


def test_non_ascii_statustext_arrives_as_question_marks():
    (chunk, _, _), = wire.split_statustext("\u00b5m", 1)
    assert chunk == b"?m"


def test_names_come_from_pymavlink_where_it_has_them():
    assert wire.command_name(wire.CMD_RUN_EXPERIMENT) == "RUN_EXPERIMENT"
    assert wire.command_name(wire.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == "SET_MESSAGE_INTERVAL"
    assert wire.command_name(12345) == "12345"
    assert wire.result_name(wire.mavlink.MAV_RESULT_TEMPORARILY_REJECTED) == "TEMPORARILY_REJECTED"

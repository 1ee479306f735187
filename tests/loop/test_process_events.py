"""The event record: strict reading with every field bounded, and how the inbox tells it from a
reading."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ncpost.errors import BadInput
from ncpost.process_events import (
    EventKind,
    ProcessEvent,
    is_event_record,
    parse_event,
    write_event,
)


@pytest.mark.slow
@given(kind=st.sampled_from(list(EventKind)), part=st.one_of(st.none(), st.integers(1, 10**9 - 1)),
       feature=st.one_of(st.none(), st.from_regex(r"\A[A-Za-z0-9_-]{1,32}\Z")),
       moment=st.datetimes(min_value=datetime(2000, 1, 1), max_value=datetime(2100, 1, 1),
                           timezones=st.just(UTC)))
def test_written_and_read_back_the_same(kind, part, feature, moment):
    moment = moment.replace(microsecond=moment.microsecond // 1000 * 1000)
    event = ProcessEvent(kind, moment, part, feature)
    text = event.to_json()
    assert parse_event(text) == event
    assert is_event_record(text.encode())


@pytest.mark.parametrize(("text", "key"), [
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "extra": 1}', "extra"),
    ('{"event": "dressing", "at": "2026-12-15T06:00:00Z"}', "event"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00"}', "at"),  # no zone
    ('{"event": "dress", "at": "0001-01-01T00:00:00+14:00"}', "at"),  # before year 1 in UTC
    ('{"event": "dress", "at": 5}', "at"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "part": 1000000000}', "part"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "part": true}', "part"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "part": 2.0}', "part"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "feature": "a/b"}', "feature"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "feature": "' + "x" * 65 + '"}',
     "feature"),
    ('{"at": "2026-12-15T06:00:00Z"}', "event"),
])
def test_a_bad_field_is_named(text, key):
    with pytest.raises(BadInput) as info:
        parse_event(text, "x.json")
    assert info.value.key == key and info.value.source == "x.json"


@pytest.mark.parametrize("text", ["[" * 100_000, '{"event": "dress", "at": "' + "9" * 5000 + '"}',
                                  "not json", "[1, 2]"])
def test_hostile_text_is_one_clear_error(text):
    with pytest.raises(BadInput):
        parse_event(text, "x.json")


def test_a_reading_is_not_an_event_even_from_a_gauge_named_event():
    reading = {"part": 1, "dimension": 9.435, "unit": "mm", "gauge": "event",
               "measured_at": "2026-12-14T10:00:01.000Z", "raw": "+    9.4350  =A"}
    assert not is_event_record(json.dumps(reading).encode())
    assert is_event_record(b' {"event" : "dress", "at": "2026-12-15T06:00:00Z"}')


def test_write_event_is_atomic_and_refuses_a_missing_inbox(tmp_path):
    path = write_event(tmp_path, ProcessEvent(EventKind.DRESS, datetime.now(UTC), 36))
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left
    assert parse_event(path.read_text()).part == 36
    with pytest.raises(BadInput, match="no such inbox folder"):
        write_event(tmp_path / "nope", ProcessEvent(EventKind.DRESS, datetime.now(UTC)))

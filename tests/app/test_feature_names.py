"""A feature name is one rule for every input that carries one: the profile's `[[feature]]`,
a measurement record's `feature`, a process event's, a series CSV's column and a master's
`NCPOST FEATURE=` section. The event record had its own (dots, 64 characters): `ncpost event
--feature a.b` wrote a record the service then moved aside as a bad record."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ncpost.errors import BadInput
from ncpost.gauge.records import parse_record
from ncpost.process_events import parse_event
from ncpost.profile import profile_from_dict

NAMES = ["od", "OD1", "a_b-c", "x" * 32, "x" * 33, "a.b", "a b", "", "é", "od\n", "-", "_",
         "٣", "a/b", "A" * 64, ".hidden"]


def _profile_takes(name: str) -> bool:
    try:
        profile_from_dict({"feature": [{"name": name, "desired": 9.435}]})
    except BadInput:
        return False
    return True


def _record_takes(name: str) -> bool:
    record = {"part": 1, "dimension": 9.4362, "unit": "mm", "gauge": "MT60K-1",
              "measured_at": "2026-12-14T10:31:02.120Z", "raw": "+    9.4362  =A",
              "feature": name}
    try:
        parse_record(json.dumps(record))
    except BadInput:
        return False
    return True


def _event_takes(name: str) -> bool:
    try:
        parse_event(json.dumps({"event": "dress", "at": "2026-12-15T06:01:02.120Z",
                                "feature": name}))
    except BadInput:
        return False
    return True


def _agree(name: str) -> None:
    taken = _profile_takes(name)
    assert _record_takes(name) == taken, name
    assert _event_takes(name) == taken, name


@pytest.mark.parametrize("name", NAMES)
def test_every_input_takes_the_same_names(name: str) -> None:
    _agree(name)


@given(st.text(alphabet="aZ09_-. /é\n", max_size=36))
def test_every_input_takes_the_same_names_generated(name: str) -> None:
    _agree(name)

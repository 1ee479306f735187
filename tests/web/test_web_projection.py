"""The page's pure core: rows in, what the chart, table and status panel show out."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.text import any_text

from ncpost.web.address import parse_listen, url_of
from ncpost.web.feed import Cursor
from ncpost.web.projection import (
    DecisionIn,
    FeatureSpec,
    HoldingAlarm,
    ReadingIn,
    Rejected,
    control_limits,
    points_of,
    status_of,
)

MAIN = FeatureSpec("main", 9.435, 0.005, 0.003)


def reading(id_, part, dim, status="applied", reason=None, feature="main"):
    return ReadingIn(id_, part, feature, dim, status, reason, "MT60K-1", f"t{id_}")


def decision(id_, part, measured, *, final=True, action="compensate", drop="dropped",
             feature="main"):
    return DecisionIn(id_, part, feature, final, measured, 0.001 * part, 0.002 * part,
                      f"{0.001 * part:.4f}", action, f"why {part}", drop, "O1.nc", f"d{id_}")


def test_a_part_merges_its_rejected_first_and_final_readings():
    readings = [reading(1, 1, 9.436), reading(2, 2, None, "rejected", "fault: '?' record"),
                reading(3, 2, 9.452, "remeasure"), reading(4, 2, 9.4362), reading(5, 3, 9.99,
                                                                                   "rejected",
                                                                                   "implausible")]
    decisions = [decision(1, 1, 9.436), decision(2, 2, 9.452, final=False, action="remeasure"),
                 decision(3, 2, 9.4362, drop="held")]
    one, two, three = points_of(MAIN, readings, decisions)
    assert (one.part, one.measured, one.in_tolerance, one.first_reading, one.rejected) == (
        1, 9.436, True, None, ())
    assert (two.measured, two.first_reading, two.held, two.offset_next) == (
        9.4362, 9.452, True, "0.0020")
    assert two.rejected == (Rejected(None, "fault: '?' record"),)
    # a part with only a rejected reading has a point without a decision
    assert (three.measured, three.action, three.rejected) == (None, None,
                                                              (Rejected(9.99, "implausible"),))
    assert three.to_dict()["rejected"] == [{"dimension": 9.99, "reason": "implausible"}]


def test_points_are_grouped_by_feature():
    other = FeatureSpec("bore", 4.0, 0.01, 0.004)
    readings = [reading(1, 1, 9.436), reading(2, 1, 4.003, feature="bore")]
    decisions = [decision(1, 1, 9.436), decision(2, 1, 4.003, feature="bore")]
    assert [p.measured for p in points_of(other, readings, decisions)] == [4.003]
    assert [p.feature for p in points_of(MAIN, readings, decisions)] == ["main"]


def test_in_tolerance_is_strict_and_exact():
    assert MAIN.in_tolerance(9.4399) and not MAIN.in_tolerance(9.44)
    assert not MAIN.in_tolerance(9.43) and MAIN.in_tolerance(9.4301)


def test_control_limits_of_an_individuals_chart():
    values = [9.435, 9.437, 9.434, 9.438]
    limits = control_limits(values)
    mean = sum(values) / 4
    mr = (0.002 + 0.003 + 0.004) / 3
    assert limits.centre == pytest.approx(mean, abs=1e-12)
    assert limits.upper == pytest.approx(mean + 2.66 * mr, abs=1e-12)
    assert limits.lower == pytest.approx(mean - 2.66 * mr, abs=1e-12)
    assert control_limits([9.435]) is None


@given(st.lists(st.floats(9.0, 10.0), min_size=2, max_size=50))
def test_control_limits_are_symmetric_around_the_mean(values):
    limits = control_limits(values)
    assert limits.lower <= limits.centre <= limits.upper
    assert math.isclose(limits.upper - limits.centre, limits.centre - limits.lower,
                        rel_tol=1e-9, abs_tol=1e-12)


def test_status_says_holding_and_why_or_the_last_decision():
    latest = decision(7, 5, 9.4432)
    recent = [9.4391, 9.4372, 9.443, 9.4431, 9.4432]
    held = status_of(MAIN, recent, latest, [HoldingAlarm(1, "out_of_tolerance", "3 in a row")],
                     law="smtilc", gauge="<script>")
    assert held.loop == "holding" and "#1 out_of_tolerance" in held.why
    assert (held.in_tolerance, held.window, held.in_tolerance_rate) == (2, 5, 0.4)
    assert held.offset_next == "0.0050" and held.gauge == "<script>"
    assert held.cpk is not None and held.limits is not None
    going = status_of(MAIN, recent, latest, [], law="smtilc", gauge=None)
    assert (going.loop, going.why) == ("compensating", "part 5: compensate: why 5")
    waiting = status_of(MAIN, [], None, [], law="ewma", gauge=None)
    assert (waiting.loop, waiting.last_part, waiting.cpk, waiting.limits) == (
        "waiting", None, None, None)


def test_cursor_is_the_event_id():
    assert str(Cursor(12, 30)) == "12.30" and Cursor.parse("12.30") == Cursor(12, 30)
    for bad in (None, "", "12", "a.b", "1.2.3", "-1.2"):
        assert Cursor.parse(bad) is None
    assert Cursor(5, 5).covers(Cursor(5, 4)) and not Cursor(5, 5).covers(Cursor(6, 1))


@pytest.mark.parametrize(("text", "expected"), [
    ("127.0.0.1:8080", ("127.0.0.1", 8080)), ("8080", ("127.0.0.1", 8080)),
    ("0.0.0.0:80", ("0.0.0.0", 80)), ("[::1]:9000", ("::1", 9000)),
    ("grinder7.plant:0", ("grinder7.plant", 0)),
])
def test_listen_addresses(text, expected):
    assert parse_listen(text) == expected


@pytest.mark.parametrize("text", [":80", "host:", "host:65536", "host:-1", "::1:80", "[x]:80",
                                  "host:eighty"])
def test_bad_listen_addresses_say_what_is_wrong(text):
    with pytest.raises(ValueError, match=re.escape(f"'{text}'")):
        parse_listen(text)


def test_urls():
    assert url_of("127.0.0.1", 8080) == "http://127.0.0.1:8080/"
    assert url_of("::1", 80) == "http://[::1]:80/"
    assert url_of("0.0.0.0", 80) == "http://localhost:80/"





@given(any_text(max_size=40))
def test_any_listen_text_is_an_address_or_a_clear_error(text):
    try:
        host, port = parse_listen(text)
    except ValueError as exc:
        assert repr(text)[1:-1] in str(exc) or text in str(exc)
    else:
        assert host and 0 <= port <= 65535


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False)
                    | any_text(max_size=30),
                    lambda inner: st.lists(inner, max_size=3)
                    | st.dictionaries(any_text(max_size=8), inner, max_size=4), max_leaves=8)
# any code point, lone surrogates (JSON can carry them as \udxxx) and controls included
ANY_TEXT = st.text(st.characters(categories=["L", "N", "P", "S", "Z", "Cc", "Cs"]), max_size=250)
FIELDS = st.dictionaries(st.sampled_from(["by", "cause", "action", "note", "other"]),
                         JSON | ANY_TEXT, max_size=5)


def finished(coroutine):
    """The value of a coroutine that never waits on anything (the body comes whole from
    `receive`): run to its end without an event loop, which asyncio.run made anew for each
    example (a second of the fast subset)."""
    try:
        coroutine.send(None)
    except StopIteration as done:
        return done.value
    coroutine.close()
    raise AssertionError("the body check waited on something")


@settings(deadline=None)
@given(st.one_of(FIELDS, JSON, st.binary(max_size=40).map(lambda b: ("raw", b))))
def test_a_write_body_is_accepted_whole_or_refused_with_a_reason(body):
    """Whatever a client sends, the body check gives clean fields or a BadRequest, never
    another exception (which would be a 500)."""
    import json as json_module

    from starlette.requests import Request

    from ncpost.web.app import LIMITS, BadRequest, _body

    raw = body[1] if isinstance(body, tuple) else json_module.dumps(body).encode()

    async def receive():
        return {"type": "http.request", "body": raw, "more_body": False}

    request = Request({"type": "http", "method": "POST", "headers": []}, receive)
    try:
        fields = finished(_body(request, ("by", "cause", "action")))
    except BadRequest as exc:
        assert str(exc)
        return
    assert isinstance(body, dict) and set(fields) == set(LIMITS)
    for key, value in fields.items():
        assert value is None or (isinstance(value, str) and 0 < len(value) <= LIMITS[key])
        assert value is None or value == value.strip()
        assert value is None or value.encode("utf-8")  # storable: no lone surrogate
    assert all(fields[k] for k in ("by", "cause", "action"))


@pytest.mark.parametrize(("law", "params", "band"), [
    ("smtilc", {}, 0.003),  # the profile's law.e_lim
    ("robust", {}, 0.0),  # robust holds in its own dead_band, 0 by default
    ("robust", {"params.dead_band": 0.002}, 0.002),
])
def test_the_band_shown_is_the_one_the_law_holds_in(tmp_path, law, params, band) -> None:
    from support.service import write_profile

    from ncpost.profile import load_profile
    from ncpost.web.feed import feature_specs

    profile = load_profile(write_profile(tmp_path, law=law, law_params=params))
    (spec,) = feature_specs(profile)
    assert spec.e_lim == band

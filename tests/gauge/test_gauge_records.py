"""Counter lines and record files: exact parsing, typed errors, and no guessed numbers."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from decimal import Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st
from support.text import any_text

from ncpost.errors import BadInput
from ncpost.gauge.records import (
    MAX_PART,
    MAX_RECORD_BYTES,
    LineBuffer,
    MeasurementRecord,
    RecordError,
    RecordFileError,
    convert,
    fault_line,
    format_line,
    format_timestamp,
    parse_line,
    parse_record,
    record_name,
    rejected_name,
)


def test_the_manuals_example_line() -> None:
    reading = parse_line(b"-      5.23  =A\r\n")
    assert reading.value == Decimal("-5.23")
    assert (reading.unit, reading.status, reading.series) == ("mm", "=", "A")
    assert reading.raw == "-      5.23  =A"
    assert not reading.fault


def test_the_contracts_example_line_round_trips() -> None:
    line = b"+    9.4362  =A\r\n"
    assert parse_line(line).value == Decimal("9.4362")
    assert format_line(Decimal("9.4362")) == line
    assert format_line(9.4362, status="=", series="A") == line


def test_inch_values_are_converted_exactly() -> None:
    reading = parse_line(b'+    0.3715 "=A\r\n')
    assert (reading.value, reading.unit) == (Decimal("0.3715"), "inch")
    assert reading.value_in("mm") == Decimal("9.43610")
    assert reading.value_in("inch") == Decimal("0.3715")
    # mm to inch keeps two more decimals than the reading had
    assert convert(Decimal("9.4362"), "mm", "inch") == Decimal("0.371504")


def test_a_fault_record_is_never_a_number() -> None:
    for line in (b"+    9.4362 ? A\r\n", b"+           ?  \r\n", fault_line(9.4362), fault_line()):
        reading = parse_line(line)
        assert reading.fault
        assert reading.value is None and reading.unit is None
        with pytest.raises(ValueError, match="fault"):
            reading.value_in("mm")
    assert fault_line(9.4362) == b"+    9.4362 ? A\r\n"


@pytest.mark.parametrize(("line", "kind", "detail"), [
    (b"+    9.4362  =A", "unterminated", "no CR LF after 15 bytes"),
    (b"+    9.4362  =A\n", "unterminated", "no CR LF after 16 bytes"),
    (b"+    9.43", "unterminated", "no CR LF after 9 bytes"),
    (b"+    9.4362  =A+    9.4363  =A\n", "overlong", "31 bytes without CR LF"),
    (b"+     9.4362  =A\r\n", "overlong", "16 characters before CR LF"),
    (b"+    9.4362  =A+    9.4363  =A\r\n", "overlong", "30 characters before CR LF"),
    (b"+   9.4362  =A\r\n", "short", "14 characters before CR LF"),
    (b"\r\n", "short", "0 characters"),
    (b"+    9.4\xb362  =A\r\n", "non-ascii", "byte 0xb3 in column 9"),
    (b"+    9.4\x1362  =A\r\n", "garbled", "control character 0x13 in column 9"),
    (b"+    9.4\r62  =A\r\n", "garbled", "control character 0x0d in column 9"),
    (b"+    9.436r  =A\r\n", "garbled", "value field '    9.436r'"),
    (b"+    9.43 6  =A\r\n", "garbled", "value field"),
    (b"+   9.4362   =A\r\n", "garbled", "value field '   9.4362 '"),
    (b"+    9..362  =A\r\n", "garbled", "value field"),
    (b"+         .  =A\r\n", "garbled", "value field"),
    (b"+   -9.4362  =A\r\n", "garbled", "value field"),
    (b"     9.4362  =A\r\n", "garbled", "sign ' '"),
    (b"+    9.4362x =A\r\n", "garbled", "column 12"),
    (b"+    9.4362 m=A\r\n", "garbled", "unit character 'm'"),
    (b"+    9.4362  !A\r\n", "garbled", "status character '!'"),
    (b"+    9.4362  =X\r\n", "garbled", "series character 'X'"),
])
def test_anything_that_is_not_a_record_is_a_typed_error(line: bytes, kind: str,
                                                        detail: str) -> None:
    with pytest.raises(RecordError) as caught:
        parse_line(line)
    assert caught.value.kind == kind
    assert detail in caught.value.detail
    assert str(caught.value).startswith(f"{kind}: ")
    assert caught.value.data == line


def test_error_raw_text_shows_what_came() -> None:
    with pytest.raises(RecordError) as caught:
        parse_line(b"+    9.4\xb362  =A\r\n")
    assert caught.value.raw == "+    9.4\\xb362  =A"


def test_format_line_refuses_what_the_counter_cannot_show() -> None:
    with pytest.raises(ValueError, match="10-character"):
        format_line(Decimal("123456.78901"))
    for bad in ("nan", "inf", "x"):
        with pytest.raises(ValueError, match="not a number"):
            format_line(bad)
    with pytest.raises(ValueError, match="status"):
        format_line(1, status="?")
    with pytest.raises(ValueError, match="series"):
        format_line(1, series="AA")
    assert format_line(Decimal("-0.00001")) == b"+    0.0000  =A\r\n"  # no negative zero
    assert format_line(-5.23, decimals=2, status=" ", series=" ") == b"-      5.23    \r\n"
    assert format_line(9.43625, decimals=4, status=">") == b"+    9.4363  >A\r\n"


_VALUES = st.decimals(min_value=Decimal("-99999.9999"), max_value=Decimal("99999.9999"),
                      places=4, allow_nan=False, allow_infinity=False)


@given(value=_VALUES, unit=st.sampled_from(["mm", "inch"]), status=st.sampled_from("<>= "),
       series=st.sampled_from("SAGD "))
def test_format_then_parse_gives_the_same_reading(value: Decimal, unit: str, status: str,
                                                  series: str) -> None:
    line = format_line(value, unit=unit, status=status, series=series)  # type: ignore[arg-type]
    reading = parse_line(line)
    assert len(line) == 17
    assert reading.value == value
    assert (reading.unit, reading.status, reading.series) == (unit, status, series)


def _mutations(line: bytes) -> st.SearchStrategy[bytes]:
    """A valid line with one byte replaced, inserted or deleted."""
    def apply(args: tuple[str, int, int]) -> bytes:
        op, at, byte = args
        at %= len(line)
        if op == "replace":
            return line[:at] + bytes([byte]) + line[at + 1:]
        if op == "insert":
            return line[:at] + bytes([byte]) + line[at:]
        return line[:at] + line[at + 1:]
    return st.tuples(st.sampled_from(["replace", "insert", "delete"]), st.integers(0, 99),
                     st.integers(0, 255)).map(apply)


@given(data=st.one_of(st.binary(max_size=40), _mutations(b"+    9.4362  =A\r\n"),
                      _mutations(b'-     0.371 "<G\r\n')))
def test_any_bytes_parse_exactly_or_raise_a_record_error(data: bytes) -> None:
    try:
        reading = parse_line(data)
    except RecordError as exc:
        assert exc.kind in ("unterminated", "overlong", "short", "non-ascii", "garbled")
        return
    # accepted: exactly one frame, and its number is the text it carried, not a repair of it
    assert len(data) == 17 and data.endswith(b"\r\n")
    assert reading.raw == data[:-2].decode("ascii")
    if reading.value is not None:
        field = reading.raw[1:11].strip()
        assert reading.value == Decimal(("-" if reading.raw[0] == "-" else "") + field)


def test_line_buffer_cuts_at_crlf_and_keeps_the_rest() -> None:
    buffer = LineBuffer()
    assert buffer.feed(b"+    9.4362  =A\r\n+    9.43") == [b"+    9.4362  =A\r\n"]
    assert buffer.pending
    assert buffer.feed(b"62  =A\r") == []
    assert buffer.feed(b"\n") == [b"+    9.4362  =A\r\n"]
    assert not buffer.pending
    assert buffer.take_partial() is None
    buffer.feed(b"+   9")
    assert buffer.take_partial() == b"+   9"
    assert not buffer.pending


def test_line_buffer_cuts_noise_off_without_eating_the_next_line() -> None:
    buffer = LineBuffer(keep=20)
    frames = buffer.feed(b"x" * 50)
    assert frames == [b"x" * 20]
    assert not buffer.pending
    assert buffer.feed(b"y" * 30 + b"\r") == []  # still the same run of noise
    assert buffer.feed(b"\n+    9.4362  =A\r\n") == [b"+    9.4362  =A\r\n"]
    # a long line with its CR LF in one chunk: one overlong frame, then the next line
    assert buffer.feed(b"z" * 25 + b"\r\n+    9.4363  =A\r\n") == [
        b"z" * 20, b"+    9.4363  =A\r\n"]
    # its CR LF straddling the cut
    assert buffer.feed(b"w" * 19 + b"\r\n" + b"+    9.4364  =A\r\n") == [
        b"w" * 19 + b"\r", b"+    9.4364  =A\r\n"]
    with pytest.raises(RecordError, match="overlong"):
        parse_line(b"z" * 20)
    with pytest.raises(ValueError):
        LineBuffer(keep=17)


_FRAMES = st.lists(st.one_of(
    st.sampled_from([b"+    9.4362  =A\r\n", b"-      5.23  =A\r\n", b"\r\n", b"junk\r\n"]),
    st.binary(max_size=30).map(lambda b: b.replace(b"\r", b"") + b"\r\n"),
), max_size=12)


@given(frames=_FRAMES, cuts=st.lists(st.integers(0, 400), max_size=10))
def test_line_buffer_gives_the_same_frames_however_the_bytes_are_chunked(
        frames: list[bytes], cuts: list[int]) -> None:
    stream = b"".join(frames)
    whole = LineBuffer().feed(stream)
    chunked = LineBuffer()
    got: list[bytes] = []
    last = 0
    for cut in sorted(c % (len(stream) + 1) for c in cuts) + [len(stream)]:
        got += chunked.feed(stream[last:cut])
        last = cut
    assert got == whole
    assert whole == [f if len(f) <= 80 else f[:80] for f in frames]


def _example() -> MeasurementRecord:
    moment = datetime(2026, 12, 14, 10, 31, 2, 120999, tzinfo=UTC)
    return MeasurementRecord(17, Decimal("9.4362"), "mm", "MT60K-1", moment, "+    9.4362  =A")


def test_record_json_is_the_contracts_shape() -> None:
    assert _example().to_json() == (
        '{"part": 17, "dimension": 9.4362, "unit": "mm", "gauge": "MT60K-1", '
        '"measured_at": "2026-12-14T10:31:02.120Z", "raw": "+    9.4362  =A"}\n')
    assert _example().file_name(25) == "0000000025-000017.json" == record_name(25, 17)


def test_rejected_record_json_adds_why() -> None:
    record = MeasurementRecord(18, None, "mm", "MT60K-1", _example().measured_at,
                               "+    9.4362 ? A", rejected="fault: the counter sent a '?'")
    data = json.loads(record.to_json())
    assert data["dimension"] is None
    assert data["rejected"] == "fault: the counter sent a '?'"
    assert list(data) == ["part", "dimension", "unit", "gauge", "measured_at", "raw", "rejected"]
    assert record.file_name(7) == "0000000007-fault.json" == rejected_name(7, "fault")


def test_timestamps_are_utc_milliseconds_with_z() -> None:
    from datetime import timedelta, timezone
    moment = datetime(2026, 12, 14, 11, 31, 2, 5000, tzinfo=timezone(timedelta(hours=1)))
    assert format_timestamp(moment) == "2026-12-14T10:31:02.005Z"


def test_parse_record_reads_back_exact_decimals() -> None:
    back = parse_record(_example().to_json())
    assert back.dimension == Decimal("9.4362")
    assert back.measured_at == datetime(2026, 12, 14, 10, 31, 2, 120000, tzinfo=UTC)
    assert back.part == 17 and back.raw == "+    9.4362  =A" and back.rejected is None
    assert parse_record('{"part": 1, "dimension": 9, "unit": "mm", "gauge": "g", '
                        '"measured_at": "2026-01-01T00:00:00Z", "raw": ""}').dimension == 9


@pytest.mark.parametrize(("text", "where"), [
    ("{", "not valid JSON"),
    ("[]", "a JSON object"),
    ('{"part": 1}', "key 'dimension': missing key"),
    ('{"part": 0, "dimension": 9.4, "unit": "mm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00Z", "raw": ""}', "key 'part': 0 is not a part number from 1"),
    ('{"part": true, "dimension": 9.4, "unit": "mm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00Z", "raw": ""}', "key 'part': must be a whole number"),
    ('{"part": 1, "dimension": "9.4", "unit": "mm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00Z", "raw": ""}', "key 'dimension': must be a number"),
    ('{"part": 1, "dimension": null, "unit": "mm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00Z", "raw": ""}', "key 'dimension': must be a number"),
    ('{"part": 1, "dimension": 9.4, "unit": "cm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00Z", "raw": ""}', "key 'unit'"),
    ('{"part": 1, "dimension": 9.4, "unit": "mm", "gauge": "g", "measured_at": '
     '"yesterday", "raw": ""}', "key 'measured_at': 'yesterday' is not an ISO 8601 time"),
    ('{"part": 1, "dimension": 9.4, "unit": "mm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00", "raw": ""}', "must say its zone"),
    ('{"part": 1, "dimension": 9.4, "unit": "mm", "gauge": "g", "measured_at": '
     '"2026-01-01T00:00:00Z", "raw": "", "extra": 1}', "key 'extra': unknown key"),
])
def test_parse_record_names_the_problem(text: str, where: str) -> None:
    with pytest.raises(BadInput) as caught:
        parse_record(text, source="inbox/x.json")
    assert caught.value.one_line().startswith("inbox/x.json")
    assert where in caught.value.one_line()


# --- hostile record files: every value bounded, every refusal a RecordFileError naming the key --
GOOD = {"part": 3, "dimension": 9.4362, "unit": "mm", "gauge": "MT60K-1",
        "measured_at": "2026-12-14T10:31:02.120Z", "raw": "+    9.4362  =A"}


def _with(**changes: object) -> str:
    return json.dumps({**GOOD, **changes})


def _raw_with(key: str, token: str) -> str:
    """GOOD with one value written as a raw JSON token (a number json.dumps would not write)."""
    return _with(**{key: "@@"}).replace('"@@"', token)


@pytest.mark.parametrize(("text", "key", "problem"), [
    (_with(part=9223372036854775807), "part", "is not a part number from 1 to 999999999"),
    (_with(part=10**9), "part", "is not a part number from 1 to 999999999"),
    (_with(part=2**63), "part", "is not a part number"),
    (_with(part=2**70), "part", "is not a part number"),
    (_raw_with("part", "9" * 5000), "part", "a 5000-character number is not a part number"),
    (_raw_with("part", "1.0"), "part", "must be a whole number"),
    (_raw_with("dimension", "9" * 5000), "dimension", "a 5000-character number"),
    (_raw_with("dimension", "9." + "4" * 5000), "dimension", "a 5002-character number"),
    (_raw_with("dimension", "1e999999999"), "dimension", "is beyond +-10000"),
    (_raw_with("dimension", "NaN"), "dimension", "'NaN' is not a finite number"),
    (_raw_with("dimension", "-Infinity"), "dimension", "'-Infinity' is not a finite number"),
    (_with(dimension=2**70), "dimension", "is beyond +-10000"),
    (_with(measured_at="0001-01-01T00:00:00+14:00"), "measured_at",
     "is not a time that exists in UTC"),
    (_with(measured_at="9999-12-31T23:59:59-14:00"), "measured_at",
     "is not a time that exists in UTC"),
    (_with(dimension=None, rejected=""), "rejected", "must say why"),
    (_with(dimension=None, rejected="   "), "rejected", "must say why"),
    (_with(rejected=7), "rejected", "must be a string"),
    (_with(gauge="g" * 257), "gauge", "a 257-character string; at most 256"),
    (_with(raw="x" * 1025), "raw", "at most 1024"),
    (_with(measured_at="2026-12-14T10:31:02" + "0" * 60 + "Z"), "measured_at", "at most 64"),
    (_with(unit=["mm"]), "unit", "must be a string"),
    (_with(dimension={"a": 1}), "dimension", "must be a number"),
    ('{"part": 1, "part": 2' + _with()[len('{"part": 3'):], "part", "the key appears twice"),
])
def test_hostile_values_are_refused_naming_the_key(text: str, key: str, problem: str) -> None:
    with pytest.raises(RecordFileError) as caught:
        parse_record(text, source="inbox/x.json")
    assert caught.value.key == key
    assert problem in caught.value.one_line()
    assert caught.value.one_line().startswith(f"inbox/x.json: key '{key}': ")


@pytest.mark.parametrize(("text", "problem"), [
    ("[" * 100_000 + "]" * 100_000, "200000 characters; a record has at most 65536"),
    ("[" * 30_000 + "]" * 30_000, "nested too deep"),  # within the size bound: deep still
    ("{\"part\": " + "[{\"a\": " * 5_000 + "1" + "}]" * 5_000 + "}", "nested too deep"),
    (_with(raw="x" * MAX_RECORD_BYTES), f"a record has at most {MAX_RECORD_BYTES}"),
])
def test_deep_and_huge_files_are_refused(text: str, problem: str) -> None:
    with pytest.raises(RecordFileError) as caught:
        parse_record(text, source="inbox/x.json")
    assert problem in caught.value.one_line()


def test_a_bad_record_still_says_its_part_when_that_was_readable() -> None:
    with pytest.raises(RecordFileError) as caught:
        parse_record(_with(part=12, dimension=None, rejected=""))
    assert caught.value.part == 12
    with pytest.raises(RecordFileError) as caught:
        parse_record(_with(part=2**70))
    assert caught.value.part is None


def test_the_bounds_themselves_are_accepted() -> None:
    record = parse_record(_with(part=MAX_PART, dimension=-10000,
                                measured_at="0001-01-01T00:00:00-14:00", gauge="g" * 256))
    assert (record.part, record.dimension) == (MAX_PART, Decimal(-10000))
    assert record.measured_at == datetime(1, 1, 1, 14, tzinfo=UTC)
    assert format_timestamp(record.measured_at) == "0001-01-01T14:00:00.000Z"


_JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(), any_text(max_size=20),
    st.sampled_from(["", " ", "mm", "inch", "2026-12-14T10:31:02Z", "0001-01-01T00:00:00+14:00",
                     "9999-12-31T23:59:59-01:00", "2026-12-14T10:31:02"]),
    st.lists(st.integers(), max_size=2), st.dictionaries(any_text(max_size=3), st.integers(),
                                                         max_size=2))


@given(st.dictionaries(st.sampled_from([*GOOD, "rejected", "extra"]), _JSON_VALUES)
       .map(lambda changes: {**GOOD, **changes}),
       st.lists(st.sampled_from([*GOOD, "rejected"]), max_size=2))
def test_any_record_text_is_a_bounded_record_or_a_record_file_error(data, dropped) -> None:
    """Whatever the values, the parser returns a record whose every field is within its bounds,
    or refuses with one RecordFileError: never another exception."""
    for key in dropped:
        data.pop(key, None)
    text = json.dumps(data)
    try:
        record = parse_record(text, source="x.json")
    except RecordFileError as exc:
        assert exc.key is None or exc.key in data or exc.key in GOOD
        return
    assert 1 <= record.part <= MAX_PART
    assert record.dimension is None or (record.dimension.is_finite()
                                        and abs(record.dimension) <= 10_000)
    assert record.dimension is not None or record.rejected
    assert record.unit in ("mm", "inch")
    format_timestamp(record.measured_at)  # never overflows
    assert all(len(v) <= 1024 for v in (record.gauge, record.raw, record.rejected or ""))

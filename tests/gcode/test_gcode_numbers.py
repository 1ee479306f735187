"""Exact decimal shifting of NC number text, offset rounding, header comments, file names."""

from decimal import Decimal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncpost.errors import BadInput
from ncpost.gcode import header_comment, program_filename, round_offset
from ncpost.gcode.numbers import (
    EXACT,
    MAX_DIGITS,
    Shifter,
    code_number,
    places_needed,
    shift_increments,
    shift_text,
)
from ncpost.profile import profile_from_dict

D = Decimal


@pytest.mark.parametrize(
    ("text", "shift", "expected"),
    [
        ("10.5", "0.004", "10.504"),  # as many decimals as the shift needs
        ("10.500", "0.004", "10.504"),
        ("10.5000", "0.004", "10.5040"),  # or as the original has
        ("10.5", "0.0040", "10.504"),  # trailing zeros of the offset are not "needed"
        ("10.", "0.004", "10.004"),
        ("10.", "1", "11."),  # the trailing decimal point stays (X10 would mean 10 um)
        ("10", "1", "11"),
        ("10", "0.004", "10.004"),
        (".5", "0.004", ".504"),  # no leading zero stays without one
        ("-.5", "0.004", "-.496"),
        (".999", "0.004", "1.003"),
        ("05.000", "0.004", "05.004"),  # zero padding kept
        ("-05.000", "0.004", "-04.996"),
        ("+1.0", "0.004", "+1.004"),  # explicit plus sign kept
        ("+0.002", "-0.004", "-0.002"),
        ("-0.004", "0.004", "0.000"),  # no negative zero
        ("0.0001", "-0.0001", "0.0000"),
        ("9.9999", "0.0001", "10.0000"),  # carries
        ("-10.0000", "0.0001", "-9.9999"),  # borrows
        ("123456.123456789", "0.000000001", "123456.123456790"),
    ],
)
def test_shift_text_keeps_the_style(text: str, shift: str, expected: str) -> None:
    assert shift_text(text, D(shift)) == expected
    assert Shifter(D(shift))(text) == expected


def test_long_values_are_exact_not_rounded_to_28_digits() -> None:
    # abs() and * in the default context round to 28 digits: 0.1111...(30) lost two places
    text = "0." + "1" * 30
    assert shift_text(text, D("0.0037")) == "0.1148" + "1" * 26
    assert Shifter(D("0.0037"))("-" + text) == "-0.1074" + "1" * 26
    assert Shifter(D("0.0037"))("0.0000000001") == "0.0037000001"
    assert code_number("1." + "0" * 40) == "1"
    assert code_number("1." + "0" * 30 + "1") == "1." + "0" * 30 + "1"


def test_places_needed() -> None:
    assert places_needed(D("0.0040")) == 3
    assert places_needed(D("-1.50")) == 1
    assert places_needed(D("100")) == 0
    assert places_needed(D("0")) == 0


def test_increments_keep_their_style() -> None:
    assert shift_increments("10", 4) == "14"
    assert shift_increments("-0010", 4) == "-0006"
    assert shift_increments("+5", -10) == "-5"
    with pytest.raises(ValueError):
        shift_increments("10.", 1)


def test_not_a_number_is_an_error() -> None:
    for text in ("", ".", "-", "1e3", "1.2.3"):
        with pytest.raises(ValueError):
            shift_text(text, D("0.004"))


def test_too_long_to_add_exactly_is_refused_not_rounded() -> None:
    with pytest.raises(ArithmeticError):
        shift_text("1" * 70 + ".5", D("0.004"))


numbers = st.builds(
    lambda sign, whole, frac, point: f"{sign}{whole}{'.' if point or frac else ''}{frac}",
    st.sampled_from(["", "-", "+"]),
    st.sampled_from(["", "0", "05", "1", "14", "123", "007"]),
    st.one_of(st.text("0123456789", max_size=6),
              st.text("0123456789", max_size=MAX_DIGITS - 3)),  # up to the reader's limit
    st.booleans(),
).filter(lambda text: any(c.isdigit() for c in text))
shifts = st.decimals(min_value=-1, max_value=1, places=4, allow_nan=False)


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(numbers, shifts)
def test_table_shifter_equals_exact_arithmetic(text: str, shift: Decimal) -> None:
    result = Shifter(shift)(text) if shift else text
    expected = shift_text(text, shift) if shift else text
    assert result == expected
    # and it is the exact decimal sum (EXACT: the default context rounds at 28 digits)
    assert Decimal(result) == EXACT.add(Decimal(text), shift)


def test_round_offset_half_even_to_the_resolution() -> None:
    profile = profile_from_dict({})
    assert round_offset(D("0.00155"), profile) == D("0.0016")
    assert round_offset(D("0.00165"), profile) == D("0.0016")  # half to even
    assert round_offset(D("-0.00155"), profile) == D("-0.0016")
    assert round_offset(D("0.004"), profile) == D("0.0040")
    coarse = profile_from_dict({"axis": {"resolution": 0.0005}})
    assert round_offset(D("0.0012"), coarse) == D("0.0010")
    assert round_offset(D("0.00126"), coarse) == D("0.0015")


def test_header_comment_per_dialect() -> None:
    args = (18, D("0.0031"), D("0.00155"), "smtilc")
    text = "NCPOST PART=18 COM=0.0031 OFFSET=0.00155 LAW=smtilc"
    assert header_comment("fanuc", *args) == f"({text})"
    assert header_comment("sinumerik", *args) == f"; {text}"
    assert header_comment("linuxcnc", *args) == f"({text})"
    assert header_comment("fanuc", 2, D("-1E-5"), D("0"), "ewma") == (
        "(NCPOST PART=2 COM=-0.00001 OFFSET=0 LAW=ewma)"
    )


@pytest.mark.parametrize(
    "args",
    [
        ("heidenhain", 1, D(0), D(0), "smtilc"),
        ("fanuc", 0, D(0), D(0), "smtilc"),
        ("fanuc", 1, D(0), D(0), "bad)law"),
        ("fanuc", 1, D("NaN"), D(0), "smtilc"),
    ],
)
def test_header_comment_refuses_what_would_break_the_comment(args: tuple) -> None:
    with pytest.raises(BadInput):
        header_comment(*args)


def test_program_filename() -> None:
    assert program_filename(profile_from_dict({})) == "O1234.nc"
    sinumerik = profile_from_dict(
        {"nc": {"dialect": "sinumerik", "program_name": "INSERT35", "extension": ".MPF"}}
    )
    assert program_filename(sinumerik) == "INSERT35.MPF"
    with pytest.raises(BadInput, match="nc.program_name"):
        profile_from_dict({"nc": {"program_name": "../O1234"}})

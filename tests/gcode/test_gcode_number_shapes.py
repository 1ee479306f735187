"""Every number shape the readers accept, on every path, in every dialect.

Values with any decimal count up to the reader's limit (`MAX_DIGITS` digits; longer ones are
refused), a leading or trailing point, signs, zero padding, spaces after the address, lower-case
addresses and SINUMERIK's `X=..` forms. The bulk path (lines and file blocks) and a plan's render
must give exactly the line-by-line path's bytes (or its one-line refusal), and the line-by-line
path's values must be the exact sums (`measure_shift` reads the offset back from the texts).
"""

from __future__ import annotations

import io
from decimal import Decimal

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from ncpost.errors import BadInput
from ncpost.gcode import ENCODING, ERRORS, measure_shift
from ncpost.gcode.engine import Rewriter, text_blocks
from ncpost.gcode.numbers import MAX_DIGITS
from ncpost.gcode.plan import build_plan
from ncpost.profile import profile_from_dict

DIALECTS = ("fanuc", "sinumerik", "linuxcnc")
HEADER = {"fanuc": "(NCPOST PART=7)", "linuxcnc": "(NCPOST PART=7)",
          "sinumerik": "; NCPOST PART=7"}
PROFILES = {
    "fanuc": [{}, {}, {"diameter_mode": True}, {"no_decimal_point": "calculator"},
              {"startup_modes": "G18 G21 G90"}],
    "linuxcnc": [{}, {}, {"diameter_mode": True}, {"startup_modes": "G18 G21 G90 G7"}],
    "sinumerik": [{}, {}, {"diameter_mode": True}, {"startup_modes": "G18 G71 G90"}],
}
DIGITS = "0123456789"

# Each strategy is made once, here: made inside a draw, Hypothesis validated a new strategy
# object on every draw (11.5 of this module's 15.6 s went to generating the programs)
ONE_IN_20 = st.integers(0, 19)
DECIMALS = {limit: st.one_of(st.integers(0, 4), st.integers(5, 13), st.integers(0, limit))
            for limit in (MAX_DIGITS, MAX_DIGITS + 2)}
POINT_OR_NONE = st.sampled_from([".", ".", ".", ""])
SIGN = st.sampled_from(["", "", "-", "+"])
LETTER = st.sampled_from("Xx")
SINUMERIK_FORM = st.sampled_from(["{}", "{}", "{}", "=AC({})", "=ac({})", "=IC({})", "={}"])
SPACE = st.sampled_from(["", "", " ", "\t"])
MODES = st.sampled_from(["G90 G18 ", "G90 G18 ", ""])
LINE_COUNT = st.integers(1, 30)
KIND = st.sampled_from(["move"] * 8 + ["g91", "g90", "comment", "m"])
CODE = st.sampled_from(["", "G1 ", "G01 ", "G0 ", "g1 "])
M_LINE = st.sampled_from(["M8", "S1000 M3", "F100."])
EOL = st.sampled_from(["\n", "\r\n"])
DIALECT = st.sampled_from(DIALECTS)
PROFILE = {dialect: st.sampled_from(nc) for dialect, nc in PROFILES.items()}


def digits(count: int) -> st.SearchStrategy[str]:
    return st.text(DIGITS, min_size=count, max_size=count)  # cached by Hypothesis (hashable)


@st.composite
def numbers(draw: st.DrawFn, dialect: str) -> str:
    """A number as a programmer may write it: up to the reader's limit, now and then past it."""
    limit = MAX_DIGITS + 2 if draw(ONE_IN_20) == 0 else MAX_DIGITS
    decimals = draw(DECIMALS[limit])
    whole = draw(st.integers(0 if decimals else 1, max(0 if decimals else 1,
                                                        min(6, limit - decimals))))
    whole_digits = draw(digits(whole))  # 0-padding too
    fraction = draw(digits(decimals))
    # `10.` or `10`: FANUC refuses the second unless the profile says how it reads
    point = "." if decimals else draw(POINT_OR_NONE)
    sign = draw(SIGN)
    return f"{sign}{whole_digits}{point}{fraction}"


NUMBERS = {dialect: numbers(dialect) for dialect in DIALECTS}


@st.composite
def x_words(draw: st.DrawFn, dialect: str) -> str:
    value = draw(NUMBERS[dialect])
    letter = "X" if dialect == "fanuc" else draw(LETTER)
    if dialect == "sinumerik":
        return letter + draw(SINUMERIK_FORM).format(value)
    return letter + draw(SPACE) + value


X_WORDS = {dialect: x_words(dialect) for dialect in DIALECTS}


@st.composite
def programs(draw: st.DrawFn, dialect: str) -> str:
    """An absolute start (or one that relies on the start-up modes), then moves, G90/G91
    sections, comments, M codes."""
    comment = "; c" if dialect == "sinumerik" else "(c)"
    x_word = X_WORDS[dialect]
    lines = [f"{draw(MODES)}G0 X{draw(NUMBERS[dialect]).lstrip('+-') or '1.'} Z1."]
    for _ in range(draw(LINE_COUNT)):
        kind = draw(KIND)
        if kind == "move":
            code = draw(CODE)
            if dialect == "fanuc":
                code = code.upper()
            line = f"{code}{draw(x_word)} Z1.5"
            if draw(st.booleans()):
                line += " " + comment
        elif kind == "g91":
            line = f"G91 G1 {draw(x_word)}"
        elif kind == "g90":
            line = f"G90 G0 {draw(x_word)}"
        elif kind == "comment":
            line = comment
        else:
            line = draw(M_LINE)
        lines.append(line)
    lines.append("M30")
    eol = draw(EOL)
    return eol.join(lines) + eol


PROGRAMS = {dialect: programs(dialect) for dialect in DIALECTS}


@st.composite
def cases(draw: st.DrawFn) -> tuple[str, dict, str]:
    dialect = draw(DIALECT)
    return dialect, draw(PROFILE[dialect]), draw(PROGRAMS[dialect])


offsets = st.one_of(
    st.decimals(min_value="-0.05", max_value="0.05", places=4),
    st.decimals(min_value="-0.002", max_value="0.002", places=6),
    st.decimals(min_value="-0.00002", max_value="0.00002", places=11),
    st.sampled_from([Decimal("0.0037"), Decimal("1.5"), Decimal("-20")]),
)


def profile(dialect: str, nc: dict):
    return profile_from_dict({"nc": {"dialect": dialect, **nc}})


def outcome(master: str, offset: Decimal, prof, *, fast: bool, block: int = 0) -> str:
    header = HEADER[prof.nc.dialect]
    try:
        if block:
            handle = io.StringIO(master, newline="")
            rewriter = Rewriter(handle, offset, prof, source="m", header=header, fast=fast)
            return "".join(rewriter.pieces(text_blocks(handle, block)))
        lines = master.splitlines(keepends=True)
        return "".join(Rewriter(lines, offset, prof, source="m", header=header,
                                fast=fast).pieces())
    except BadInput as exc:
        return "refused: " + exc.one_line()


def rendered(master: str, offset: Decimal, prof) -> str | None:
    plan = build_plan(master.encode(ENCODING, ERRORS), prof, source="m")
    if plan is None:
        return None
    try:
        return plan.render(offset, HEADER[prof.nc.dialect]).decode(ENCODING, ERRORS)
    except BadInput as exc:
        return "refused: " + exc.one_line()


SETTINGS = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.slow
@SETTINGS
@example(("fanuc", {}, "G90 G18 G0 X1. Z1.\nG1 X0.0000000001 Z1.5\nM30\n"), Decimal("0.0037"))
@example(("linuxcnc", {}, "G90 G18 G0 X1. Z1.\nG1 x0.8932764222 Z1.5\nM30\n"),
         Decimal("0.0037"))
@example(("sinumerik", {}, "G90 G18 G0 X1. Z1.\nG1 X=AC(.12345678901) Z1.5\nM30\n"),
         Decimal("0.0037"))
@given(cases(), offsets)
def test_every_path_gives_the_line_by_line_bytes(case, offset: Decimal) -> None:
    dialect, nc, master = case
    prof = profile(dialect, nc)
    slow = outcome(master, offset, prof, fast=False)
    assert outcome(master, offset, prof, fast=True) == slow
    for block in (7, 1 << 17):
        assert outcome(master, offset, prof, fast=True, block=block) == slow
    plan = rendered(master, offset, prof)
    if plan is None:  # only values too long for a plan stream instead
        assert any(len(word) > 40 for word in master.split())
    else:
        assert plan == slow
    if not slow.startswith("refused"):
        # the line-by-line values are the exact sums: the shift reads back from the texts
        body = slow.replace(HEADER[dialect] + ("\r\n" if "\r\n" in master else "\n"), "", 1)
        assert measure_shift(master, body, prof) == offset


def test_values_past_the_reader_limit_are_refused_in_one_line() -> None:
    for dialect in DIALECTS:
        value = "0." + "1" * (MAX_DIGITS - 1)
        fits = f"G90 G18 G0 X1. Z1.\nG1 X{value} Z1.5\nM30\n"
        assert outcome(fits, Decimal("0.0037"), profile(dialect, {}), fast=True) == (
            f"{HEADER[dialect]}\nG90 G18 G0 X1.0037 Z1.\nG1 X0.1148{'1' * (MAX_DIGITS - 5)} "
            "Z1.5\nM30\n")
        longer = fits.replace(value, value + "1")
        assert outcome(longer, Decimal("0.0037"), profile(dialect, {}), fast=True) == (
            f"refused: m:2: X0.11111111111111...: more than {MAX_DIGITS} digits, beyond what "
            "ncpost reads exactly")

"""Generated programs for the G-code property tests: every shape the readers accept (decimals
counts, spacing, signs, comments, mode changes), per dialect, and SINUMERIK X=AC/X=IC blocks."""

from __future__ import annotations

import re
from decimal import Decimal

from hypothesis import strategies as st

COMMENTS = {"fanuc": ["(C)", "(FEED 0.02)", "(\u00d8 350)"],
            "sinumerik": ["; c", ";G1 X9 note", "; Schleifen \u00fc \u2713"],
            "linuxcnc": ["(c)", "; x1 g2", "(\u2713 \udcff)"]}

# Each strategy is made once, here: made inside a draw, Hypothesis validated a new strategy
# object on every draw, most of the generation's time (test_gcode_plan: 7.3 s of 11.8 s)
UNITS = st.integers(min_value=-200000, max_value=200000)
PLACES = st.sampled_from([4, 4, 4, 3, 1, 0])
ONE_IN_10 = st.integers(0, 9)
ONE_IN_5 = st.integers(0, 4)
EOL = st.sampled_from(["\n", "\r\n"])
LINE_COUNT = st.integers(1, 40)
KIND = st.sampled_from(["move"] * 6 + ["mode", "machine", "dwell", "comment", "other"])
CODE = st.sampled_from(["", "G1 ", "G01 ", "G0 "])
SPACE = st.sampled_from([" ", "  ", "\t"])
COMMENT = {dialect: st.sampled_from(texts) for dialect, texts in COMMENTS.items()}
OTHER = st.sampled_from(["M8", "S1000 M3", "F100.", "T1"])


@st.composite
def values(draw: st.DrawFn, dialect: str, places: int | None = None) -> str:
    units = draw(UNITS)
    decimals = places if places is not None else draw(PLACES)
    text = format(Decimal(units).scaleb(-4).quantize(Decimal(1).scaleb(-decimals)), "f")
    if "." not in text and dialect == "fanuc":
        text += "."
    if places is None and draw(ONE_IN_10) == 0 and re.match(r"0\.\d", text):
        text = text[1:]  # .5 style
    return text


@st.composite
def programs(draw: st.DrawFn, dialect: str, places: int | None = None) -> str:
    """Plain runs mixed with mode changes, machine moves, dwells and comments."""
    eol = draw(EOL)
    x_values, z_values = values(dialect, places), values(dialect, 1)
    lines = [f"G90 G18 G0 X{draw(x_values)} Z1."]
    absolute = True
    number = 0
    for _ in range(draw(LINE_COUNT)):
        kind = draw(KIND)
        x = draw(x_values)
        if kind == "move":
            code = draw(CODE)
            space = draw(SPACE)
            line = f"{code}X{x}{space}Z{draw(z_values)}"
            if draw(st.booleans()):
                line += " " + draw(COMMENT[dialect])
        elif kind == "mode":
            absolute = not absolute
            line = "G90" if absolute else "G91"
            if absolute:
                line += f" G0 X{x}"  # back into the shifted frame
        elif kind == "machine" and absolute:
            machine = "G0 SUPA X300" if dialect == "sinumerik" else "G53 G0 X300."
            lines.append(machine.replace("X300.", "X300") if dialect == "linuxcnc" else machine)
            line = f"G0 X{x}"
        elif kind == "dwell":
            line = {"fanuc": "G4 X1.5", "sinumerik": "G4 F1.5", "linuxcnc": "G4 P1.5"}[dialect]
        elif kind == "comment":
            line = draw(COMMENT[dialect])
        else:
            line = draw(OTHER)
        if draw(ONE_IN_5) == 0:
            number += 10
            line = f"N{number} {line}"
        lines.append(line)
    lines.append("M30")
    return eol.join(lines) + eol


SINUMERIK_UNITS = st.integers(min_value=-300000, max_value=300000)


@st.composite
def sinumerik_value(draw: st.DrawFn) -> str:
    units = draw(SINUMERIK_UNITS)
    decimals = draw(PLACES)
    text = format(Decimal(units).scaleb(-4).quantize(Decimal(1).scaleb(-decimals)), "f")
    style = draw(ONE_IN_10)
    if style == 0 and re.match(r"0\.\d", text):
        text = text[1:]  # .5
    elif style == 1 and not text.startswith("-"):
        text = "+" + text
    return text


FORMS = ["X=AC({})", "x=ac({})", "X=Ac({})", "X=IC({})", "x=ic({})"]
SLOW_FORMS = ["X=AC( {} )", "X = AC({})", "X=DAC({})", "X=RAC({})", "X=RIC({})", "X={}"]
SINUMERIK_COMMENTS = ["; c", ";G1 X9 note", "; Schleifen \u00fc"]


def sinumerik_blocks() -> st.SearchStrategy[str]:
    """One block: X, X=AC/X=IC (fast-path forms) and spellings only the slow path takes, mode
    changes, machine moves, arcs (from an unshifted position: refused), comments, M codes."""
    x, z = sinumerik_value(), sinumerik_value()
    code = st.sampled_from(["", "G1 ", "G01 ", "G0 "])
    form = st.builds(
        "{}{} Z{}{}".format, code, st.builds(str.format, st.sampled_from(FORMS), x), z,
        st.sampled_from(["", "", *(" " + comment for comment in SINUMERIK_COMMENTS)]),
    )
    move = st.builds("{}X{} Z{}".format, code, x, z)
    return st.one_of(
        move, move, move, form, form, form, form, form,
        st.builds("{}{} Z{}".format, code, st.builds(str.format, st.sampled_from(SLOW_FORMS), x),
                  z),
        st.sampled_from(["G90", "G91"]),
        st.builds("{} X{}".format, st.sampled_from(["G90 G0", "G91 G1"]), x),
        st.builds("G91 X=AC({})".format, x),
        st.sampled_from(["DIAMON", "DIAMOF", "DIAM90"]),
        st.sampled_from(["G0 SUPA X300", "G153 G0 X300", "G53 X300 Z0"]),
        st.builds("{} {} Z{} I1 K0".format, st.sampled_from(["G2", "G3"]),
                  st.builds(str.format, st.sampled_from(["X{}", "X=AC({})", "X=IC({})"]), x), z),
        st.sampled_from([*SINUMERIK_COMMENTS, "M8", "S1000 M3", "F100", "G4 F1.5"]),
    )


SINUMERIK_FIRST = st.sampled_from(["G90 G18 G0 X20 Z1", "G91 G18 G0 X1 Z1",
                                   "G90 G18 DIAMON G0 X40 Z1", "G90 G18 G0 X=AC(20) Z1"])
SINUMERIK_BODY = st.lists(st.tuples(st.integers(0, 3), sinumerik_blocks()), min_size=10,
                          max_size=60)


@st.composite
def sinumerik_programs(draw: st.DrawFn) -> str:
    """G90 and G91 sections with X, X=AC and X=IC mixed, diameter modes among them (DIAM90
    under G91 refuses X=AC); some blocks numbered; LF or CR LF."""
    first = draw(SINUMERIK_FIRST)
    body = draw(SINUMERIK_BODY)
    numbered = [line if label else f"N{10 * i} {line}" for i, (label, line) in enumerate(body)]
    eol = draw(EOL)
    return eol.join([first, *numbered, "M30"]) + eol

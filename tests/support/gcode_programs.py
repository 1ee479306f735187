"""Generated programs for the G-code property tests: every shape the readers accept (decimals
counts, spacing, signs, comments, mode changes), per dialect, and SINUMERIK X=AC/X=IC blocks."""

from __future__ import annotations

import re
from decimal import Decimal

from hypothesis import strategies as st

COMMENTS = {"fanuc": ["(C)", "(FEED 0.02)", "(\u00d8 350)"],
            "sinumerik": ["; c", ";G1 X9 note", "; Schleifen \u00fc \u2713"],
            "linuxcnc": ["(c)", "; x1 g2", "(\u2713 \udcff)"]}


@st.composite
def values(draw: st.DrawFn, dialect: str, places: int | None = None) -> str:
    units = draw(st.integers(min_value=-200000, max_value=200000))
    decimals = places if places is not None else draw(st.sampled_from([4, 4, 4, 3, 1, 0]))
    text = format(Decimal(units).scaleb(-4).quantize(Decimal(1).scaleb(-decimals)), "f")
    if "." not in text and dialect == "fanuc":
        text += "."
    if places is None and draw(st.integers(0, 9)) == 0 and re.match(r"0\.\d", text):
        text = text[1:]  # .5 style
    return text


@st.composite
def programs(draw: st.DrawFn, dialect: str, places: int | None = None) -> str:
    """Plain runs mixed with mode changes, machine moves, dwells and comments."""
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    lines = [f"G90 G18 G0 X{draw(values(dialect, places))} Z1."]
    absolute = True
    number = 0
    for _ in range(draw(st.integers(1, 40))):
        kind = draw(st.sampled_from(["move"] * 6 + ["mode", "machine", "dwell", "comment",
                                                    "other"]))
        x = draw(values(dialect, places))
        if kind == "move":
            code = draw(st.sampled_from(["", "G1 ", "G01 ", "G0 "]))
            space = draw(st.sampled_from([" ", "  ", "\t"]))
            line = f"{code}X{x}{space}Z{draw(values(dialect, 1))}"
            if draw(st.booleans()):
                line += " " + draw(st.sampled_from(COMMENTS[dialect]))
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
            line = draw(st.sampled_from(COMMENTS[dialect]))
        else:
            line = draw(st.sampled_from(["M8", "S1000 M3", "F100.", "T1"]))
        if draw(st.integers(0, 4)) == 0:
            number += 10
            line = f"N{number} {line}"
        lines.append(line)
    lines.append("M30")
    return eol.join(lines) + eol


@st.composite
def sinumerik_value(draw: st.DrawFn) -> str:
    units = draw(st.integers(min_value=-300000, max_value=300000))
    decimals = draw(st.sampled_from([4, 4, 4, 3, 1, 0]))
    text = format(Decimal(units).scaleb(-4).quantize(Decimal(1).scaleb(-decimals)), "f")
    style = draw(st.integers(0, 9))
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


@st.composite
def sinumerik_programs(draw: st.DrawFn) -> str:
    """G90 and G91 sections with X, X=AC and X=IC mixed, diameter modes among them (DIAM90
    under G91 refuses X=AC); some blocks numbered; LF or CR LF."""
    first = draw(st.sampled_from(["G90 G18 G0 X20 Z1", "G91 G18 G0 X1 Z1",
                                  "G90 G18 DIAMON G0 X40 Z1", "G90 G18 G0 X=AC(20) Z1"]))
    body = draw(st.lists(st.tuples(st.integers(0, 3), sinumerik_blocks()), min_size=10,
                         max_size=60))
    numbered = [line if label else f"N{10 * i} {line}" for i, (label, line) in enumerate(body)]
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    return eol.join([first, *numbered, "M30"]) + eol

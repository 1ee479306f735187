"""ISO 6983 code is ASCII: a non-ASCII letter or digit in a block (an Arabic-Indic or
full-width digit, an accented letter) is refused on every path of the rewriter, naming the line
and the character, never read as a digit (it was: `X١.0` written back as `X1.001`) nor a
crash (`X１.0`: AttributeError, exit 1); in a comment it is kept byte for byte."""

from __future__ import annotations

import io
from decimal import Decimal

import pytest

from ncpost.errors import BadInput
from ncpost.gcode import ENCODING, ERRORS
from ncpost.gcode.engine import Rewriter, text_blocks
from ncpost.gcode.plan import build_plan
from ncpost.profile import profile_from_dict

START = {"fanuc": "%\nO1\nG90 G21 G18\n", "linuxcnc": "%\nG90 G21 G18\n",
         "sinumerik": "G90 G71 G18\n"}
END = {"fanuc": "M30\n%\n", "linuxcnc": "M2\n%\n", "sinumerik": "M30\n"}
COMMENT = {"fanuc": "({})", "linuxcnc": "({})", "sinumerik": "; {}"}
HEADER = {"fanuc": "(NCPOST PART=7)", "linuxcnc": "(NCPOST PART=7)",
          "sinumerik": "; NCPOST PART=7"}
STRANGE = ["\u0661", "\uff11", "\u00b2", "\u0969"]  # Arabic-Indic 1, full-width 1, ², Devanagari 3
OFFSET = Decimal("0.001")


def paths(master: str, dialect: str) -> list[str]:
    """What each path of the rewriter makes of `master`: line by line, bulk (two block sizes),
    the service's plan; a refusal as its one line."""
    prof = profile_from_dict({"nc": {"dialect": dialect}})
    found = []
    for fast, block in ((False, 0), (True, 0), (True, 7), (True, 1 << 17)):
        handle = io.StringIO(master, newline="")
        try:
            rewriter = Rewriter(handle if block else master.splitlines(keepends=True), OFFSET,
                                prof, source="m", header=HEADER[dialect], fast=fast)
            found.append("".join(rewriter.pieces(text_blocks(handle, block)) if block
                                 else rewriter.pieces()))
        except BadInput as exc:
            found.append("refused: " + exc.one_line())
    try:
        plan = build_plan(master.encode(ENCODING, ERRORS), prof, source="m")
        if plan is not None:
            found.append(plan.render(OFFSET, HEADER[dialect]).decode(ENCODING, ERRORS))
    except BadInput as exc:
        found.append("refused: " + exc.one_line())
    return found


@pytest.mark.parametrize("dialect", sorted(START))
@pytest.mark.parametrize("char", STRANGE)
@pytest.mark.parametrize("where", ["digit", "after"])
def test_a_non_ascii_digit_in_a_block_is_refused_on_every_path(dialect, char, where):
    word = f"X{char}.0" if where == "digit" else f"X1.{char}"
    master = START[dialect] + "G1 X2.0 F1.\n" + f"G1 {word} Z1.\n" + END[dialect]
    line = master.count("\n", 0, master.index(word)) + 1
    for result in paths(master, dialect):
        assert result.startswith(f"refused: m:{line}: "), (dialect, word, result)


@pytest.mark.parametrize("dialect", sorted(START))
@pytest.mark.parametrize("char", ["é", "Ä", "ß"])
def test_a_non_ascii_letter_in_a_block_is_refused_naming_it(dialect, char):
    master = START[dialect] + f"G1 X2.0 {char}1. F1.\n" + END[dialect]
    line = master.count("\n", 0, master.index(char)) + 1
    for result in paths(master, dialect):
        assert result.startswith(f"refused: m:{line}: "), (dialect, result)
        assert char in result or "address" in result, result


@pytest.mark.parametrize("dialect", sorted(START))
def test_non_ascii_in_a_comment_is_kept(dialect):
    comment = COMMENT[dialect].format("35° é " + "".join(STRANGE))
    master = START[dialect] + f"G1 X2.0 F1. {comment}\n" + END[dialect]
    found = paths(master, dialect)
    assert len(found) == 5 and len(set(found)) == 1, found
    assert f"G1 X2.001 F1. {comment}\n" in found[0]


def test_a_byte_that_is_not_utf8_is_shown_as_its_byte():
    """docs/interface.md: a byte that is not UTF-8 reaches the terminal as \\xNN (it showed
    as the surrogate '\\udcff')."""
    master = (START["fanuc"].encode() + b"G1 X2.0 \xff\n" + END["fanuc"].encode()).decode(
        ENCODING, ERRORS)
    assert paths(master, "fanuc")[0] == "refused: m:4: unexpected character '\\xff'"

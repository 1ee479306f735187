"""Dialects register themselves; the profile checks `nc.dialect` against the registry; shared
G-code tables; the engine asks the dialect, not its name."""

from __future__ import annotations

from decimal import Decimal

import pytest

from ncpost.errors import BadInput
from ncpost.gcode import base, dialect_names, fanuc, linuxcnc, rewrite_lines, sinumerik
from ncpost.gcode.base import CORE_G_CODES, Dialect, handler_class, register
from ncpost.gcode.wordaddr import ISO_G_CODES
from ncpost.profile import profile_from_dict


@pytest.fixture
def fanuc_like(monkeypatch: pytest.MonkeyPatch) -> type[Dialect]:
    """A control that reads FANUC programs, known under its own name (in a registry copy, so
    no other test sees it)."""
    dialect_names()  # the shipped ones loaded first
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))

    class FanucTestControl(fanuc.Fanuc):
        name = "test-fanuc-like"

    return FanucTestControl


def test_a_new_dialect_registers_itself_and_the_profile_accepts_it(fanuc_like) -> None:
    assert set(dialect_names()) == {"fanuc", "linuxcnc", "sinumerik", "test-fanuc-like"}
    assert handler_class("test-fanuc-like") is fanuc_like
    prof = profile_from_dict({"nc": {"dialect": "test-fanuc-like", "strategy": "work-shift"}})
    out = "".join(rewrite_lines(["G90 G0 X10.\n", "M30\n"], Decimal(1), prof))
    # the work-shift line carries a decimal point because the dialect says so, not its name
    assert out == "G90 G52 X1.\nG90 G0 X10.\nG90 G52 X0.\nM30\n"


def test_an_unknown_dialect_is_one_line_naming_the_known_ones() -> None:
    with pytest.raises(BadInput) as info:
        profile_from_dict({"nc": {"dialect": "heidenhain"}}, source="m.toml")
    line = info.value.one_line()
    assert "\n" not in line
    assert "nc.dialect" in line and "'heidenhain'" in line
    assert "known: fanuc, linuxcnc, sinumerik" in line


def test_a_name_taken_by_another_dialect_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))

    class Other(Dialect):
        pass

    Other.name = "fanuc"
    with pytest.raises(ValueError, match="registered twice"):
        register(Other)


def test_dialect_tables_start_from_the_shared_ones() -> None:
    for code, entry in ISO_G_CODES.items():
        assert fanuc.G_CODES[code] == entry
        assert linuxcnc.G_CODES[code] == entry
    for code, entry in CORE_G_CODES.items():
        assert sinumerik.G_CODES[code] == entry
    assert "20" not in sinumerik.G_CODES  # the ISO codes are not SINUMERIK's


@pytest.mark.parametrize(
    ("dialect", "program", "expected"),
    [
        ("linuxcnc", "%_N_INSERT_MPF\n;$PATH=/_N_MPF_DIR\nG90 G0 X1\nM30\n",
         "p:1: unexpected character '%'; the profile expects linuxcnc (nc.dialect), but this "
         "line looks like sinumerik"),
        ("fanuc", "%_N_INSERT_MPF\nG90 G0 X1\nM30\n",
         "p:1: unexpected character '%'; the profile expects fanuc (nc.dialect), but this line "
         "looks like sinumerik"),
        ("sinumerik", "%\nO1200 (INSERT)\nG90 G0 X1.\nM30\n%\n",
         "p:1: unexpected character '%'; the profile expects sinumerik (nc.dialect), but this "
         "line looks like fanuc or linuxcnc"),
        ("linuxcnc", "O1200 (INSERT)\nG90 G0 X1.\nM30\n",
         "p:1: O1200 without a known keyword (sub, call, if, ...); the profile expects linuxcnc "
         "(nc.dialect), but this line looks like fanuc"),
        ("fanuc", "o<cut> sub\nG90 G0 X1\no<cut> endsub\nM2\n",
         "p:1: lower-case address 'o' (not ISO code); the profile expects fanuc (nc.dialect), "
         "but this line looks like linuxcnc"),
        ("fanuc", "G90 G18 G0 X1. Z1.\nG91.1\nM30\n",
         "p:2: G91.1: G-code not supported (not known to be safe); the profile expects fanuc "
         "(nc.dialect), but this line looks like linuxcnc"),
        ("fanuc", "G90 G18 G0 X1. Z1.\nG1 X=AC(2) Z1\nM30\n",
         "p:2: address X without a value; the profile expects fanuc (nc.dialect), but this line "
         "looks like sinumerik"),
        # a line of the expected dialect's own kind says nothing more
        ("fanuc", "%\nO1\nG90 G0 X1.\nG68 X0. Y0. R30.\nM30\n",
         "p:4: G68: coordinate rotation mixes X with another axis"),
    ],
)
def test_wrong_dialect_refusals_say_what_the_program_looks_like(dialect: str, program: str,
                                                                 expected: str) -> None:
    prof = profile_from_dict({"nc": {"dialect": dialect}})
    with pytest.raises(BadInput) as info:
        list(rewrite_lines(program.splitlines(keepends=True), Decimal("0.004"), prof,
                           source="p"))
    assert info.value.one_line() == expected

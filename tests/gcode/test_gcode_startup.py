"""`nc.startup_modes`: the control's power-up modes, so an X before the program's own G90/G91
or unit code is read exactly; without it such an X is refused."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from support.gcode import assert_shifted, canonical

from ncpost.errors import BadInput
from ncpost.gcode import rewrite_lines
from ncpost.profile import profile_from_dict


def rewrite(text: str, dialect: str = "linuxcnc", offset: str = "0.004", unit: str = "mm",
            **nc: object) -> str:
    profile = profile_from_dict({"nc": {"dialect": dialect, **nc}, "process": {"unit": unit}})
    return "".join(rewrite_lines(text.splitlines(keepends=True), Decimal(offset), profile,
                                 source="p.ngc"))


def refusal(text: str, **kwargs: object) -> str:
    with pytest.raises(BadInput) as info:
        rewrite(text, **kwargs)
    return info.value.one_line()


LINUXCNC_STARTUP = "G17 G21 G40 G49 G64 P0.001 G80 G90 G94 G97 G98"


def test_x_before_g90_is_read_in_the_stated_start_up_mode() -> None:
    program = "G18 G0 X10 Z1\nG1 X9.5 F100\nG91 X-0.5\nM2\n"
    assert refusal(program).startswith("p.ngc:1: X before the program sets the distance mode")
    assert "nc.startup_modes" in refusal(program)
    assert rewrite(program, startup_modes=LINUXCNC_STARTUP) == (
        "G18 G0 X10.004 Z1\nG1 X9.504 F100\nG91 X-0.5\nM2\n")
    # a control that starts in G91: the same words are increments and stay
    assert rewrite("G0 X10 Z1\nG90 X5\nM2\n", startup_modes="G91 G21") == (
        "G0 X10 Z1\nG90 X5.004\nM2\n")


def test_x_before_the_programs_unit_code_needs_the_start_up_unit() -> None:
    program = "G90 G0 X10 Z1\nG21\nG1 X9.5 F100\nM2\n"
    assert refusal(program) == (
        "p.ngc:2: G21 sets the unit after line 1 shifted an X in the unit the control starts "
        "in, which ncpost does not know (state the control's power-up modes in "
        "nc.startup_modes)")
    assert rewrite(program, startup_modes="G21") == "G90 G0 X10.004 Z1\nG21\nG1 X9.504 F100\nM2\n"
    # started in inch, the first X is in inch: refused, and so is a program that never says G21
    assert refusal(program, startup_modes="G20").startswith(
        "p.ngc:1: X before the program sets its unit: the control starts in inch "
        "(nc.startup_modes), the profile's unit is mm")
    assert refusal("G90 G0 X10 Z1\nM2\n", startup_modes="G20 G90").startswith("p.ngc:1: ")
    # set first, then the X: fine whatever the start-up unit; incremental X before: fine too
    assert rewrite("G20 G90 G0 X1 Z1\nM2\n", startup_modes="G21", unit="inch") == (
        "G20 G90 G0 X1.004 Z1\nM2\n")
    assert rewrite("G91 G0 X1\nG21 G90 X2\nM2\n") == "G91 G0 X1\nG21 G90 X2.004\nM2\n"


def test_x_before_the_unit_on_the_bulk_path_too() -> None:
    plain = "G90 G0 X10 Z1\n" + "G1 X9.5 Z1\n" * 5000 + "G21\nM2\n"
    assert refusal(plain).startswith("p.ngc:5002: G21 sets the unit after line 1 ")
    many = "G90\n" + "G1 X9.5 Z1\n" * 5000 + "M2\n"  # never sets its unit
    assert refusal(many, startup_modes="G20 G90").startswith("p.ngc:2: X before the program sets")


def test_start_up_modes_per_dialect() -> None:
    fanuc = "%\nO1\nG0 X10. Z1.\nM30\n%\n"
    assert rewrite(fanuc, "fanuc", startup_modes="G18 G21 G90 G40 G80") == (
        "%\nO1\nG0 X10.004 Z1.\nM30\n%\n")
    sinumerik = "G0 X20 Z1\nX=IC(1)\nM30\n"
    assert rewrite(sinumerik, "sinumerik", startup_modes="G90 G71 DIAMON G18") == (
        "G0 X20.008 Z1\nX=IC(1)\nM30\n")
    lathe = "G0 X20 Z1\nM2\n"
    assert rewrite(lathe, startup_modes="G7 G90 G18") == "G0 X20.008 Z1\nM2\n"
    # work shift: FANUC's added G90 G52 line sets G90, right only where the control starts so
    work = {"dialect": "fanuc", "strategy": "work-shift"}
    assert rewrite(fanuc, **work, startup_modes="G90").startswith("%\nO1\nG90 G52 X0.004\n")
    assert "work-shift line ncpost adds sets G90" in refusal(fanuc, **work, startup_modes="G91")


@pytest.mark.parametrize(
    ("dialect", "value", "problem"),
    [
        ("linuxcnc", "G17 G92.1", "G92.1 is not a mode ncpost takes at start-up"),
        ("linuxcnc", "G0", "G0 is not a mode ncpost takes at start-up"),
        ("linuxcnc", "G90 G91", "G90 and G91 contradict each other"),
        ("linuxcnc", "G21 T1", "T1 is not a mode code"),
        ("linuxcnc", "G90 X1", "X1 is not a mode code"),
        ("linuxcnc", "G4 P1", "P1 is not a mode code"),
        ("linuxcnc", "", "names no mode code"),
        ("fanuc", "G7", "G7: G-code not supported"),
        ("fanuc", "M3", "M3 is not a mode code"),
        ("fanuc", "DIAMON", "unknown word DIAMON"),
        ("sinumerik", "G20", "G20: G-code not supported"),
        ("sinumerik", "TRANS", "TRANS is not a mode ncpost takes at start-up"),
        ("sinumerik", "DIAMON DIAMOF", "DIAMON and DIAMOF contradict each other"),
    ],
)
def test_bad_start_up_modes_are_one_line_naming_key_and_value(dialect: str, value: str,
                                                               problem: str) -> None:
    with pytest.raises(BadInput) as info:
        profile_from_dict({"nc": {"dialect": dialect, "startup_modes": value}}, source="m.toml")
    line = info.value.one_line()
    assert line.startswith(f"m.toml: key 'nc.startup_modes': {value!r}: ")
    assert problem in line and "\n" not in line


def test_start_up_radius_against_the_profiles_diameter_mode() -> None:
    with pytest.raises(BadInput, match="nc.diameter_mode is true"):
        profile_from_dict({"nc": {"dialect": "linuxcnc", "diameter_mode": True,
                                  "startup_modes": "G8 G90"}})


def test_rs274_with_the_start_up_code_agrees(rs274: str, tmp_path: Path) -> None:  # noqa: F811
    # rs274 runs RS274NGC_STARTUP_CODE only inside LinuxCNC's task, so the oracle gets it as
    # the program's first line, which is what the control does at power-up.
    startup = "G18 G21 G90 G8"
    master = ("G0 X10 Z1\nG1 X9.5 Z0 F100\nG2 X9 Z-0.5 I-0.5 K0\nG91 G1 X-0.5\nG90 X8.25\n"
              "G53 G0 X50\nM2\n")
    shifted = rewrite(master, offset="0.0037", startup_modes=startup)
    original = canonical(rs274, f"{startup}\n{master}", tmp_path, "master.ngc")
    rewritten = canonical(rs274, f"{startup}\n{shifted}", tmp_path, "shifted.ngc")
    assert_shifted(original, rewritten, [True] * 5 + [False], Decimal("0.0037"))

"""FANUC lathe cycles G70-G76 (nc.fanuc_cycles = "lathe"), program-number syntax, a UTF-8
byte-order mark, SINUMERIK G290 and G92 S: exact expected output written by hand."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from support.run import ROOT

from ncpost.errors import BadInput
from ncpost.gcode import header_comment, measure_shift, rewrite_file, rewrite_lines
from ncpost.gcode.plan import build_plan
from ncpost.profile import profile_from_dict

EDGE = ROOT / "sample_programs" / "edge"
LATHE = {"dialect": "fanuc", "fanuc_cycles": "lathe", "diameter_mode": True}


def profile(**nc: object):
    return profile_from_dict({"nc": nc})


def rewrite(text: str, offset: str = "0.004", header: str | None = None, **nc: object) -> str:
    return "".join(rewrite_lines(text.splitlines(keepends=True), Decimal(offset), profile(**nc),
                                 source="p.nc", header=header))


def refusal(text: str, **nc: object) -> str:
    with pytest.raises(BadInput) as info:
        rewrite(text, **nc)
    return info.value.one_line()


def test_the_lathe_cycle_sample_gives_the_hand_written_output(tmp_path: Path) -> None:
    out = tmp_path / "out.nc"
    master = EDGE / "fanuc_lathe_cycles.nc"
    rewrite_file(master, Decimal("0.0125"), profile(**LATHE), out)
    assert out.read_bytes() == (EDGE / "fanuc_lathe_cycles.expected+0.0125.nc").read_bytes()
    # the plan the service renders, and the shift read back from the texts, agree
    plan = build_plan(master.read_bytes(), profile(**LATHE), source=str(master))
    assert plan.render(Decimal("0.0125"), "(H)") == out.read_bytes().replace(
        b":1200 (LATHE CYCLES: G70-G76, DIAMETER PROGRAMMING)\n",
        b":1200 (LATHE CYCLES: G70-G76, DIAMETER PROGRAMMING)\n(H)\n")
    assert measure_shift(master.read_text(), out.read_text(), profile(**LATHE)) == Decimal(
        "0.0125")


def test_lathe_cycles_end_points_shift_and_amounts_do_not() -> None:
    # radius programming; G74-G76 X under G91 is an increment
    program = ("G90 G18 G0 X20. Z2.\nG74 R0.5\nG74 X10. Z-30. P2000 Q5000 F0.1\n"
               "G91 G75 X-5. Z-10. P3000 Q2000 F0.05\nG90 G76 X18.4 Z-20. R-0.5 P800 Q200 F1.5\n"
               "G76 U-1.6 W-20. P800 Q200 F1.5\nM30\n")
    assert rewrite(program, dialect="fanuc", fanuc_cycles="lathe") == (
        "G90 G18 G0 X20.004 Z2.\nG74 R0.5\nG74 X10.004 Z-30. P2000 Q5000 F0.1\n"
        "G91 G75 X-5. Z-10. P3000 Q2000 F0.05\nG90 G76 X18.404 Z-20. R-0.5 P800 Q200 F1.5\n"
        "G76 U-1.6 W-20. P800 Q200 F1.5\nM30\n")


@pytest.mark.parametrize(
    ("program", "nc", "problem"),
    [
        ("G90 G0 X20. Z2.\nG71 U1. R0.5\nM30\n", {"dialect": "fanuc"},
         "p.nc:2: G71: canned cycle whose meaning depends on the control type (lathe, grinder, "
         "mill); its X values are not shifted (nc.fanuc_cycles = \"lathe\" for a lathe's "
         "G70-G76)"),
        ("G90 G0 X20. Z2.\nG77 X10. Z-5. F0.1\nM30\n", LATHE, "p.nc:2: G77: canned cycle"),
        ("G90 G0 X20. Z2.\nG71 P10 Q20 X0.4 W0.1\nM30\n", LATHE,
         "p.nc:2: G71: X in a contour cycle's block (the finishing shape is in its blocks P..Q)"),
        ("G90 G53 G0 X300.\nG71 U1. R0.5\nM30\n", LATHE,
         "p.nc:2: G71 starts from a position reached by an unshifted move (program start, G53, "
         "G28): its passes would change shape when its X values move"),
        ("G76 X18.4 Z-20. P800 Q200 F1.5\nM30\n", {**LATHE, "startup_modes": "G90"},
         "p.nc:1: G76 starts from a position reached by an unshifted move"),
        ("G90 G0 X20. Z2.\nN10 G0 X10.\nN20 G1 Z-5.\nG70 P10 Q20\nG91 G0 X2.\nM30\n", LATHE,
         "p.nc:5: G91 changes the modal state after the G70 at line 4"),
    ],
)
def test_lathe_cycle_refusals(program: str, nc: dict, problem: str) -> None:
    assert refusal(program, **nc).startswith(problem)


def test_fanuc_cycles_is_for_fanuc_only() -> None:
    with pytest.raises(BadInput) as info:
        profile(dialect="linuxcnc", fanuc_cycles="lathe")
    assert info.value.one_line() == (
        "<profile>: key 'nc.fanuc_cycles': 'lathe' is for dialect fanuc only")


def test_fanuc_program_number_forms() -> None:
    header = header_comment("fanuc", 3, Decimal("0.008"), Decimal("0.004"), "smtilc")
    body = "G90 G0 X10.\nM30\n"
    for start in ("%\n:1200 (INSERT)\n", "%O1200(INSERT)\n", "%:1200\n", ":1200;\n"):
        assert rewrite(start + body, header=header, dialect="fanuc") == (
            f"{start}{header}\nG90 G0 X10.004\nM30\n")
    # a second program on the same tape, after the end, by `:` number: modes start unknown
    assert refusal("%\n:1\nG90 G0 X1.\nM30\n:2\nG0 X1.\nM30\n%\n", dialect="fanuc").startswith(
        "p.nc:6: X before the program sets the distance mode")
    assert refusal("%\n:1 G0 X1.\n", dialect="fanuc") == (
        "p.nc:2: program number O with other words on its line")


@pytest.mark.parametrize(
    ("dialect", "master", "shifted"),
    [
        ("fanuc", "\ufeff%\nO1\nG90 G0 X10.\nM30\n%\n", "\ufeff%\nO1\n{h}\nG90 G0 X10.004\n"
         "M30\n%\n"),
        ("fanuc", "\ufeffG90 G0 X10.\nM30\n", "\ufeff{h}\nG90 G0 X10.004\nM30\n"),
        ("linuxcnc", "\ufeffG90 G0 X10\nM2\n", "\ufeff{h}\nG90 G0 X10.004\nM2\n"),
        ("sinumerik", "\ufeff%_N_A_MPF\nG90 G0 X10\nM30\n",
         "\ufeff%_N_A_MPF\n{h}\nG90 G0 X10.004\nM30\n"),
    ],
)
def test_a_byte_order_mark_stays_first_and_is_not_read(dialect: str, master: str,
                                                       shifted: str) -> None:
    header = header_comment(dialect, 3, Decimal("0.008"), Decimal("0.004"), "smtilc")
    out = rewrite(master, header=header, dialect=dialect)
    assert out == shifted.format(h=header)
    assert rewrite(master, dialect=dialect) == shifted.replace("{h}\n", "")
    assert measure_shift(master, out, profile(dialect=dialect)) == Decimal("0.004")
    plan = build_plan(master.encode(), profile(dialect=dialect))
    assert plan.render(Decimal("0.004"), header) == out.encode()


def test_sinumerik_g290_and_g92_spindle_limit() -> None:
    program = "G290\nG90 G18 G0 X10 Z1\nG96 S200 LIMS=3000\nG92 S3000\nG1 X9\nM30\n"
    assert rewrite(program, dialect="sinumerik") == program.replace("X10", "X10.004").replace(
        "X9", "X9.004")
    for line, problem in [("G92 X5", "G4/G25/G26/G92: X in this block is not an end point"),
                          ("G92 X=5", "G4/G25/G26/G92: X in this block is not an end point"),
                          ("G291", "G291: ISO dialect mode")]:
        assert refusal(f"G90 G0 X10\n{line}\nM30\n", dialect="sinumerik").startswith(
            f"p.nc:2: {problem}")

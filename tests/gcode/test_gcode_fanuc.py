"""FANUC dialect: exact expected output, written by hand, for each construct the rewriter knows."""


import pytest
from support.gcode import dialect_helpers

from ncpost.errors import BadInput

rewrite, refused = dialect_helpers("fanuc", "t.nc")


def test_absolute_shifts_incremental_does_not_modal_across_lines() -> None:
    master = (
        "G90 G0 X20. Z5.\n"
        "G1 X10.5 F100.\n"
        "Z-3.\n"
        "G91 X-0.5\n"
        "X-.5 Z1.\n"
        "G90 X9.25\n"
        "M30\n"
    )
    assert rewrite(master) == (
        "G90 G0 X20.004 Z5.\n"
        "G1 X10.504 F100.\n"
        "Z-3.\n"
        "G91 X-0.5\n"
        "X-.5 Z1.\n"
        "G90 X9.254\n"
        "M30\n"
    )


def test_distance_mode_applies_to_its_whole_block() -> None:
    assert rewrite("G90 G0 X1.\nX2. G91\nX3. G90\n") == "G90 G0 X1.004\nX2. G91\nX3.004 G90\n"


def test_x_before_the_distance_mode_is_refused() -> None:
    refused("G0 X20.\n", r"before the program sets the distance mode", line=1)


def test_machine_coordinates_never_shift() -> None:
    master = "G90 G53 G0 X300.\nG0 X20.\nG53 X300.\nG0 X20.\n"
    assert rewrite(master) == "G90 G53 G0 X300.\nG0 X20.004\nG53 X300.\nG0 X20.004\n"


def test_arc_end_point_shifts_centre_and_radius_do_not() -> None:
    master = "G90 G18 G0 X10. Z0.\nG2 X12. Z-1. I1. K0.\nG3 X10. Z-2. R1.\n"
    assert rewrite(master) == (
        "G90 G18 G0 X10.004 Z0.\nG2 X12.004 Z-1. I1. K0.\nG3 X10.004 Z-2. R1.\n"
    )


def test_an_arc_from_an_unshifted_position_is_refused() -> None:
    refused("G90 G18 G53 G0 X10.\nG2 X12. Z-1. I1. K0.\n", r"arc from a position", line=2)
    refused("G90 G18\nG2 X12. Z-1. I1. K0.\n", r"arc from a position", line=2)


def test_dwell_x_is_a_time() -> None:
    assert rewrite("G90 G0 X5.\nG4 X3.\n") == "G90 G0 X5.004\nG4 X3.\n"


def test_diameter_profile_moves_x_by_twice_the_shift() -> None:
    master = "G90 G0 X40.\nG1 X30.25\nG91 X-1.\n"
    assert rewrite(master, diameter_mode=True) == "G90 G0 X40.008\nG1 X30.258\nG91 X-1.\n"


@pytest.mark.parametrize(
    "word", ["G28 X0.", "G30 X10.", "G92 X10.", "G52 X1.", "G10 L2 P1 X5.", "G27 X0.",
             "G50 X100."],
)
def test_offset_words_are_refused(word: str) -> None:
    refused(f"G90 G0 X5.\n{word}\n", r"offset or reference point", line=2)


def test_offset_words_pass_untouched_when_the_profile_says() -> None:
    master = "G90 G0 X5.\nG28 U0. X0.\nG52 X1.\nG10 L2 P1 X5.\nG0 X5.\n"
    assert rewrite(master, offset_words="pass") == (
        "G90 G0 X5.004\nG28 U0. X0.\nG52 X1.\nG10 L2 P1 X5.\nG0 X5.004\n"
    )


def test_g92_after_a_shifted_move_is_refused_even_when_passing() -> None:
    assert rewrite("G92 X100.\nG90 G0 X20.\n", offset_words="pass") == (
        "G92 X100.\nG90 G0 X20.004\n"
    )
    refused("G90 G0 X20.\nG92 X100.\n", r"relative to the current axis position",
            line=2, offset_words="pass")


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("G68 X0. Y0. R30.", "rotation"),
        ("G51.1 X0.", "mirror"),
        ("G51 X0. Y0. P2000", "scaling"),
        ("G16", "polar"),
        ("G12.1", "polar"),
        ("G7.1 C10.", "cylindrical"),
        ("G71 U1. R0.5", "canned cycle"),
        ("G05 P10000", "not supported"),
        ("G20", "inch"),
        ("M98 P1000", "called program"),
        ("G65 P9000 X10.", "called program"),
        ("X#100", "variable or expression"),
        ("X[#1+2.]", "variable or expression"),
        ("X10", "no decimal point"),
        ("X1. X2.", "two X words"),
        ("x10.", "lower-case"),
        ("G1 X10.5.3", "malformed number"),
        ("G1 X1 0.", "spaces inside a number"),
        ("(UNCLOSED", "not closed"),
        ("G1 X1. ;Y2.", "after ';'"),
        ("#5221=10.", "offset"),
        ("O1234 G90", "program number"),
        ("G1 X1. $", "unexpected character"),
    ],
)
def test_unsupported_constructs_are_refused_naming_the_line(line: str, match: str) -> None:
    refused(f"G90 G0 X5.\n{line}\n", match, line=2)


def test_variable_x_is_fine_where_it_would_not_be_shifted() -> None:
    master = "G90 G0 X5.\nG91 X#100\nG90 G53 X#101\n"
    assert rewrite(master) == "G90 G0 X5.004\nG91 X#100\nG90 G53 X#101\n"


def test_canned_cycles_shift_hole_positions_but_not_in_the_yz_plane() -> None:
    master = "G90 G17 G0 X0. Y0.\nG81 X10. Y5. Z-2. R1. F50.\nX20.\nG80\n"
    assert rewrite(master) == "G90 G17 G0 X0.004 Y0.\nG81 X10.004 Y5. Z-2. R1. F50.\nX20.004\nG80\n"
    refused("G90 G19 G0 X0.\nG81 Y5. X-2. R1.\n", r"YZ plane", line=2)
    refused("G90 G0 X0.\nG81 X10. Z-2. R1.\n", r"before the plane is set", line=2)


def test_no_decimal_point_when_the_profile_says_how_the_control_reads_it() -> None:
    master = "G90 G0 X10\nX12.5\n"
    assert rewrite(master, no_decimal_point="calculator") == "G90 G0 X10.004\nX12.504\n"
    assert rewrite(master, no_decimal_point="increments") == "G90 G0 X14\nX12.504\n"
    assert rewrite("G90 G0 X-0010\n", no_decimal_point="increments", increment=0.0005) == (
        "G90 G0 X-0002\n"
    )
    refused("G90 G0 X10\n", r"not a whole number of increments", line=1,
            no_decimal_point="increments", increment=0.003)


def test_formatting_is_kept() -> None:
    master = (
        "%\r\n"
        "O0042 (STYLE TEST)\r\n"
        "N0010 G90 G00 X010.000 Z5.(APPROACH, lower case ok)\r\n"
        "/N0020 G01 X+.5  F0.1 (BLOCK DELETE)\r\n"
        "N0030   X-05.0000   \r\n"
        "N0040 G01X9.Z1.\r\n"
        "N0050 M30 ;\r\n"
        "%\r\n"
    )
    assert rewrite(master, "-0.0125") == (
        "%\r\n"
        "O0042 (STYLE TEST)\r\n"
        "N0010 G90 G00 X009.9875 Z5.(APPROACH, lower case ok)\r\n"
        "/N0020 G01 X+.4875  F0.1 (BLOCK DELETE)\r\n"
        "N0030   X-05.0125   \r\n"
        "N0040 G01X8.9875Z1.\r\n"
        "N0050 M30 ;\r\n"
        "%\r\n"
    )
    assert rewrite(master, "0") == master


def test_header_goes_after_the_tape_start_and_program_number() -> None:
    master = "%\r\nO1234 (INSERT)\r\nG90 G0 X1.\r\nM30\r\n%\r\n"
    assert rewrite(master, header="(NCPOST PART=2 COM=0 OFFSET=0 LAW=none)") == (
        "%\r\nO1234 (INSERT)\r\n(NCPOST PART=2 COM=0 OFFSET=0 LAW=none)\r\nG90 G0 X1.004\r\n"
        "M30\r\n%\r\n"
    )
    assert rewrite("G90 G0 X1.\n", header="(H)") == "(H)\nG90 G0 X1.004\n"


def test_control_flow_needs_constant_modes() -> None:
    loop = "G90 G0 X5.\n#1=0\nWHILE[#1LT3]DO1\nG1 X4.\n#1=#1+1\nEND1\nM30\n"
    assert rewrite(loop) == loop.replace("X5.", "X5.004").replace("X4.", "X4.004")
    refused("G90 G0 X5.\nN10 G91 X-1.\nIF[#1LT3]GOTO10\n", r"modes change after", line=3)
    refused("G90 G0 X5.\nGOTO20\nN20 G91 X-1.\n", r"changes the modal state after", line=3)


def test_macro_statements_pass_through() -> None:
    master = "#100=1.5\nG90 G0 X5.\nIF[#100GT1.]THEN#101=2\nDPRNT[X#100]\n"
    assert rewrite(master) == master.replace("X5.", "X5.004")


def test_programs_in_one_tape_start_with_unknown_modes() -> None:
    tape = "%\nO1000\nG90 G0 X1.\nM30\nO2000\nX2.\nM99\n%\n"
    refused(tape, r"before the program sets the distance mode", line=6)


def test_a_program_without_any_shiftable_x_is_refused() -> None:
    with pytest.raises(BadInput, match="would not be compensated"):
        rewrite("G91 G0 X-1.\nG90 G53 X100.\nZ5.\nM30\n")


def test_work_shift_strategy_adds_g52_and_cancels_it() -> None:
    master = "%\nO1234\nG90 G0 X#500 Z5.\nM98 P2000\nM30\n%\n"
    assert rewrite(master, "-0.0016", strategy="work-shift", header="(H)") == (
        "%\nO1234\n(H)\nG90 G52 X-0.0016\nG90 G0 X#500 Z5.\nM98 P2000\nG90 G52 X0.\nM30\n%\n"
    )
    assert rewrite("G90\nG0 X1.\nM30\n", "0", strategy="work-shift") == (
        "G90 G52 X0.\nG90\nG0 X1.\nG90 G52 X0.\nM30\n"
    )


def test_work_shift_refusals() -> None:
    refused("G0 X1.\nM30\n", r"G90 or G91", strategy="work-shift")
    refused("G90\nG52 X1.\nM30\n", r"same shift", strategy="work-shift", offset_words="pass")
    refused("G90\nG0 X1.\n", r"no program end", strategy="work-shift")
    refused("G90\nG0 X1. M30\n", r"own line", strategy="work-shift")
    with pytest.raises(BadInput, match="diameter"):
        rewrite("G90\nM30\n", strategy="work-shift", diameter_mode=True)

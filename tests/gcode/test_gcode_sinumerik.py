"""SINUMERIK dialect: exact expected output, written by hand, for each construct."""


import pytest
from support.gcode import dialect_helpers

rewrite, refused = dialect_helpers("sinumerik", "t.mpf")


def test_g90_g91_ac_ic() -> None:
    master = (
        "N10 G90 G0 X20 Z5 ; approach\n"
        "N20 G1 X=10.5 F0.1\n"
        "N30 X=IC(-0.5)\n"
        "N40 G91 X-1 Z=AC(3)\n"
        "N50 X=AC(9.5) Z-1\n"
        "N60 x=ac(9) z1\n"
        "N70 X=AC( -1.25 )\n"
        "N80 M30\n"
    )
    assert rewrite(master) == (
        "N10 G90 G0 X20.004 Z5 ; approach\n"
        "N20 G1 X=10.504 F0.1\n"
        "N30 X=IC(-0.5)\n"
        "N40 G91 X-1 Z=AC(3)\n"
        "N50 X=AC(9.504) Z-1\n"
        "N60 x=ac(9.004) z1\n"
        "N70 X=AC( -1.246 )\n"
        "N80 M30\n"
    )


def test_diamon_diam90_diamof_and_dac_rac() -> None:
    master = (
        "G90 DIAMON\n"
        "G0 X40\n"
        "G91 X-2\n"
        "X=AC(38)\n"
        "G90 DIAM90\n"
        "X36\n"
        "G91 X=IC(-1) X2=5\n"
        "G90 DIAMOF\n"
        "X17.5\n"
        "X=DAC(35) \n"
        "X=RAC(17.5) ; radius\n"
        "DIAMON X=RIC(1)\n"
        "X=DIC(2)\n"
    )
    assert rewrite(master.replace(" X2=5", "")) == (
        "G90 DIAMON\n"
        "G0 X40.008\n"
        "G91 X-2\n"
        "X=AC(38.008)\n"
        "G90 DIAM90\n"
        "X36.008\n"
        "G91 X=IC(-1)\n"
        "G90 DIAMOF\n"
        "X17.504\n"
        "X=DAC(35.008) \n"
        "X=RAC(17.504) ; radius\n"
        "DIAMON X=RIC(1)\n"
        "X=DIC(2)\n"
    )
    refused("G91 DIAM90\nX=AC(10)\n", r"ambiguous", line=2)
    assert rewrite("G90 G0 X40\n", diameter_mode=True) == "G90 G0 X40.008\n"


def test_machine_coordinates_g53_g153_supa() -> None:
    master = "G90 G0 X20\nG53 X300\nG0 X20\nG153 X300\nG0 X20\nG0 SUPA X=300 Z0\nG0 X20\n"
    assert rewrite(master) == (
        "G90 G0 X20.004\nG53 X300\nG0 X20.004\nG153 X300\nG0 X20.004\nG0 SUPA X=300 Z0\n"
        "G0 X20.004\n"
    )


def test_r_parameters_labels_and_a_loop_with_constant_modes() -> None:
    master = (
        "%_N_INSERT_MPF\n"
        ";$PATH=/_N_MPF_DIR\n"
        "DEF REAL STOCK\n"
        "N10 G90 G18 G0 X20\n"
        "R1=0 R2=0.01 STOCK=R2*2\n"
        "PASS: G1 X=AC(10.02) F=R2*100\n"
        "N20 G1 X10 Z-5 ; pass\n"
        "R1=R1+1\n"
        "IF R1<3 GOTOB PASS\n"
        "MSG(\"done; X is back\")\n"
        "M30\n"
    )
    assert rewrite(master, header="; H") == (
        "%_N_INSERT_MPF\n"
        ";$PATH=/_N_MPF_DIR\n"
        "; H\n"
        "DEF REAL STOCK\n"
        "N10 G90 G18 G0 X20.004\n"
        "R1=0 R2=0.01 STOCK=R2*2\n"
        "PASS: G1 X=AC(10.024) F=R2*100\n"
        "N20 G1 X10.004 Z-5 ; pass\n"
        "R1=R1+1\n"
        "IF R1<3 GOTOB PASS\n"
        "MSG(\"done; X is back\")\n"
        "M30\n"
    )


def test_arcs_centre_is_incremental_cr_unchanged() -> None:
    master = "G90 G18 G0 X10 Z0\nG2 X12 Z-1 I1 K0\nG3 X10 Z-2 CR=1\n"
    assert rewrite(master) == "G90 G18 G0 X10.004 Z0\nG2 X12.004 Z-1 I1 K0\nG3 X10.004 Z-2 CR=1\n"


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("X=R1", "variable or expression"),
        ("X=R1+2", "variable or expression"),
        ("X=AC(R1)", "variable or expression"),
        ("X1=10", "axis name"),
        ("TRANS X10", "offset"),
        ("ATRANS X=1", "offset"),
        ("G58 X1", "offset"),
        ("PRESETON(X1, 0)", "offset"),
        ("$P_UIFR[1]=CTRANS(X,10)", "offset"),
        ("ROT RPL=30", "rotation"),
        ("MIRROR X0", "mirroring"),
        ("SCALE X2", "scaling"),
        ("G2 X10 Z0 I=AC(5) K0", "absolute arc centre"),
        ("CIP X10 Z0 I1=5 K1=0", "intermediate point"),
        ("G0 AP=30 RP=10", "polar"),
        ("G111 X0 Z0", "pole"),
        ("G70", "inch"),
        ("L100", "called program"),
        ("CALL \"SUB\"", "called program"),
        ("MYSUB", "unknown name"),
        ("CYCLE800(1,\"TABLE\")", "cycle call"),
        ("POS[X]=10", "axis argument|positioning"),
        ("G4 X2", "not an end point"),
        ("G25 X10", "not an end point"),
        ("G74 X1=0", "reference point"),
        ("MSG(\"open", "not closed"),
        ("X=10 X=20", "two X words"),
    ],
)
def test_unsupported_constructs_are_refused(line: str, match: str) -> None:
    refused(f"G90 G0 X5\n{line}\n", match, line=2)


def test_incremental_expressions_and_read_only_system_variables_are_fine() -> None:
    master = "G91 G0 X=R1+2\nG90 X5\n"
    assert rewrite(master) == "G91 G0 X=R1+2\nG90 X5.004\n"
    master = "G90 G0 X5\nIF $AA_IM[X] > 100 GOTOF END\nX6\nEND:\nM30\n"
    assert rewrite(master) == master.replace("X5", "X5.004").replace("X6", "X6.004")


def test_formatting_case_and_crlf_kept_offset_zero_identical() -> None:
    master = "n10 g90 g0 x20.0 z1 ;Comment\r\n/1 N20 G1 X+.5\r\nN30 X=  -05.000\r\n"
    assert rewrite(master, "-0.0005") == (
        "n10 g90 g0 x19.9995 z1 ;Comment\r\n/1 N20 G1 X+.4995\r\nN30 X=  -05.0005\r\n"
    )
    assert rewrite(master, "0") == master


def test_work_shift_strategy_uses_trans() -> None:
    master = "%_N_A_MPF\nG90 G0 X=R1\nL100\nM30\n"
    assert rewrite(master, "0.0016", strategy="work-shift") == (
        "%_N_A_MPF\nTRANS X0.0016\nG90 G0 X=R1\nL100\nTRANS\nM30\n"
    )
    refused("G90\nDIAMON\nM30\n", "diameter", strategy="work-shift")
    refused("G90\nTRANS X1\nM30\n", "same shift", strategy="work-shift", offset_words="pass")

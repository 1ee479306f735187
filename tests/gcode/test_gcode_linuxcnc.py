"""LinuxCNC dialect: exact expectations per construct, and LinuxCNC's own interpreter (`rs274 -g`)
as the oracle: every canonical X of the rewritten program is the original's plus the shift
(machine-coordinate moves unchanged), and every other canonical line is identical."""

from __future__ import annotations

import re
from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.gcode import MOVES, assert_shifted, canonical, dialect_helpers
from support.run import ROOT

from ncpost.gcode import rewrite_lines
from ncpost.profile import profile_from_dict

SAMPLES = ROOT / "sample_programs"


def profile(**nc: object):
    return profile_from_dict({"nc": {"dialect": "linuxcnc", **nc}})


rewrite, refused = dialect_helpers("linuxcnc", "t.ngc")


# --- constructs, exact --------------------------------------------------------------------------
def test_g7_diameter_g8_radius_and_absolute_arc_centres() -> None:
    master = (
        "G21 G90 G18 G8\n"
        "G0 X10 Z5\n"
        "g7 (diameter)\n"
        "G1 X19 F100\n"
        "G2 X21 Z4 I0 K-1\n"
        "G90.1\n"
        "G3 X19 Z5 I9.5 K4\n"
        "X21 Z4 I9.5 K5 ; modal arc\n"
        "G1 X20 I3\n"
        "G91.1 G8\n"
        "G91 X-1\n"
        "M2\n"
    )
    assert rewrite(master) == (
        "G21 G90 G18 G8\n"
        "G0 X10.004 Z5\n"
        "g7 (diameter)\n"
        "G1 X19.008 F100\n"
        "G2 X21.008 Z4 I0 K-1\n"
        "G90.1\n"
        "G3 X19.008 Z5 I9.504 K4\n"
        "X21.008 Z4 I9.504 K5 ; modal arc\n"
        "G1 X20.008 I3\n"
        "G91.1 G8\n"
        "G91 X-1\n"
        "M2\n"
    )


def test_spaces_case_parameters_and_comments() -> None:
    master = "#<stock> = 0.02\n#1=[#<stock> * 2]\ng90 g0 x 10.5 (x10)\nG1 X-0.5;X1\nG91 X#1\n"
    assert rewrite(master, "-0.0005") == (
        "#<stock> = 0.02\n#1=[#<stock> * 2]\ng90 g0 x 10.4995 (x10)\nG1 X-0.5005;X1\nG91 X#1\n"
    )


def test_subroutines_in_the_file_with_constant_modes() -> None:
    master = (
        "G21 G90 G18 G8\n"
        "o100 sub\n"
        "  G1 X[#1] F100\n"
        "  G1 X9.5 Z-5\n"
        "o100 endsub\n"
        "G0 X12 Z1\n"
        "o<pass> call\n"
        "o100 call [10]\n"
        "M2\n"
        "o<pass> sub\n"
        "  G1 X9.6\n"
        "o<pass> endsub\n"
    )
    refused(master, r"variable or expression", line=3)
    master = master.replace("X[#1]", "X10")
    assert rewrite(master) == master.replace("X10 ", "X10.004 ").replace(
        "X9.5 ", "X9.504 ").replace("X12 ", "X12.004 ").replace("X9.6", "X9.604")


def test_external_subroutine_calls_are_refused_at_the_end() -> None:
    refused("G90 G0 X1\no<outside> call\nM2\n", r"does not define", line=2)


def test_modes_may_not_change_after_control_flow() -> None:
    refused("G90 G0 X1\no1 if [#1 GT 0]\nG91\no1 endif\n", r"changes the modal state", line=3)
    refused("G90 G0 X1\nG91 X1\no1 repeat [3]\no1 endrepeat\n", r"modes change after", line=3)


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("G28 X0", "offset or reference point"),
        ("G92 X10", "offset"),
        ("G92.1", "offset"),
        ("G52 X1", "offset"),
        ("G10 L20 P1 X0", "offset"),
        ("G10 L2 P1 R30", "rotates"),
        ("G43.1 X0.1", "offset"),
        ("#5221 = 1", "offset"),
        ("M70", "modal state"),
        ("M98 P100", "called program"),
        ("G19 G81 X-1 Y0 R1", "YZ plane"),
        ("G76 P1 Z-5 I-0.1 J0.1 K1 X1", "not an end point"),
        ("G4 P1 X1", "not an end point"),
        ("G5.2 X1 Y1 P1 L3", "NURBS"),
        ("G20", "inch"),
        ("G1 X#<_x>", "variable or expression"),
        ("G1 X sin[30]", "variable or expression"),
        ("G1 X1 X2", "two X words"),
        ("G90 G91 X1", "contradict"),
        ("G1 X1 (nested (comment))", "nested"),
        ("G1 X1 0", "spaces inside a number"),
        ("M123456", "M-code"),
        ("o100", "keyword"),
    ],
)
def test_unsupported_constructs_are_refused(line: str, match: str) -> None:
    refused(f"G90 G17 G0 X5\n{line}\nM2\n", match, line=2)


def test_work_shift_uses_g52_in_the_programs_units_and_diameter() -> None:
    assert rewrite("%\nG90 G0 X#1\nM2\n%\n", "0.004", strategy="work-shift") == (
        "%\nG52 X0.004\nG90 G0 X#1\nG52 X0\nM2\n%\n"
    )
    assert rewrite("G90\nM30\n", "0.004", strategy="work-shift", diameter_mode=True) == (
        "G52 X0.008\nG90\nG52 X0\nM30\n"
    )


# --- the rs274 oracle ---------------------------------------------------------------------------
def sample_statuses(program: str) -> list[bool]:
    """An independent reading of the simple sample program: which moves are shifted."""
    statuses, shifted, absolute = [], False, True
    for raw in program.splitlines():
        line = re.sub(r"\(.*?\)|;.*", "", raw).upper()
        codes = set(re.findall(r"G(\d+(?:\.\d+)?)", line))
        absolute = True if "90" in codes else False if "91" in codes else absolute
        if not re.search(r"[XYZABC]", line) or "4" in codes:
            continue
        if "X" in line:
            shifted = False if "53" in codes else True if absolute else shifted
        statuses.append(shifted)
    return statuses


def test_the_oracle_keeps_its_tool_table_out_of_the_users_home(
        rs274: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """rs274 maps its tool table at $HOME/.tool.mmap: two runs on the same file (the suite's
    two workers, another suite) died of SIGBUS now and then. Each run has a HOME of its own."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    (tmp_path / "run").mkdir()
    assert canonical(rs274, "G21 G90\nG0 X1\nM2\n", tmp_path / "run", "p.ngc")
    assert list(home.iterdir()) == []


@pytest.mark.parametrize("offset", ["0.004", "-0.0037", "0.0001"])
def test_oracle_on_the_sample_program(rs274: str, tmp_path: Path, offset: str) -> None:
    master = (SAMPLES / "insert_35deg_linuxcnc.ngc").read_text(encoding="utf-8")
    shifted = rewrite(master, offset)
    original = canonical(rs274, master, tmp_path, "master.ngc")
    rewritten = canonical(rs274, shifted, tmp_path, "shifted.ngc")
    statuses = sample_statuses(master)
    assert sum(statuses) > 280  # the contour moves
    assert_shifted(original, rewritten, statuses, Decimal(offset))


@pytest.mark.parametrize(
    ("name", "machine_moves"),
    [("linuxcnc_lathe.ngc", (0, -1)), ("linuxcnc_subroutine.ngc", (-1,))],
)
def test_oracle_on_the_edge_case_samples(
    rs274: str, tmp_path: Path, name: str, machine_moves: tuple[int, ...]
) -> None:
    master = (SAMPLES / "edge" / name).read_text(encoding="utf-8")
    shifted = rewrite(master, "0.0025")
    original = canonical(rs274, master, tmp_path, "master.ngc")
    rewritten = canonical(rs274, shifted, tmp_path, "shifted.ngc")
    # Every move is in the shifted frame except the G53 ones.
    statuses = [True] * sum(1 for call, _ in original if call in MOVES)
    for index in machine_moves:
        statuses[index] = False
    assert_shifted(original, rewritten, statuses, Decimal("0.0025"))


def _value(number: Decimal) -> str:
    return format(number.normalize(), "f") if number else "0"


@st.composite
def programs(draw: st.DrawFn) -> tuple[str, list[bool]]:
    """Random valid lathe-style programs: G90/G91, G7/G8, arcs with G90.1/G91.1, G53, comments.

    Returns the program and, per canonical move, whether it is in the shifted frame.
    """
    milli = st.integers(min_value=-3000, max_value=3000).map(lambda n: Decimal(n) / 1000)
    x, z = Decimal(draw(st.integers(20000, 30000))) / 1000, Decimal(0)
    lines = ["G21 G18 G90 G8 F200", f"G0 X{_value(x)} Z0"]
    statuses = [True]
    absolute, diameter, arc_absolute = True, False, False

    def word(value: Decimal) -> str:  # an X word of an absolute position, per G7/G8
        return _value(value * 2 if diameter else value)

    for _ in range(draw(st.integers(3, 14))):
        kind = draw(st.sampled_from(["line", "arc", "mode", "diameter", "arcmode", "machine",
                                     "z"]))
        comment = draw(st.sampled_from(["", "", " (c)", " ; x1 note"]))
        if kind == "mode":
            absolute = not absolute
            lines.append(("G90" if absolute else "G91") + comment)
        elif kind == "diameter":
            diameter = not diameter
            lines.append(("G7" if diameter else "G8") + comment)
        elif kind == "arcmode":
            arc_absolute = not arc_absolute
            lines.append(("G90.1" if arc_absolute else "G91.1") + comment)
        elif kind == "z":
            step = draw(milli)
            z += step
            lines.append(f"G1 Z{_value(z if absolute else step)}{comment}")
            statuses.append(statuses[-1])
        elif kind == "line":
            step = draw(milli)
            target = x + step if x + step > 1 else x - step
            move = target - x
            x = target
            text = word(x) if absolute else _value(move * 2 if diameter else move)
            lines.append(f"G{draw(st.sampled_from(['0', '1', '01']))} X{text}{comment}")
            statuses.append(True if absolute else statuses[-1])
        elif kind == "arc":
            i, k = draw(milli), draw(milli)
            if abs(i) + abs(k) < Decimal("0.5"):  # rs274 refuses tiny arcs
                k += 1 if k >= 0 else -1
            if x + 2 * i <= 1:
                i = -i
            end_x, end_z = x + 2 * i, z + 2 * k
            centre = _value(x + i) if arc_absolute else _value(i)
            centre_k = _value(z + k) if arc_absolute else _value(k)
            if absolute:
                end = f"X{word(end_x)} Z{_value(end_z)}"
            else:
                end = f"X{_value(2 * i * (2 if diameter else 1))} Z{_value(2 * k)}"
            code = draw(st.sampled_from(["2", "3"]))
            lines.append(f"G{code} {end} I{centre} K{centre_k}{comment}")
            statuses.append(True if absolute else statuses[-1])
            if arc_absolute and not statuses[-1]:
                lines.pop()  # an absolute centre from an unshifted position: not generated
                statuses.pop()
                continue
            x, z = end_x, end_z
        elif kind == "machine" and absolute:
            lines.append(f"G53 G0 X{word(Decimal(60))}{comment}")
            statuses.append(False)
            x = Decimal(60)
            lines.append(f"G0 X{word(x)}")
            statuses.append(True)
    lines.append("M2")
    return "\n".join(lines) + "\n", statuses


@pytest.mark.slow
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(programs(), st.decimals(min_value="-0.05", max_value="0.05", places=4).filter(bool))
def test_oracle_on_generated_programs(rs274: str, tmp_path_factory: pytest.TempPathFactory,
                                      case: tuple[str, list[bool]], offset: Decimal) -> None:
    master, statuses = case
    folder = tmp_path_factory.mktemp("oracle")
    shifted = "".join(rewrite_lines(master.splitlines(keepends=True), offset, profile()))
    original = canonical(rs274, master, folder, "master.ngc")
    rewritten = canonical(rs274, shifted, folder, "shifted.ngc")
    assert_shifted(original, rewritten, statuses, offset)

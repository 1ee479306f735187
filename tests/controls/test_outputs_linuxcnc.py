"""The linuxcnc output against a real headless LinuxCNC: the released master, run with
`T1 M6 G43`, grinds at X + the tool's offset that the output keeps at base + offset."""

from __future__ import annotations

import hashlib
from decimal import Decimal
from pathlib import Path

import pytest
from support.run import ROOT

from ncpost.controls.linuxcnc.grinding import finish_pass_line
from ncpost.controls.linuxcnc.link import LinuxCNCLink
from ncpost.controls.linuxcnc.offsets import ToolOffsetError
from ncpost.gcode import header_comment
from ncpost.outputs import LinuxCNCOutput, load_output
from ncpost.outputs.linuxcnc import HOLDING_FAULTS, ToolOffsetOutput, state_file
from ncpost.outputs.offset_program import OffsetProgramDrop

RESOLUTION = Decimal("0.0001")
RELEASED = ROOT / "sample_programs" / "insert_35deg_linuxcnc_tool.ngc"


def test_a_relative_ini_is_found_beside_the_profile(tmp_path: Path) -> None:
    output = ToolOffsetOutput(LinuxCNCOutput(tool=1, ini="cell/machine.ini"), RESOLUTION,
                              state_file(tmp_path, "main"), profile_folder=tmp_path / "p")
    assert output.link.ini == tmp_path / "p" / "cell" / "machine.ini"
    assert output.state_path == tmp_path / "linuxcnc-main.json"
    assert output.state() is None  # nothing taken over before the first write


def test_the_offset_program_drop_is_atomic_and_the_same_bytes_each_time(tmp_path: Path) -> None:
    config = load_output({"kind": "offset-program", "control": "fanuc", "type": "x-wear",
                          "number": 3, "base": "0.5", "file": "O9001.nc"}, "o")
    drop = OffsetProgramDrop(config, RESOLUTION, tmp_path)
    header = header_comment("fanuc", 5, Decimal("0.0123"), Decimal("-0.0061"), "smtilc")
    first = drop.apply(Decimal("-0.0061"), header)
    data = (tmp_path / "O9001.nc").read_bytes()
    assert data == (ROOT / "tests" / "data" / "offset_programs" / "fanuc_x_wear.nc").read_bytes()
    assert first.sha256 == hashlib.sha256(data).hexdigest()
    assert drop.apply(Decimal("-0.0061"), header) == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["O9001.nc"]  # no temp file left


def short_release(folder: Path) -> Path:
    """The released master's start (units, modes, `T1 M6 G43`), the approach and the last
    blocks of its finishing pass, a short spark-out and its end: the X of the finishing pass
    is what is compared, and the whole pass adds 7 s a run (the demo test runs all of it)."""
    lines = RELEASED.read_text().splitlines()
    mount = next(i for i, line in enumerate(lines) if line.startswith("T1 M6 G43"))
    finish = lines.index("(FINISH PASS: STOCK 0.000 MM ON THE RADIUS)")
    spark = next(i for i, line in enumerate(lines) if line.startswith("G4 "))
    program = [*lines[:mount + 1], *lines[finish:finish + 3], *lines[spark - 2:spark],
               "G4 P0.5 (spark out)", *lines[spark + 1:]]
    path = folder / "released_short.ngc"
    path.write_text("\n".join(program) + "\n")
    return path


@pytest.mark.slow
def test_the_released_master_grinds_at_x_plus_the_kept_offset(sim, tmp_path) -> None:
    released = short_release(tmp_path)
    with LinuxCNCLink(ini=sim.ini) as link:
        link.wait_idle(60)
        link.feed_override(100.0)
        link.mdi("T1 M6 G43")  # the wheel is mounted before the batch starts
        output = ToolOffsetOutput(LinuxCNCOutput(tool=1, ini=str(sim.ini)), RESOLUTION,
                                  state_file(tmp_path, "main"), link=link)
        line = finish_pass_line(released.read_text())
        xs = {}
        for part, offset in enumerate([Decimal(0), Decimal("0.0123")], start=1):
            result = output.apply(part, offset)
            assert result.value == result.base + offset
            x, _ = link.run_and_sample(released, line)
            xs[offset] = x.quantize(RESOLUTION)
        assert xs[Decimal("0.0123")] - xs[Decimal(0)] == Decimal("0.0123")
        assert output.state().part == 2


@pytest.mark.slow
def test_an_edited_tool_table_holds_until_adopted(sim, tmp_path) -> None:
    with LinuxCNCLink(ini=sim.ini) as link:
        link.wait_idle(60)
        output = ToolOffsetOutput(LinuxCNCOutput(tool=2, ini=str(sim.ini)), RESOLUTION,
                                  state_file(tmp_path, "main"), link=link)
        base = output.apply(1, Decimal("0.0010")).base
        link.mdi(f"G10 L1 P2 X{base + Decimal('0.2')}")  # the operator, by MDI
        with pytest.raises(ToolOffsetError) as caught:
            output.apply(2, Decimal("0.0020"))
        assert caught.value.fault in HOLDING_FAULTS
        assert output.state().part == 1  # nothing committed for part 2
        output.adopt()  # after the operator resumed: their value is base + the last offset
        assert output.apply(2, Decimal("0.0020")).value == base + Decimal("0.2010")

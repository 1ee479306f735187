"""The tool-offset writer against a real headless LinuxCNC (started once for this module)."""

from __future__ import annotations

import random
import subprocess
import sys
import time
from decimal import Decimal
from pathlib import Path

import pytest
from support.run import require_tool

from ncpost.controls.linuxcnc.link import LinuxCNCLink
from ncpost.controls.linuxcnc.offsets import (
    OffsetFault,
    ToolOffsetError,
    ToolOffsetWriter,
    load_state,
    tool_x_in_file,
)
from ncpost.controls.linuxcnc.sim import HeadlessSim

pytestmark = pytest.mark.slow
RESOLUTION = Decimal("0.0001")
TOOL = 3


@pytest.fixture
def link(sim):
    with LinuxCNCLink(ini=sim.ini) as connected:
        connected.wait_idle(60)
        yield connected


def table_x(link: LinuxCNCLink, tool: int = TOOL) -> Decimal:
    return link.status().tool_x[tool].quantize(RESOLUTION)


def file_x(sim: HeadlessSim, tool: int = TOOL) -> Decimal:
    return tool_x_in_file(sim.tool_table, tool).quantize(RESOLUTION)


def dwell_program(folder: Path, seconds: str) -> Path:
    program = folder / "dwell.ngc"
    program.write_text(f"G21 G90\nG0 X1 Z1\nG4 P{seconds}\nG0 X0 Z0\nM2\n")
    return program


def test_table_follows_base_plus_offset_over_40_writes(sim, link, tmp_path):
    writer = ToolOffsetWriter(link, tmp_path / "state.json", RESOLUTION)
    base = table_x(link)
    rng = random.Random(15)
    offsets = [Decimal(rng.randint(-500, 500)) * RESOLUTION for _ in range(40)]
    for offset in offsets:
        result = writer.write(TOOL, offset)
        assert (result.base, result.value) == (base, base + offset)
        assert table_x(link) == base + offset  # through the stat channel
        assert file_x(sim) == base + offset  # and in the .tbl file LinuxCNC keeps
    state = load_state(tmp_path / "state.json")[TOOL]
    assert (state.base, state.offset, state.pending) == (base, offsets[-1], None)
    assert writer.write(TOOL, offsets[-1]).wrote is False  # a repeat writes nothing


def test_write_waits_for_the_running_program(sim, link, tmp_path):
    writer = ToolOffsetWriter(link, tmp_path / "state.json", RESOLUTION, idle_timeout=120)
    base = table_x(link)
    started = time.monotonic()
    running = link.run_program(dwell_program(tmp_path, "1.5"))
    assert not running.idle
    result = writer.write(TOOL, Decimal("0.0042"))
    assert time.monotonic() - started >= 1.5  # not before the dwell was over
    assert link.status().idle
    assert result.value == table_x(link) == base + Decimal("0.0042")


def test_the_wait_for_idle_is_bounded(sim, link, tmp_path):
    writer = ToolOffsetWriter(link, tmp_path / "state.json", RESOLUTION, idle_timeout=0.3)
    before = table_x(link)
    link.run_program(dwell_program(tmp_path, "2"))
    with pytest.raises(ToolOffsetError) as refused:
        writer.write(TOOL, Decimal("0.0100"))
    assert refused.value.fault is OffsetFault.BUSY
    assert table_x(link) == before  # nothing written into a running program
    link.wait_idle(120)
    assert writer.write(TOOL, Decimal("0.0100")).value == before + Decimal("0.0100")


def test_an_operator_edit_is_refused_until_adopted(sim, link, tmp_path):
    writer = ToolOffsetWriter(link, tmp_path / "state.json", RESOLUTION)
    base = writer.write(TOOL, Decimal("0.0020")).base
    with LinuxCNCLink(ini=sim.ini) as operator:  # another client, like a GUI's MDI
        operator.mdi(f"G10 L1 P{TOOL} X{base + Decimal('0.0500')}")
    for _ in range(2):  # refused, and still refused on the next call
        with pytest.raises(ToolOffsetError) as refused:
            writer.write(TOOL, Decimal("0.0030"))
        assert refused.value.fault is OffsetFault.OPERATOR_EDIT
        assert "edited" in str(refused.value)
        assert table_x(link) == file_x(sim) == base + Decimal("0.0500")
    adopted = writer.adopt(TOOL)
    assert adopted.base == base + Decimal("0.0480")  # operator's value minus the last offset
    assert writer.write(TOOL, Decimal("0.0030")).value == base + Decimal("0.0510")


KILLED_WRITER = """
import sys, time
from decimal import Decimal
from ncpost.controls.linuxcnc.link import LinuxCNCLink
from ncpost.controls.linuxcnc.offsets import ToolOffsetWriter

def hold(tool, value):
    print("written", value, flush=True)
    time.sleep(600)  # SIGKILLed here: after the control write, before the state commit

link = LinuxCNCLink(ini=sys.argv[1])
writer = ToolOffsetWriter(link, sys.argv[2], Decimal("0.0001"), after_control_write=hold)
writer.write(int(sys.argv[3]), Decimal(sys.argv[4]))
"""


def test_sigkill_between_write_and_commit_does_not_stack(sim, link, tmp_path):
    state = tmp_path / "state.json"
    writer = ToolOffsetWriter(link, state, RESOLUTION)
    base = writer.write(TOOL, Decimal("0.0010")).base
    child = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(sim.ini), str(state), str(TOOL), "0.0070"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().split() == ["written", str(base + Decimal("0.0070"))]
    finally:
        child.kill()
        child.wait()
    assert table_x(link) == base + Decimal("0.0070")
    assert load_state(state)[TOOL].written == base + Decimal("0.0010")  # the commit never came
    restarted = ToolOffsetWriter(link, state, RESOLUTION)
    again = restarted.write(TOOL, Decimal("0.0070"))  # the caller repeats its write
    assert (again.value, again.wrote) == (base + Decimal("0.0070"), False)
    assert table_x(link) == file_x(sim) == base + Decimal("0.0070")
    assert restarted.write(TOOL, Decimal("0.0020")).value == base + Decimal("0.0020")


def test_a_link_to_another_machines_ini_is_refused(sim, tmp_path):
    other = tmp_path / "other.ini"
    other.write_text(sim.ini.read_text())
    writer = ToolOffsetWriter(LinuxCNCLink(ini=other), tmp_path / "state.json", RESOLUTION)
    with pytest.raises(ToolOffsetError) as refused:
        writer.write(TOOL, Decimal("0.0010"))
    assert refused.value.fault is OffsetFault.UNAVAILABLE
    assert "not " + str(other) in str(refused.value)


def test_linuxcnc_stopped_is_an_error_and_the_next_write_works_when_it_is_back(
        sim, link, tmp_path):
    writer = ToolOffsetWriter(link, tmp_path / "state.json", RESOLUTION)
    base = writer.write(TOOL, Decimal("0.0011")).base
    sim.stop()
    try:
        for _ in range(2):
            with pytest.raises(ToolOffsetError) as down:
                writer.write(TOOL, Decimal("0.0022"))
            assert down.value.fault is OffsetFault.UNAVAILABLE
            assert "not running" in str(down.value)
    finally:
        sim.start()
    assert writer.write(TOOL, Decimal("0.0022")).value == base + Decimal("0.0022")
    assert table_x(link) == file_x(sim) == base + Decimal("0.0022")


def test_an_rs274_run_beside_linuxcnc_leaves_its_tool_table_alone(sim, link, tmp_path):
    """LinuxCNC keeps its tool table in $HOME/.tool.mmap; rs274 (the tests' oracle, run with
    the user's HOME) wrote its own there and the running LinuxCNC then showed X 0."""
    rs274 = require_tool("rs274")
    writer = ToolOffsetWriter(link, tmp_path / "state.json", RESOLUTION)
    value = writer.write(TOOL, Decimal("0.0123")).value
    program = tmp_path / "p.ngc"
    program.write_text("G21 G90\nT3 M6 G43\nG0 X1\nM2\n")
    subprocess.run([rs274, "-g", str(program)], capture_output=True, timeout=60, check=True)
    with LinuxCNCLink(ini=sim.ini) as fresh:
        assert fresh.status().tool_x[TOOL].quantize(RESOLUTION) == value
    assert writer.write(TOOL, Decimal("0.0123")).wrote is False  # still ours, no false alarm

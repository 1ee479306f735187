"""The tool-offset writer's pure parts: the .tbl reader and the state file (no LinuxCNC)."""

import os
import subprocess
import sys
from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ncpost.controls.linuxcnc.link import BRIDGE, SYSTEM_PYTHON
from ncpost.controls.linuxcnc.offsets import ToolState, load_state, save_state, tool_x_in_file


@pytest.mark.parametrize(("table", "tool", "x"), [
    ("T3   P3   X+0.239900 ;wheel 3\n", 3, Decimal("0.239900")),
    ("T1 P1 Z+0.1 ;\nT3 P3 Z-1.0 X-0.012300 D1.5 ;\n", 3, Decimal("-0.012300")),
    ("T3   P3   ;no X word: LinuxCNC leaves out zero values\n", 3, Decimal(0)),
    ("T13 P13 X+1.0 ;\nT3 P3 X+2.0 ;\n", 3, Decimal("2.0")),  # T13 is not T3
    ("T3 P3 ;X+5.0 in the comment only\n", 3, Decimal(0)),
    ("T1 P1 X+1.0 ;\n", 3, None),
    ("", 3, None),
])
def test_tool_x_in_file(tmp_path, table, tool, x):
    path = tmp_path / "sim.tbl"
    path.write_text(table)
    assert tool_x_in_file(path, tool) == x


values = st.decimals(min_value=-10, max_value=10, places=4, allow_nan=False)


@pytest.mark.slow
@given(st.dictionaries(st.integers(1, 99),
                       st.tuples(values, values, st.none() | values,
                                 st.none() | st.integers(1, 10**6)), max_size=5))
def test_state_round_trips_exactly(tmp_path_factory, tools):
    path = tmp_path_factory.mktemp("state") / "state.json"
    state = {tool: ToolState(base=b, offset=o, written=b + o, pending=p, part=k)
             for tool, (b, o, p, k) in tools.items()}
    save_state(path, state)
    assert load_state(path) == state
    assert all(str(entry.base) in path.read_text() for entry in state.values())


def test_no_state_file_is_no_tool_taken_over(tmp_path):
    assert load_state(tmp_path / "missing.json") == {}


def test_a_state_file_from_before_parts_were_kept_still_loads(tmp_path):
    path = tmp_path / "state.json"
    path.write_text('{"version": 1, "tools": {"3": {"base": "0.2500", "offset": "0.0010", '
                    '"written": "0.2510", "pending": null}}}')
    assert load_state(path) == {3: ToolState(Decimal("0.2500"), Decimal("0.0010"),
                                             Decimal("0.2510"))}


def test_the_bridge_keeps_stdout_for_its_answers(tmp_path):
    """LinuxCNC's C library prints to fd 1 (seen: "No such file or directory" while NML came
    up, read as an answer); after own_stdout() such text goes to stderr."""
    if not Path(SYSTEM_PYTHON).exists():
        pytest.skip("no system python")
    code = ("import os, sys; sys.path.insert(0, sys.argv[1]); import bridge; "
            "answers = bridge.own_stdout(); os.write(1, b'No such file or directory\\n'); "
            "print('from print'); bridge.reply(answers, {'ok': True})")
    done = subprocess.run([SYSTEM_PYTHON, "-c", code, str(BRIDGE.parent)], capture_output=True,
                          text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    if "No module named 'linuxcnc'" in done.stderr:
        pytest.skip("LinuxCNC's Python module is not installed")
    assert done.stdout == '{"ok": true}\n'
    assert "No such file or directory" in done.stderr and "from print" in done.stderr


def test_the_sim_lock_is_one_per_machine_whatever_the_tmpdir(tmp_path):
    """Two processes with different TMPDIRs took two locks (only the running-process check
    kept their LinuxCNCs apart); LinuxCNC's shared memory is one per machine."""
    code = "from ncpost.controls.linuxcnc.sim import LOCK_PATH; print(LOCK_PATH)"
    paths = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True, env={**os.environ, "TMPDIR": str(folder)}).stdout
             for folder in (tmp_path, "/tmp")}
    assert paths == {"/tmp/ncpost-linuxcnc.lock\n"}

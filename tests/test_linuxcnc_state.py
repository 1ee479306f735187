"""The tool-offset writer's pure parts: the .tbl reader and the state file (no LinuxCNC)."""

from decimal import Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st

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
@given(st.dictionaries(st.integers(1, 99), st.tuples(values, values, st.none() | values),
                       max_size=5))
def test_state_round_trips_exactly(tmp_path_factory, tools):
    path = tmp_path_factory.mktemp("state") / "state.json"
    state = {tool: ToolState(base=b, offset=o, written=b + o, pending=p)
             for tool, (b, o, p) in tools.items()}
    save_state(path, state)
    assert load_state(path) == state
    assert all(str(entry.base) in path.read_text() for entry in state.values())


def test_no_state_file_is_no_tool_taken_over(tmp_path):
    assert load_state(tmp_path / "missing.json") == {}

"""Output kinds (`[feature.output]`): one declaration per kind drives the check, its one-line
messages and the documentation's tables."""

from __future__ import annotations

import re
from decimal import Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st
from support.run import ROOT

from ncpost.errors import BadInput
from ncpost.outputs import (
    OUTPUTS,
    LinuxCNCOutput,
    OffsetProgramOutput,
    OutputKind,
    ProgramOutput,
    load_output,
    output_keys,
)
from ncpost.outputs.forms import FORMS, type_names

WHERE = "feature.grind.output"
FANUC = {"kind": "offset-program", "control": "fanuc", "type": "x-wear", "number": 3,
         "file": "O9001.nc"}
SINUMERIK = {"kind": "offset-program", "control": "sinumerik", "type": "length1-wear",
             "number": 7, "edge": 2, "base": "-0.25", "file": "NCPOFFS.SPF"}


def test_no_table_or_no_kind_is_the_program_output() -> None:
    assert load_output({}, WHERE) == ProgramOutput()
    assert load_output({"kind": "program"}, WHERE).kind is OutputKind.PROGRAM


def test_each_kind_loads_with_its_keys_and_defaults() -> None:
    assert load_output({"kind": "linuxcnc", "tool": 3}, WHERE) == LinuxCNCOutput(
        tool=3, ini=None, idle_timeout=60.0)
    fanuc = load_output(FANUC, WHERE)
    assert fanuc == OffsetProgramOutput(control="fanuc", type="x-wear", number=3, edge=None,
                                        base=Decimal(0), file="O9001.nc")
    assert fanuc.cutting_edge == 1
    sinumerik = load_output(SINUMERIK, WHERE)
    assert (sinumerik.base, sinumerik.cutting_edge) == (Decimal("-0.25"), 2)
    with pytest.raises(AttributeError):
        sinumerik.number = 8  # type: ignore[misc]  (frozen)


def _message(table: dict) -> str:
    with pytest.raises(BadInput) as caught:
        load_output(table, WHERE)
    message = str(caught.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize(("table", "key", "shown"), [
    ({"kind": "tool-offset"}, "kind", "'tool-offset'"),
    ({"kind": 3}, "kind", "3"),
    ({"kind": "linuxcnc"}, "tool", "required"),
    ({"kind": "linuxcnc", "tool": 0}, "tool", "(got 0)"),
    ({"kind": "linuxcnc", "tool": True}, "tool", "(got True)"),
    ({"kind": "linuxcnc", "tool": 2.0}, "tool", "(got 2.0)"),
    ({"kind": "linuxcnc", "tool": 1, "idle_timeout": 0}, "idle_timeout", "(got 0)"),
    ({"kind": "linuxcnc", "tool": 1, "idle_timeout": float("inf")}, "idle_timeout", "inf"),
    ({"kind": "linuxcnc", "tool": 1, "axis": "Z"}, "axis", "(got 'Z')"),
    ({"kind": "program", "tool": 1}, "tool", "(got 1)"),
    ({**FANUC, "control": "heidenhain"}, "control", "'heidenhain'"),
    ({**FANUC, "type": "length1-wear"}, "type", "'length1-wear'"),
    ({**SINUMERIK, "type": "x-wear"}, "type", "'x-wear'"),
    ({**FANUC, "edge": 1}, "edge", "(got 1)"),
    ({**FANUC, "file": "PROG.nc"}, "file", "'PROG.nc'"),
    ({**FANUC, "file": "O123456789.nc"}, "file", "'O123456789.nc'"),
    ({**SINUMERIK, "file": "../x.SPF"}, "file", "'../x.SPF'"),
    ({**SINUMERIK, "base": "0.1mm"}, "base", "'0.1mm'"),
    ({**SINUMERIK, "base": "NaN"}, "base", "'NaN'"),
    ({**SINUMERIK, "number": 0}, "number", "(got 0)"),
    ({**SINUMERIK, "edge": 0}, "edge", "(got 0)"),
])
def test_a_bad_table_is_one_line_naming_where_the_key_and_the_value(
        table: dict, key: str, shown: str) -> None:
    message = _message(table)
    assert f"key '{WHERE}.{key}'" in message
    assert shown in message


def test_a_toml_float_base_is_the_decimal_written() -> None:
    assert load_output({**SINUMERIK, "base": 0.1}, WHERE).base == Decimal("0.1")
    assert load_output({**SINUMERIK, "base": -2}, WHERE).base == Decimal(-2)


@given(tool=st.integers(), timeout=st.floats(allow_nan=True, allow_infinity=True))
def test_linuxcnc_keys_load_exactly_when_each_is_within_its_bounds(tool: int,
                                                                   timeout: float) -> None:
    table = {"kind": "linuxcnc", "tool": tool, "idle_timeout": timeout}
    good_tool, good_timeout = tool >= 1, timeout > 0 and timeout != float("inf")
    if good_tool and good_timeout:
        assert load_output(table, WHERE) == LinuxCNCOutput(tool=tool, idle_timeout=timeout)
    else:
        bad = "tool" if not good_tool else "idle_timeout"
        assert f"key '{WHERE}.{bad}'" in _message(table)


@given(form=st.sampled_from(FORMS), number=st.integers(-5, 10_010),
       base=st.decimals(allow_nan=False, allow_infinity=False, places=4,
                        min_value=-1000, max_value=1000))
def test_every_offset_type_loads_for_its_control_only(form, number: int, base: Decimal) -> None:
    file = "O9001.nc" if form.control == "fanuc" else "NCPOFFS.SPF"
    table = {"kind": "offset-program", "control": form.control.value, "type": form.name,
             "number": number, "base": str(base), "file": file}
    if 1 <= number <= 9999:
        config = load_output(table, WHERE)
        assert (config.form, config.number, config.base) == (form, number, base)
    else:
        assert f"key '{WHERE}.number'" in _message(table)
    other = "sinumerik" if form.control == "fanuc" else "fanuc"
    if form.name not in type_names(other):
        assert f"key '{WHERE}.type'" in _message({**table, "control": other,
                                                   "file": "O9001.nc", "number": 1})


def _table_rows(section: str, columns: int) -> list[tuple[str, ...]]:
    cell = r"\|\s*`?([^|`]*?)`?\s*"
    return re.findall("^" + cell * columns + r"\|$", section, re.M)


def test_the_interface_page_lists_exactly_the_declared_kinds_keys_and_offset_types() -> None:
    page = (ROOT / "docs" / "interface.md").read_text()
    section = page.split("## Feature outputs (`[feature.output]`)", 1)[1].split("\n## ", 1)[0]
    kinds = [row for row in _table_rows(section, 2) if row[0] in {k.value for k in OUTPUTS}]
    assert kinds == [(k.value, cls.help) for k, cls in OUTPUTS.items()]
    keys = [row for row in _table_rows(section, 3) if row[0] in {k.value for k in OUTPUTS}]
    assert keys == [(k.value, info.name, info.describe()) for k in OUTPUTS
                    for info in output_keys(k)]
    forms = [row for row in _table_rows(section, 4) if row[0] in {"fanuc", "sinumerik"}]
    assert forms == [(f.control.value, f.name, f.shape, f.meaning) for f in FORMS]

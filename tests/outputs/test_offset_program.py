"""Offset programs for FANUC and SINUMERIK: exact files, checked by hand against the manuals.

- FANUC lathe: Series 16i/18i/160i/180i-TB Operator's Manual B-63524EN/01, 14.5.2 (G10): `G10
  P_ X_ ;`, P 1-64 wear offset, 10000+(1-64) geometry offset, X absolute, U incremental.
- FANUC milling (offset memory C): G10 L10/L11/L12/L13 P_ R_ ; L11 tool length wear; G90:
  the value is the new compensation value.
- SINUMERIK 840D/840Di/810D Programming Guide Advanced 04.00, 8.1 "Offset memory": $TC_DP12
  wear length 1, $TC_DP15 wear radius, written `$TC_DPn[t,d]=value`.
FANUC subprogram end M99 and tape `%` ... `%`; SINUMERIK subprogram end M17
(ncpost.gcode.program_end's table).
"""

from __future__ import annotations

import re
from decimal import Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st
from support.run import ROOT

from ncpost.errors import BadInput
from ncpost.gcode import header_comment
from ncpost.gcode.program_end import missing_end
from ncpost.outputs import load_output
from ncpost.outputs.forms import FORMS
from ncpost.outputs.offset_program import render_offset_program

DATA = ROOT / "tests" / "data" / "offset_programs"


def _header(control: str, part: int, com: str, offset: str, law: str,
            feature: str | None = None) -> str:
    return header_comment(control, part, Decimal(com), Decimal(offset), law, feature=feature)


CASES = [
    # file, output table, offset, resolution, header
    ("fanuc_x_wear.nc",
     {"control": "fanuc", "type": "x-wear", "number": 3, "base": 0.5, "file": "O9001.nc"},
     "-0.0061", "0.0001", ("fanuc", 5, "0.0123", "-0.0061", "smtilc")),
    ("fanuc_x_geometry.nc",
     {"control": "fanuc", "type": "x-geometry", "number": 7, "base": "-12.35",
      "file": "O9002.nc"},
     "0.002", "0.0001", ("fanuc", 12, "-0.004", "0.002", "ewma", "grind")),
    ("fanuc_length_wear.nc",
     {"control": "fanuc", "type": "length-wear", "number": 12, "file": "O9003.nc"},
     "0", "0.0001", ("fanuc", 1, "0", "0", "none")),
    ("sinumerik_length1_wear.SPF",
     {"control": "sinumerik", "type": "length1-wear", "number": 3, "edge": 2,
      "file": "NCPOFFS.SPF"},
     "-0.0061", "0.0001", ("sinumerik", 5, "0.0123", "-0.0061", "smtilc")),
    ("sinumerik_radius_wear.SPF",
     {"control": "sinumerik", "type": "radius-wear", "number": 18, "base": 1.25,
      "file": "NCPRAD.SPF"},
     "0.125", "0.001", ("sinumerik", 40, "0.25", "0.125", "robust", "flank-2")),
]


@pytest.mark.parametrize(("name", "table", "offset", "resolution", "header"), CASES,
                         ids=[case[0] for case in CASES])
def test_the_program_is_the_expected_file_byte_for_byte(name, table, offset, resolution,
                                                        header) -> None:
    output = load_output({"kind": "offset-program", **table}, "feature.main.output")
    data = render_offset_program(output, Decimal(offset), Decimal(resolution), _header(*header))
    assert data == (DATA / name).read_bytes()
    assert missing_end(table["control"], data) is None


def _set_value(data: bytes) -> Decimal:
    """The value the program's one setting block writes (X, R or the assignment)."""
    block = data.decode().splitlines()[-3 if data.startswith(b"%") else -2]
    return Decimal(re.search(r"(?:X|R|=)(-?\d+\.\d+)$", block).group(1))


@given(form=st.sampled_from(FORMS),
       base=st.decimals(places=3, min_value=-500, max_value=500, allow_nan=False),
       steps=st.integers(-10**6, 10**6), resolution=st.sampled_from(["0.001", "0.0001"]))
def test_the_program_sets_the_absolute_value_base_plus_offset_at_the_resolution(
        form, base: Decimal, steps: int, resolution: str) -> None:
    offset = steps * Decimal(resolution)
    file = "O9001.nc" if form.control == "fanuc" else "NCPOFFS.SPF"
    output = load_output({"kind": "offset-program", "control": form.control.value,
                          "type": form.name, "number": 5, "base": str(base), "file": file}, "o")
    header = header_comment(form.control.value, 1, Decimal(0), offset, "smtilc")
    data = render_offset_program(output, offset, Decimal(resolution), header)
    assert _set_value(data) == base + offset
    places = len(resolution.split(".")[1])
    assert re.search(rf"[-\d]\.\d{{{places}}}\n", data.decode())  # exactly its decimals
    # absolute only: no incremental address or mode, so a second run sets the same value
    assert not re.search(rb"\bG91\b|\bU-?\d|\bC-?\d", data)
    assert render_offset_program(output, offset, Decimal(resolution), header) == data
    assert missing_end(form.control.value, data) is None


def test_a_base_finer_than_the_resolution_is_refused() -> None:
    output = load_output({"kind": "offset-program", "control": "fanuc", "type": "x-wear",
                          "number": 1, "base": "0.00005", "file": "O9001.nc"}, "o")
    with pytest.raises(BadInput, match=r"0\.00005.*axis\.resolution"):
        render_offset_program(output, Decimal("0.001"), Decimal("0.0001"),
                              header_comment("fanuc", 1, Decimal(0), Decimal(0), "none"))

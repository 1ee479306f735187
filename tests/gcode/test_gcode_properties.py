"""Properties of the rewriter on generated programs, in every dialect."""

from __future__ import annotations

import io
import re
from decimal import Decimal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.gcode_programs import programs

from ncpost.errors import BadInput
from ncpost.gcode import measure_shift, rewrite_file, rewrite_lines
from ncpost.gcode.engine import Rewriter, text_blocks
from ncpost.profile import profile_from_dict

DIALECTS = ("fanuc", "sinumerik", "linuxcnc")
def profile(dialect: str, **nc: object):
    return profile_from_dict({"nc": {"dialect": dialect, **nc}})


def run(text: str, offset: Decimal, dialect: str, fast: bool = True, **nc: object) -> str:
    lines = text.splitlines(keepends=True)
    return "".join(Rewriter(lines, offset, profile(dialect, **nc), fast=fast).pieces())


def dialect_programs(places: int | None = None):
    # one_of over strategies made once, not flatmap (which made and validated a new strategy
    # on every draw); the same choice of a dialect, evenly
    return st.one_of([st.tuples(st.just(dialect), programs(dialect, places))
                      for dialect in DIALECTS])


offsets = st.decimals(min_value="-0.05", max_value="0.05", places=4)
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.slow
@SETTINGS
@given(dialect_programs(), offsets)
def test_fast_path_gives_the_same_bytes_as_the_slow_path(case, offset: Decimal) -> None:
    dialect, master = case
    assert run(master, offset, dialect) == run(master, offset, dialect, fast=False)


@pytest.mark.slow
@SETTINGS
@given(dialect_programs(places=4), offsets)
def test_shift_then_shift_back_gives_the_original_bytes(case, offset: Decimal) -> None:
    dialect, master = case
    there = run(master, offset, dialect)
    assert run(there, -offset, dialect) == master


_X_VALUE = re.compile(r"(?<![A-Za-z(;])([Xx]=?(?:AC\()?)[-+]?(?:\d+(?:\.\d*)?|\.\d+)")


@pytest.mark.slow
@SETTINGS
@given(dialect_programs(), offsets)
def test_only_x_values_change_and_the_output_parses_again(case, offset: Decimal) -> None:
    dialect, master = case
    shifted = run(master, offset, dialect)
    old_lines = master.splitlines(keepends=True)
    new_lines = shifted.splitlines(keepends=True)
    assert len(old_lines) == len(new_lines)
    for old, new in zip(old_lines, new_lines, strict=True):
        if old != new:
            assert _X_VALUE.sub(r"\1#", old) == _X_VALUE.sub(r"\1#", new)
    # it parses again, and the shift can be read back from the two texts
    assert run(shifted, Decimal(0), dialect) == shifted
    assert measure_shift(master, shifted, profile(dialect)) == (offset if offset else 0)


@pytest.mark.slow
@SETTINGS
@given(dialect_programs())
def test_offset_zero_gives_a_byte_identical_program(case) -> None:
    dialect, master = case
    assert run(master, Decimal(0), dialect) == master


REFUSED = {"fanuc": "G68 X0. Y0. R30.", "sinumerik": "MIRROR X0", "linuxcnc": "G92 X1"}


@pytest.mark.slow
@settings(max_examples=20, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(dialect_programs(), st.integers(min_value=1, max_value=50))
def test_refusals_never_write_output(tmp_path_factory: pytest.TempPathFactory, case,
                                    where: int) -> None:
    dialect, master = case
    tmp_path = tmp_path_factory.mktemp("refused")
    lines = master.splitlines(keepends=True)
    where = min(where, len(lines) - 1)
    lines.insert(where, REFUSED[dialect] + "\n")
    source = tmp_path / "master.nc"
    source.write_text("".join(lines), encoding="utf-8", errors="surrogateescape", newline="")
    target = tmp_path / "out.nc"
    with pytest.raises(BadInput) as info:
        rewrite_file(source, Decimal("0.004"), profile(dialect), target)
    assert info.value.line == where + 1
    assert not target.exists()
    target.write_text("previous program\n")
    with pytest.raises(BadInput):
        rewrite_file(source, Decimal("0.004"), profile(dialect), target)
    assert target.read_text() == "previous program\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["master.nc", "out.nc"]


def test_big_program_streams_in_chunks_and_keeps_line_numbers() -> None:
    # More lines than one chunk, a refusal far down: the line number must be exact.
    lines = ["G90 G0 X1.\n"] + ["G1 X2.5 Z1.\n"] * 10000 + ["G68 R1.\n"]
    with pytest.raises(BadInput) as info:
        list(rewrite_lines(lines, Decimal("0.004"), profile("fanuc")))
    assert info.value.line == 10002
    out = list(rewrite_lines(lines[:-1], Decimal("0.004"), profile("fanuc")))
    assert out[0] == "G90 G0 X1.004\n" and out[-1] == "G1 X2.504 Z1.\n" and len(out) == 10001


def test_measure_shift_refuses_other_differences() -> None:
    fanuc = profile("fanuc")
    master = "%\nO1\nG90 G0 X10. Z1.\nG91 X1.\nG90 X11.\nM30\n%\n"
    shifted = run(master, Decimal("0.0016"), "fanuc")
    headed = shifted.replace("O1\n", "O1\n(NCPOST PART=3 COM=0.0032 OFFSET=0.0016 LAW=smtilc)\n")
    assert measure_shift(master, headed, fanuc) == Decimal("0.0016")
    for bad, match in [
        (shifted.replace("Z1.", "Z2."), "more than its X values"),
        (shifted.replace("X1.", "X1.5"), "no X value is shifted"),
        (shifted.replace("X11.0016", "X11.0017"), "inconsistent"),
        (shifted + "M30\n", "lines"),
        (shifted.replace("\n", "\r\n"), "line ending"),
    ]:
        with pytest.raises(BadInput, match=match):
            measure_shift(master, bad, fanuc)


def test_measure_shift_in_diameter_and_work_shift_modes() -> None:
    lathe = profile("fanuc", diameter_mode=True)
    master = "G90 G0 X40.\nM30\n"
    assert measure_shift(master, run(master, Decimal("0.003"), "fanuc", diameter_mode=True),
                         lathe) == Decimal("0.003")
    work = profile("linuxcnc", strategy="work-shift", diameter_mode=True)
    shifted = run(master, Decimal("-0.002"), "linuxcnc", strategy="work-shift",
                  diameter_mode=True)
    assert "G52 X-0.004\n" in shifted
    assert measure_shift(master, shifted, work) == Decimal("-0.002")
    with pytest.raises(BadInput, match="work shift"):
        measure_shift(master, shifted.replace("X40.", "X41."), work)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(dialect_programs(), st.integers(min_value=1, max_value=64),
       st.sampled_from(["\n", "\r\n", "\r"]), st.booleans())
def test_file_blocks_give_the_same_bytes_as_lines(case, size: int, eol: str, last_eol: bool):
    dialect, master = case
    master = master.replace("\r\n", "\n").replace("\n", eol)
    if not last_eol:
        master = master.removesuffix(eol)
    lines = list(io.StringIO(master, newline=""))
    expected = "".join(rewrite_lines(lines, Decimal("0.0016"), profile(dialect)))
    handle = io.StringIO(master, newline="")
    rewriter = Rewriter(handle, Decimal("0.0016"), profile(dialect))
    assert "".join(rewriter.pieces(text_blocks(handle, size))) == expected


def test_rewrite_pieces_reads_an_open_file_in_blocks(tmp_path) -> None:
    # The service streams programs with rewrite_pieces(handle, ...): same bytes as the lines.
    from ncpost.gcode.engine import rewrite_pieces

    master = tmp_path / "m.nc"
    master.write_text("%\r\nO1\r\nG90 G0 X1.\r\n" + "G1 X2.5 Z1.\r\n" * 9000 + "M30\r\n%\r\n",
                      newline="")
    with open(master, newline="") as handle:
        pieces = list(rewrite_pieces(handle, Decimal("0.0016"), profile("fanuc"), header="(H)"))
    with open(master, newline="") as handle:
        lines = list(rewrite_lines(handle, Decimal("0.0016"), profile("fanuc"), header="(H)"))
    assert "".join(pieces) == "".join(lines)
    assert len(pieces) < len(lines) / 100

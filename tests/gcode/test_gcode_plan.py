"""A master's plan renders exactly what the streaming rewriter writes (or refuses the same way),
and the service's plan cache sees every change of the master file."""

from __future__ import annotations

import hashlib
import io
import os
import time
from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.gcode_programs import programs as dialect_programs
from support.gcode_programs import sinumerik_programs

from ncpost.errors import BadInput
from ncpost.gcode import ENCODING, ERRORS
from ncpost.gcode.engine import rewrite_pieces
from ncpost.gcode.plan import PlanCache, build_plan
from ncpost.loop.drop import drop_program, program_for
from ncpost.loop.master import MasterRefused, master_file
from ncpost.loop.store import DecisionRow
from ncpost.profile import profile_from_dict

HEADER = {"fanuc": "(NCPOST PART=7)", "linuxcnc": "(NCPOST PART=7)",
          "sinumerik": "; NCPOST PART=7"}
# Lines mixed into generated programs: arcs and centres (G90.1), G91, values without a point,
# offset words, calls, expressions: what takes the slow path, shifts I, or refuses.
EXTRA = {
    "fanuc": ["G2 X{v} Z-1. I1. K0.", "G90.1", "G91.1", "G91 G1 X1.", "G90 G0 X{v}",
              "X10", "G0 X-0020", "G92 X0.", "G10 L2 P1 X0.", "M98 P100", "X#1", "G0 X[#1]",
              "G53 G0 X300.", "G28 U0."],
    "linuxcnc": ["G2 X{v} Z-1 I1 K0", "G90.1", "G91.1", "G91 G1 X1", "G90 G0 X{v}", "G7",
                 "G8", "G92 X0", "o100 call", "X#1", "G0 X[#1+1]", "G53 G0 X300"],
    "sinumerik": ["G2 X{v} Z-1 I1 K0", "G2 X=AC({v}) Z1 I=AC(1) K0", "G91 G1 X1", "DIAMON",
                  "DIAMOF", "DIAM90", "TRANS X1", "L100", "X=R1", "G0 SUPA X300"],
}
PROFILES = {
    "fanuc": [{}, {}, {"diameter_mode": True}, {"offset_words": "pass"},
              {"strategy": "work-shift"}, {"no_decimal_point": "calculator"},
              {"no_decimal_point": "increments"},
              {"no_decimal_point": "increments", "increment": 0.0005}],
    "linuxcnc": [{}, {}, {"diameter_mode": True}, {"offset_words": "pass"},
                 {"strategy": "work-shift"}],
    "sinumerik": [{}, {}, {"diameter_mode": True}, {"offset_words": "pass"},
                  {"strategy": "work-shift"}],
}


def profile(dialect: str, nc: dict):
    return profile_from_dict({"nc": {"dialect": dialect, **nc}})


# made once (a strategy made inside a draw is validated anew on every draw: slow)
DIALECT = st.sampled_from(sorted(EXTRA))
PROGRAMS = {dialect: dialect_programs(dialect) for dialect in EXTRA}
SINUMERIK_PROGRAMS = sinumerik_programs()
EXTRA_LINE = {dialect: st.sampled_from(lines) for dialect, lines in EXTRA.items()}
PROFILE = {dialect: st.sampled_from(nc) for dialect, nc in PROFILES.items()}


@st.composite
def cases(draw: st.DrawFn) -> tuple[str, dict, bytes]:
    dialect = draw(DIALECT)
    text = draw(SINUMERIK_PROGRAMS if dialect == "sinumerik" and draw(st.booleans())
                else PROGRAMS[dialect])
    eol = "\r\n" if text.endswith("\r\n") else "\n"
    lines = text.split(eol)[:-1]
    for _ in range(draw(st.integers(0, 4))):
        extra = draw(EXTRA_LINE[dialect]).format(v=f"{draw(st.integers(0, 99))}.5")
        lines.insert(draw(st.integers(1, len(lines) - 1)), extra)
    end = "" if draw(st.integers(0, 5)) == 0 else eol  # "": the last line is not ended
    master = (eol.join(lines) + end).encode(ENCODING, ERRORS)  # \udcff: a raw byte 0xff
    return dialect, draw(PROFILE[dialect]), master


offsets = st.one_of(
    st.just(Decimal(0)),
    st.decimals(min_value="-0.05", max_value="0.05", places=4),
    st.decimals(min_value="-0.002", max_value="0.002", places=6),  # more decimals than values
    st.sampled_from([Decimal("0.001"), Decimal("-0.0005"), Decimal("1.5"), Decimal("-20")]),
)


def streamed(master: bytes, offset: Decimal, prof, header: str) -> bytes | str:
    handle = io.StringIO(master.decode(ENCODING, ERRORS), newline="")
    try:
        pieces = rewrite_pieces(handle, offset, prof, source="m.nc", header=header)
        return "".join(pieces).encode(ENCODING, ERRORS)
    except BadInput as exc:
        return "refused: " + exc.one_line()


def rendered(master: bytes, offset: Decimal, prof, header: str) -> bytes | str | None:
    plan = build_plan(master, prof, source="m.nc")
    if plan is None:
        return None
    try:
        return plan.render(offset, header)
    except BadInput as exc:
        return "refused: " + exc.one_line()


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases(), st.lists(offsets, min_size=1, max_size=3))
def test_a_plan_renders_the_streaming_bytes_or_refusal(case, offsets: list[Decimal]) -> None:
    dialect, nc, master = case
    prof = profile(dialect, nc)
    plan = build_plan(master, prof, source="m.nc")
    for offset in offsets:  # one plan, many offsets: nothing of one render leaks into the next
        expected = streamed(master, offset, prof, HEADER[dialect])
        if plan is None:  # only where the brief's fallback applies: stream these
            assert nc.get("strategy") == "work-shift" or (
                nc.get("no_decimal_point") == "increments"
                and streamed(master, Decimal(0), prof, HEADER[dialect]).startswith("refused")
            )
            continue
        try:
            got: bytes | str = plan.render(offset, HEADER[dialect])
        except BadInput as exc:
            got = "refused: " + exc.one_line()
        assert got == expected


def test_plans_cover_slow_path_values_centres_and_increments() -> None:
    fanuc = profile("fanuc", {"no_decimal_point": "increments"})
    master = b"%\nO1\nG90 G18 G0 X10 Z0.\nG2 X12.5 Z-1. I1. K0. M8\nX0020\nM30\n%\n"
    linuxcnc = profile("linuxcnc", {})
    centres = b"G90 G18 G0 X10 Z0\nG90.1 G2 X12.5 Z-1 I11 K0 M8\nM2\n"
    for offset in ("0.002", "-0.011", "0"):
        for prof, program in ((fanuc, master), (linuxcnc, centres)):
            assert rendered(program, Decimal(offset), prof, "(H)") == streamed(
                program, Decimal(offset), prof, "(H)")
    assert rendered(master, Decimal("0.002"), fanuc, "(H)") == (
        b"%\nO1\n(H)\nG90 G18 G0 X12 Z0.\nG2 X12.502 Z-1. I1. K0. M8\nX0022\nM30\n%\n"
    )
    assert rendered(centres, Decimal("0.002"), linuxcnc, "(H)") == (
        b"(H)\nG90 G18 G0 X10.002 Z0\nG90.1 G2 X12.502 Z-1 I11.002 K0 M8\nM2\n"
    )
    assert rendered(master, Decimal("0.0005"), fanuc, "(H)") == (
        "refused: m.nc:3: offset 0.0005 is not a whole number of increments (0.001 mm, "
        "nc.increment) for X10"
    )


def test_non_ascii_comments_keep_the_byte_positions_right() -> None:
    prof = profile("linuxcnc", {})
    master = "G90 G18 G0 X1.5 (\u00d8 \u2713)\n(\U0001f600) G1 X2.25\n".encode() + b"(\xff)\nM2\n"
    assert rendered(master, Decimal("0.01"), prof, "(H)") == (
        "(H)\nG90 G18 G0 X1.51 (\u00d8 \u2713)\n(\U0001f600) G1 X2.26\n".encode()
        + b"(\xff)\nM2\n"
    )


def test_refusals_are_kept_in_the_plan() -> None:
    prof = profile("fanuc", {})
    master = b"G90 G0 X1.\nG92 X0.\nM30\n"
    plan = build_plan(master, prof, source="m.nc")
    assert plan is not None and plan.refusal is not None
    for _ in range(2):  # every time
        with pytest.raises(BadInput) as refused:
            plan.render(Decimal("0.004"), "(H)")
        assert "refused: " + refused.value.one_line() == streamed(
            master, Decimal("0.004"), prof, "(H)")


def test_a_plan_too_big_streams_instead() -> None:
    prof = profile("fanuc", {})
    master = b"G90 G0 X1.\n" + b"G1 X1.2345 Z0.\n" * 200 + b"M30\n"
    plan = build_plan(master, prof)
    assert plan is not None and plan.nbytes > len(master)
    assert build_plan(master, prof, max_bytes=len(master) + 10) is None  # plan too big
    assert build_plan(master, prof, max_bytes=len(master) - 1) is None  # master too big


# --- the service's cache ------------------------------------------------------------------
def decision(offset: str) -> DecisionRow:
    return DecisionRow(part=3, final=True, measured=9.435, error=0.0, applied=0.0,
                       compensation_next=float(offset), offset_next=Decimal(offset),
                       action="adjust", reason="", law_state={"law": "smtilc"}, in_force=0.0,
                       oot_run=0, drop_status="pending")


def streamed_program(prof, master: Path, row: DecisionRow) -> bytes:
    return b"".join(program_for(prof, master_file(prof, master), row, "smtilc"))


def drop(prof, master: Path, jobs: Path, row: DecisionRow, plans: PlanCache) -> bytes:
    name, sha = drop_program(prof, master_file(prof, master, plans), jobs, row, "smtilc")
    data = (jobs / name).read_bytes()
    assert hashlib.sha256(data).hexdigest() == sha
    assert data == streamed_program(prof, master, row)  # exact bytes, from the file as it is
    return data


def test_the_cache_sees_every_change_of_the_master(tmp_path: Path) -> None:
    prof = profile("fanuc", {})
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    master = tmp_path / "master.nc"
    master.write_bytes(b"%\nO1\nG90 G0 X10.\nG1 X11.5\nM30\n%\n")
    plans = PlanCache(racy_ns=0)  # trust the timestamps at once (not only after 2 s)
    row = decision("0.004")
    first = drop(prof, master, jobs, row, plans)
    assert b"X10.004" in first and plans.builds == 1
    drop(prof, master, jobs, decision("-0.01"), plans)
    assert plans.builds == 1  # the same content: no new plan

    # same size, mtime put back: ctime still changes
    stat = master.stat()
    time.sleep(0.05)  # past the file system's timestamp tick
    master.write_bytes(b"%\nO1\nG90 G0 X20.\nG1 X11.5\nM30\n%\n")
    os.utime(master, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert master.stat().st_size == stat.st_size
    assert master.stat().st_mtime_ns == stat.st_mtime_ns
    assert b"X20.004" in drop(prof, master, jobs, row, plans) and plans.builds == 2

    master.write_bytes(b"%\nO1\nG90 G0 X30.\nG1 X11.5 Z1.\nM30\n%\n")  # another size
    assert b"X30.004" in drop(prof, master, jobs, row, plans) and plans.builds == 3

    master.write_bytes(b"%\nO1\nG90 G0 X30.\nG92 X0.\nM30\n%\n")  # now refused
    before = {path.name: path.read_bytes() for path in jobs.iterdir()}
    for _ in range(2):
        with pytest.raises(MasterRefused, match=r"master.nc:4: G92"):
            drop_program(prof, master_file(prof, master, plans), jobs, row, "smtilc")
    assert {path.name: path.read_bytes() for path in jobs.iterdir()} == before


def test_recent_changes_are_hashed_again_and_settings_are_part_of_the_key(tmp_path) -> None:
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    master = tmp_path / "master.nc"
    master.write_bytes(b"G90 G0 X10.\nM30\n")
    plans = PlanCache()  # the file was just written: its timestamps vouch for nothing yet
    prof = profile("fanuc", {})
    drop(prof, master, jobs, decision("0.004"), plans)
    stat = master.stat()
    master.write_bytes(b"G90 G0 X20.\nM30\n")  # maybe within the same timestamp tick
    os.utime(master, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert b"X20.004" in drop(prof, master, jobs, decision("0.004"), plans)
    builds = plans.builds
    diameter = profile("fanuc", {"diameter_mode": True})
    assert b"X20.008" in drop(diameter, master, jobs, decision("0.004"), plans)
    assert plans.builds == builds + 1


def test_a_master_too_big_for_a_plan_is_streamed(tmp_path: Path) -> None:
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    master = tmp_path / "master.nc"
    master.write_bytes(b"G90 G0 X10.\n" + b"G1 X10.25 Z1.\n" * 100 + b"M30\n")
    plans = PlanCache(max_bytes=1000)
    prof = profile("fanuc", {})
    assert plans.plan(prof, master) is None
    assert b"X10.254" in drop(prof, master, jobs, decision("0.004"), plans)
    assert plans.builds == 0  # not even tried: the file alone is bigger than the limit

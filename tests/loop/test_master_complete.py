"""A master is used only when complete and settled: the program end check per dialect (with
LinuxCNC's own interpreter as the oracle), the settle interval on an injected clock, and the
re-check after rendering."""

from __future__ import annotations

import hashlib
import shutil
from decimal import Decimal
from pathlib import Path

import pytest
from support.gcode import run_rs274
from support.run import ROOT

from ncpost.gcode.program_end import missing_end
from ncpost.loop.drop import drop_program
from ncpost.loop.master import MasterRefused, MasterUnsettled, MasterWatch, master_file
from ncpost.loop.store import DecisionRow, DropStatus
from ncpost.profile import profile_from_dict

SAMPLES = {
    "fanuc": ["insert_35deg_fanuc.nc", "edge/fanuc_styles.nc", "edge/refused_rotation.nc"],
    "sinumerik": ["insert_35deg_sinumerik.mpf", "edge/sinumerik_modes.mpf"],
    "linuxcnc": ["insert_35deg_linuxcnc.ngc", "edge/linuxcnc_lathe.ngc",
                 "edge/linuxcnc_subroutine.ngc"],
}
CASES = [(d, name) for d, names in SAMPLES.items() for name in names]
GARBAGE = [b"G1 X5.\n", b"N9999 G0 X20.\n", b"\x00\x00\x00", b"M30\nG0 X1.\n", b"(CUT"]


def sample(name: str) -> bytes:
    return (ROOT / "sample_programs" / name).read_bytes()


@pytest.mark.parametrize(("dialect", "name"), CASES)
def test_every_sample_is_complete_and_no_line_cut_is(dialect: str, name: str) -> None:
    data = sample(name)
    assert missing_end(dialect, data) is None
    lines = data.splitlines(keepends=True)
    for k in range(len(lines)):  # cut after every line
        assert missing_end(dialect, b"".join(lines[:k])) is not None, (name, k)


@pytest.mark.parametrize(("dialect", "name"), CASES)
def test_a_byte_cut_is_refused_unless_only_the_last_line_ending_is_missing(
        dialect: str, name: str) -> None:
    data = sample(name)
    body = data.rstrip(b"\r\n \t")
    for k in range(len(data)):
        cut = data[:k]
        if missing_end(dialect, cut) is None:
            assert cut.rstrip(b"\r\n \t") == body, (name, k)


@pytest.mark.parametrize(("dialect", "name"), CASES)
@pytest.mark.parametrize("garbage", GARBAGE)
def test_anything_after_the_end_is_refused(dialect: str, name: str, garbage: bytes) -> None:
    assert missing_end(dialect, sample(name) + garbage) is not None


@pytest.mark.parametrize(("dialect", "program", "complete"), [
    ("fanuc", b"G90 G0 X1.\nM30\n", True),
    ("fanuc", b"G90 G0 X1.\nM02;\n", True),
    ("fanuc", b"G90 G0 X1.\nN10G80M30\n", True),  # packed words
    ("fanuc", b"G90 G0 X1.\nM30 (END)\n", True),
    ("fanuc", b"G90 G0 X1.\nM30 (END\n", False),  # cut in the comment
    ("fanuc", b"G90 G0 X1.\nM3\n", False),  # spindle on, not the end
    ("fanuc", b"G90 G0 X1.\nM300\n", False),
    ("fanuc", b"G90 G0 X1.\n/M30\n", False),  # block delete may skip it
    ("fanuc", b"%\nG90 G0 X1.\nM30\n", False),  # the closing % is missing
    ("fanuc", b"%\nG90 G0 X1.\nM30\n%\n", True),
    ("fanuc", b"G90 G0 X1.\nM30\n%\n", True),  # the end of record alone
    ("fanuc", b"%\nG90 G0 X1.\nM30\n%\n%\n", False),
    ("fanuc", b"%\nO1\nG90 X1.\nM30\nO2\nG90 X2.\nM99\n%\n", True),  # a tape, two programs
    ("fanuc", b"", False),
    ("fanuc", b"\n\n  \n", False),
    ("sinumerik", b"G90 G0 X1\nM30\n", True),
    ("sinumerik", b"G90 G0 X1\nn10 m2 ; end\n", True),
    ("sinumerik", b"G90 G0 X1\nENDE: M17\n", True),
    ("sinumerik", b"G90 G0 X1\nRET\n", True),
    ("sinumerik", b"G90 G0 X1\nDIAM90\n", False),
    ("sinumerik", b'G90 G0 X1\nMSG("M30")\n', False),  # M30 in a string
    ("sinumerik", b"%_N_A_MPF\nG90 G0 X1\n", False),
    ("linuxcnc", b"G90 G0 X1\nm 3 0\n", True),  # spaces anywhere
    ("linuxcnc", b"%\nG90 G0 X1\n%\n", True),  # demarcated by %
    ("linuxcnc", b"%\nG90 G0 X1\nM2\n", False),  # rs274 warns: percent sign missing
    ("linuxcnc", b"G90 G0 X1\n(M2)\n", False),
    ("linuxcnc", b"G90 G0 X1\no<m30> call\n", False),
])
def test_program_ends(dialect: str, program: bytes, complete: bool) -> None:
    assert (missing_end(dialect, program) is None) is complete, missing_end(dialect, program)


# --- LinuxCNC's interpreter agrees --------------------------------------------------------------
RS274 = shutil.which("rs274")


def rs274_ends(program: bytes, folder: Path) -> bool:
    """rs274 runs the file to a program end (M2/M30) or its closing %, without an error."""
    path = folder / "p.ngc"
    path.write_bytes(program)
    done = run_rs274(RS274, path, timeout=30)  # type: ignore[arg-type]
    ended = "PROGRAM_END()" in done.stdout or "FINISH()" in done.stdout
    return done.returncode == 0 and ended


@pytest.mark.skipif(RS274 is None, reason="rs274 not installed (Debian package linuxcnc-uspace)")
@pytest.mark.slow
@pytest.mark.parametrize("name", ["insert_35deg_linuxcnc.ngc", "edge/linuxcnc_lathe.ngc"])
def test_what_is_complete_is_run_to_its_end_by_rs274(name: str, tmp_path: Path) -> None:
    """A cut LinuxCNC program the check accepts, rs274 runs to its end; and the cuts it
    refuses include every one rs274 fails on (checked at every line, a few bytes apart)."""
    data = sample(name)
    lines = data.splitlines(keepends=True)
    cuts = {len(b"".join(lines[:k])) for k in range(0, len(lines) + 1, 7)}
    cuts |= set(range(len(data) - 12, len(data) + 1))
    for cut in sorted(cuts):
        program = data[:cut]
        if missing_end("linuxcnc", program) is None:
            assert rs274_ends(program, tmp_path), cut
        elif not rs274_ends(program, tmp_path):
            continue  # refused by both
        else:  # rs274 runs it; we are stricter only for a % file without its closing %
            assert program.lstrip().startswith(b"%") and not program.rstrip().endswith(b"%")


# --- settled, and re-checked after rendering ------------------------------------------------
class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def fanuc() -> object:
    return profile_from_dict({"nc": {"dialect": "fanuc"}})


@pytest.mark.parametrize("chunk", [1, 7, 64, 1000, 4096])
def test_a_master_copied_in_chunks_is_never_used_before_it_is_whole(tmp_path: Path,
                                                                     chunk: int) -> None:
    """While the copy goes on, the watch gives nothing: the content changes (not settled) or a
    pause outlasts the settle interval and the prefix has no end (refused)."""
    full = sample("insert_35deg_fanuc.nc")
    master = tmp_path / "master.nc"
    master.write_bytes(b"")
    clock = Clock()
    watch = MasterWatch(master, 2.0, clock=clock, wall=lambda: 0.0)  # file ages say nothing
    profile = fanuc()
    step = max(chunk, len(full) // 40)  # at most ~40 looks per copy
    for end in range(step, len(full), step):
        master.write_bytes(full[:end])
        for pause in (0.1, 2.5):  # a short pause, and one longer than the settle interval
            clock.now += pause
            with pytest.raises((MasterUnsettled, MasterRefused)):
                watch.copy(profile)
    master.write_bytes(full)
    clock.now += 0.5
    with pytest.raises(MasterUnsettled) as waiting:
        watch.copy(profile)
    assert 1.4 < waiting.value.wait <= 2.0
    clock.now += 2.0
    copy = watch.copy(profile)
    assert copy.data == full and copy.sha256 == hashlib.sha256(full).hexdigest()
    assert copy.plan is not None and watch.builds == 1  # one plan, of the whole master


def test_an_old_master_is_settled_at_the_first_look(tmp_path: Path) -> None:
    master = tmp_path / "master.nc"
    master.write_bytes(sample("insert_35deg_fanuc.nc"))
    written = master.stat().st_ctime
    clock = Clock()
    assert MasterWatch(master, 2.0, clock=clock, wall=lambda: written + 3).copy(fanuc())
    with pytest.raises(MasterUnsettled):  # written a second ago: wait
        MasterWatch(master, 2.0, clock=clock, wall=lambda: written + 1).copy(fanuc())


def decision(offset: str) -> DecisionRow:
    return DecisionRow(part=3, final=True, measured=9.435, error=0.0, applied=0.0,
                       compensation_next=float(offset), offset_next=Decimal(offset),
                       action="compensate", reason="", law_state={"law": "smtilc"},
                       in_force=0.0, oot_run=0, drop_status=DropStatus.PENDING)


def test_a_master_changed_after_it_was_read_is_not_published(tmp_path: Path) -> None:
    master, jobs = tmp_path / "master.nc", tmp_path / "jobs"
    jobs.mkdir()
    full = sample("insert_35deg_fanuc.nc")
    master.write_bytes(full)
    clock = Clock()
    watch = MasterWatch(master, 2.0, clock=clock, wall=lambda: 0.0)
    with pytest.raises(MasterUnsettled):
        watch.copy(fanuc())
    clock.now += 2.0
    copy = watch.copy(fanuc())
    drop_program(fanuc(), copy, jobs, decision("0.004"), "smtilc")
    before = (jobs / "O1234.nc").read_bytes()
    master.write_bytes(full[: len(full) // 2])  # the copy starts again after our read
    with pytest.raises(MasterUnsettled, match="changed while the program was rendered"):
        drop_program(fanuc(), copy, jobs, decision("0.006"), "smtilc")
    assert [p.name for p in jobs.iterdir()] == ["O1234.nc"]
    assert (jobs / "O1234.nc").read_bytes() == before


def test_a_truncated_master_file_is_refused_by_drop_program(tmp_path: Path) -> None:
    master, jobs = tmp_path / "master.nc", tmp_path / "jobs"
    jobs.mkdir()
    master.write_bytes(sample("insert_35deg_fanuc.nc")[:4000])
    with pytest.raises(MasterRefused, match="incomplete"):
        drop_program(fanuc(), master_file(fanuc(), master), jobs, decision("0.004"), "smtilc")
    assert list(jobs.iterdir()) == []

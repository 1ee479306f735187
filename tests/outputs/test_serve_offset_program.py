"""`ncpost serve` with offset-program outputs: for each decision the program that sets the
feature's offset to base + offset, in the job folder, exactly once; the master is not
rewritten; several features each drop their own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from decimal import Decimal
from pathlib import Path

import pytest
from support.outputs import output_profile
from support.service import Serve, history, record_text, wait_until, write_record

from ncpost.gcode import header_comment
from ncpost.outputs import load_output
from ncpost.outputs.offset_program import render_offset_program

RESOLUTION = Decimal("0.0001")
OUTPUT = {"kind": "offset-program", "control": "fanuc", "type": "x-wear", "number": 3,
          "base": "0.5", "file": "O9001.nc"}
# two features, two controls' forms, two files
TWO = {"od1": OUTPUT,
       "od2": {"kind": "offset-program", "control": "sinumerik", "type": "length1-wear",
               "number": 4, "edge": 2, "base": "-0.25", "file": "OD2_OFFSET.SPF"}}


def expected(decision: dict, output: dict) -> bytes:
    offset = Decimal(str(decision["offset_next"])).quantize(RESOLUTION)
    header = header_comment(output["control"], decision["part"] + 1, Decimal(str(
        decision["compensation_next"])), offset, "smtilc", feature=decision["feature"])
    return render_offset_program(load_output(output, "o"), offset, RESOLUTION, header)


def dropped(serve: Serve, part: int, program: str) -> list[dict]:
    return [e for e in serve.events("drop") if e["part"] == part and e["program"] == program]


@pytest.mark.slow
def test_each_decision_drops_its_offset_program_once(tmp_path: Path) -> None:
    profile = output_profile(tmp_path, {"flank": OUTPUT})
    job = tmp_path / "jobs" / "O9001.nc"
    dimensions = ["9.4420", "9.4390", "9.4300", "9.4362"]
    with Serve(profile) as serve:
        for part, dimension in enumerate(dimensions, start=1):
            write_record(tmp_path / "inbox", f"{part:06d}.json", record_text(part, dimension))
            wait_until(lambda p=part: dropped(serve, p, "O9001.nc"),
                       what=f"the offset program for part {part + 1}")
            decided = history(tmp_path / "state")[-1]
            assert job.read_bytes() == expected(decided, OUTPUT)
        assert [e["program"] for e in serve.events("drop")] == ["O9001.nc"] * 4
    assert sorted(p.name for p in (tmp_path / "jobs").iterdir()) == ["O9001.nc"]
    before = job.stat().st_mtime_ns
    with Serve(profile) as serve:  # a restart drops nothing again: every decision is done
        wait_until(lambda: serve.events("start"))
        serve.stop()
        assert serve.events("drop") == []
    assert job.stat().st_mtime_ns == before
    assert {h["program"] for h in history(tmp_path / "state")} == {"O9001.nc"}


@pytest.mark.slow
def test_two_features_each_drop_their_own_offset_program(tmp_path: Path) -> None:
    profile = output_profile(tmp_path, TWO)
    # od1 reads high, od2 low: each feature's law moves its own offset its own way
    dimensions = {"od1": ["9.4420", "9.4410", "9.4385"], "od2": ["9.4290", "9.4310", "9.4330"]}
    with Serve(profile) as serve:
        for part in (1, 2, 3):
            for feature, output in TWO.items():
                write_record(tmp_path / "inbox", f"{part:06d}-{feature}.json",
                             record_text(part, dimensions[feature][part - 1], feature=feature))
                wait_until(lambda p=part, f=output["file"]: dropped(serve, p, f),
                           what=f"{feature}'s offset program for part {part + 1}")
                decided = [h for h in history(tmp_path / "state") if h["feature"] == feature]
                job = tmp_path / "jobs" / output["file"]
                assert job.read_bytes() == expected(decided[-1], output)
        assert serve.events("alarm") == []
    offsets = {h["feature"]: h["offset_next"] for h in history(tmp_path / "state")}
    assert offsets["od1"] < 0 < offsets["od2"]  # each moved by its own readings
    assert sorted(p.name for p in (tmp_path / "jobs").iterdir()) == sorted(
        o["file"] for o in TWO.values())
    programs = {(h["feature"], h["program"]) for h in history(tmp_path / "state")}
    assert programs == {("od1", "O9001.nc"), ("od2", "OD2_OFFSET.SPF")}


@pytest.mark.slow
def test_a_killed_offset_program_write_leaves_no_temp_file_at_the_next_start(
        tmp_path: Path) -> None:
    """An offset program's temp file, as a SIGKILL in the middle of its atomic write leaves it:
    removed at the next start; a file of the same shape that is not ours stays."""
    profile = output_profile(tmp_path, TWO)
    jobs = tmp_path / "jobs"
    ours = [jobs / ".O9001.nc.k2j4x8a1.tmp", jobs / ".OD2_OFFSET.SPF.q0w9e8r7.tmp"]
    for path in ours:
        path.write_text("%\nO9001\n(NCPOST PART=2")  # cut off mid-write
    other = jobs / ".O5000.nc.abcdefgh.tmp"  # another program's writer, not ours to remove
    other.write_text("%\n")
    with Serve(profile) as serve:
        removed = wait_until(lambda: serve.events("temporary_removed"), what="the removal")
        assert sorted(e["path"] for e in removed) == sorted(str(p) for p in ours)
    assert [p.exists() for p in ours] == [False, False]
    assert other.exists()


SLOW_WRITE = """
import os, signal, sys, time
from ncpost import fsutil
from ncpost.outputs import offset_program
real = fsutil.atomic_writer
def dying_writer(path, **kwargs):
    manager = real(path, **kwargs)
    handle = manager.__enter__()
    handle.write(b"%\\nO9001\\n")
    handle.flush()
    os.kill(os.getpid(), signal.SIGKILL)  # in the middle of the offset program's write
offset_program.atomic_write_bytes = lambda path, data: dying_writer(path)
from ncpost.cli import main
sys.argv = ["ncpost", *sys.argv[1:]]
main()
"""


@pytest.mark.slow
def test_a_sigkill_mid_write_leaves_a_temp_file_that_the_next_start_removes(
        tmp_path: Path) -> None:
    profile = output_profile(tmp_path, {"flank": OUTPUT})
    killer = tmp_path / "die_mid_write.py"
    killer.write_text(SLOW_WRITE)
    write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4420"))
    dying = subprocess.Popen([sys.executable, str(killer), "serve", "--profile", str(profile)],
                             stderr=subprocess.DEVNULL)
    assert dying.wait(60) == -signal.SIGKILL
    left = [p.name for p in (tmp_path / "jobs").iterdir()]
    assert len(left) == 1 and left[0].startswith(".O9001.nc.") and left[0].endswith(".tmp")
    with Serve(profile) as serve:  # the decision is pending: dropped now, the temp file gone
        wait_until(lambda: dropped(serve, 1, "O9001.nc"), what="the drop after the restart")
        assert [e["path"] for e in serve.events("temporary_removed")] == [
            str(tmp_path / "jobs" / left[0])]
    assert sorted(p.name for p in (tmp_path / "jobs").iterdir()) == ["O9001.nc"]
    assert os.path.exists(tmp_path / "jobs" / "O9001.nc")


@pytest.mark.slow
@pytest.mark.parametrize(("outputs", "key"), [
    ({"od1": OUTPUT, "od2": {**TWO["od2"], "file": "O9001.nc"}}, "feature.od2.output.file"),
    ({"od1": {"kind": "linuxcnc", "tool": 3, "ini": "cell.ini"},
      "od2": {"kind": "linuxcnc", "tool": 3, "ini": "cell.ini", "idle_timeout": 5}},
     "feature.od2.output.tool"),
])
def test_two_features_writing_the_same_thing_are_refused_at_start(tmp_path: Path, outputs,
                                                                   key) -> None:
    profile = output_profile(tmp_path, outputs)
    done = subprocess.run([sys.executable, "-m", "ncpost", "serve", "--profile", str(profile)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert key in done.stderr and "writes the same" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert list((tmp_path / "jobs").iterdir()) == []

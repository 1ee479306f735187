"""`ncpost serve` while the master is overwritten in place, in chunks with pauses (a slow copy
onto a share), as parts arrive: every program it drops is whole, the rewrite of one complete
master; the copies are alarmed, and the alarm clears once a good master is in."""

from __future__ import annotations

import contextlib
import io
import os
import threading
import time
from pathlib import Path

import pytest
from support.run import ROOT
from support.service import (
    Serve,
    program_header,
    record_text,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.gcode import ENCODING, ERRORS
from ncpost.gcode.engine import rewrite_pieces
from ncpost.profile import load_profile

MASTER_A = (ROOT / "sample_programs" / "insert_35deg_fanuc.nc").read_bytes()
MASTER_B = MASTER_A.replace(b"N280 G1 X9.3039 C50.0", b"N280 G1 X9.3139 C50.0")


def copy_in_place(path: Path, data: bytes, chunks: int, pause: float) -> None:
    """As `cp` onto an existing file does: truncate, then write piece by piece."""
    size = -(-len(data) // chunks)
    fd = os.open(path, os.O_WRONLY | os.O_TRUNC)
    try:
        for start in range(0, len(data), size):
            os.write(fd, data[start : start + size])
            time.sleep(pause)
    finally:
        os.close(fd)


def expected(profile: Path, master: bytes, program: bytes) -> bytes:
    """`program` as a rewrite of `master` at its header's offset (the header line left out)."""
    offset = program_header_of(program)[2]
    handle = io.StringIO(master.decode(ENCODING, ERRORS), newline="")
    return "".join(rewrite_pieces(handle, offset, load_profile(profile))).encode(ENCODING,
                                                                                  ERRORS)


def program_header_of(program: bytes) -> tuple:
    path = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path("/tmp")
    probe = path / f"ncpost-test-{os.getpid()}-{threading.get_ident()}.nc"
    probe.write_bytes(program)
    try:
        header = program_header(probe)
    finally:
        probe.unlink()
    assert header is not None, program[:200]
    return header


@pytest.mark.slow
@pytest.mark.parametrize(("chunks", "pause"), [(8, 0.12), (3, 0.3), (40, 0.02)])
def test_programs_dropped_while_the_master_is_copied_in_place_are_whole(
        tmp_path: Path, chunks: int, pause: float) -> None:
    profile = write_profile(tmp_path, service={"master_settle": 0.6, "hold_on": []})
    master, job, inbox = tmp_path / "master.nc", tmp_path / "jobs" / "O1234.nc", tmp_path / "inbox"
    master.write_bytes(MASTER_A)
    time.sleep(0.7)
    seen: dict[bytes, None] = {}
    done = threading.Event()

    def snapshot() -> None:  # every program that is in the job folder at some moment
        while not done.is_set():
            with contextlib.suppress(FileNotFoundError):
                seen[job.read_bytes()] = None
            time.sleep(0.002)

    def copier() -> None:
        for k in range(4):
            copy_in_place(master, MASTER_B if k % 2 == 0 else MASTER_A, chunks, pause)
            time.sleep(1.2)  # settled for a moment: programs from the new master drop

    parts = 50
    with Serve(profile) as serve:
        watcher = threading.Thread(target=snapshot)
        watcher.start()
        write_record(inbox, "000001.json", record_text(1, "9.4385"))
        wait_until(lambda: serve.events("drop"), what="the first program")
        copying = threading.Thread(target=copier)
        copying.start()
        try:
            for part in range(2, parts + 1):
                size = "9.4362" if part % 2 else "9.4338"  # the compensation keeps moving
                write_record(inbox, f"{part:06d}.json", record_text(part, size))
                time.sleep(0.13)
            copying.join()
            wait_until(lambda: (h := program_header(job)) and h[0] == parts + 1, timeout=20,
                       what="the last part's program")
        finally:
            done.set()
            watcher.join()
            copying.join()
        kinds = [e["kind"] for e in serve.events("alarm")]
        cleared = [e["kind"] for e in serve.events("alarm_cleared")]
    programs = list(seen)
    assert len(programs) >= 8  # programs from both masters, between the copies
    from_b = 0
    for program in programs:
        body = b"".join(line for line in program.splitlines(keepends=True)
                        if b"NCPOST PART=" not in line)
        fits = [m for m in (MASTER_A, MASTER_B) if body == expected(profile, m, program)]
        assert fits, f"not the rewrite of a whole master: ends {program[-60:]!r}"
        from_b += fits[0] is MASTER_B
    assert 0 < from_b < len(programs)  # both masters were used, each once it was whole
    assert "master_changing" in kinds and "master_changing" in cleared
    assert program_header(job)[0] == parts + 1 and master.read_bytes() == MASTER_A


@pytest.mark.slow
def test_a_truncated_master_alarms_and_the_alarm_clears_when_a_good_one_is_in(tmp_path):
    profile = write_profile(tmp_path)
    master, job, inbox = tmp_path / "master.nc", tmp_path / "jobs" / "O1234.nc", tmp_path / "inbox"
    master.write_bytes(MASTER_A)
    with Serve(profile) as serve:
        write_record(inbox, "000001.json", record_text(1, "9.4385"))
        wait_until(lambda: serve.events("drop"), what="the first program")
        good = job.read_bytes()
        master.write_bytes(MASTER_A[: len(MASTER_A) // 2])  # cut in half, and left so
        write_record(inbox, "000002.json", record_text(2, "9.4380"))
        wait_until(lambda: [e for e in serve.events("alarm") if e["kind"] == "master_refused"],
                   what="the refusal")
        time.sleep(0.5)
        assert job.read_bytes() == good
        (alarm,) = [e for e in serve.events("alarm") if e["kind"] == "master_refused"]
        assert "incomplete" in alarm["message"] and "master.nc" in alarm["message"]
        master.write_bytes(MASTER_A)
        wait_until(lambda: len(serve.events("drop")) == 2, what="part 2's program")
        assert "master_refused" in [e["kind"] for e in serve.events("alarm_cleared")]
    assert program_header(job)[0] == 3


@pytest.mark.slow
def test_a_refused_master_at_start_clears_without_a_part(tmp_path):
    profile = write_profile(tmp_path)
    master = tmp_path / "master.nc"
    master.write_bytes(MASTER_A[:3000])
    with Serve(profile) as serve:
        wait_until(lambda: serve.events("alarm"), what="the alarm")
        assert serve.events("alarm")[0]["kind"] == "master_refused"
        master.write_bytes(MASTER_A)
        wait_until(lambda: serve.events("alarm_cleared"), what="the alarm to clear")
    assert not (tmp_path / "jobs" / "O1234.nc").exists()  # no part, no program


@pytest.mark.slow
def test_master_ready_is_said_once_the_master_settled_and_a_master_being_written_still_alarms(
        tmp_path: Path) -> None:
    """What the demo waits for before its first part (a master it has just copied must not
    look like one being written); a reading that meets a master really being written still
    raises `master_changing`, and the new content is said ready once it has settled."""
    settle = 1.0
    profile = write_profile(tmp_path, service={"master_settle": settle, "hold_on": []})
    master, inbox = tmp_path / "master.nc", tmp_path / "inbox"
    master.write_bytes(MASTER_A)
    written = time.time()
    with Serve(profile) as serve:
        ready = wait_until(lambda: serve.events("master_ready"), what="master_ready")[0]
        assert time.time() - written >= settle  # not before it could have settled
        assert ready["master"] == str(master) and not serve.events("alarm")
        write_record(inbox, "000001.json", record_text(1, "9.4385"))
        wait_until(lambda: serve.events("drop"), what="the first program")
        assert not serve.events("alarm")  # the settled master: no false alarm
        master.write_bytes(MASTER_B)  # a new master being copied in
        write_record(inbox, "000002.json", record_text(2, "9.4362"))
        alarm = wait_until(lambda: serve.events("alarm"), what="master_changing")[0]
        assert alarm["kind"] == "master_changing" and alarm["part"] == 2
        again = wait_until(lambda: serve.events("master_ready")[1:], timeout=10,
                           what="the new master ready")[0]
        assert [e["kind"] for e in serve.events("alarm_cleared")] == ["master_changing"]
    assert again["sha256"] != ready["sha256"]
    assert program_header(tmp_path / "jobs" / "O1234.nc")[0] == 3

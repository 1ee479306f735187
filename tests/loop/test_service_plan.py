"""`ncpost serve` drops from the master's plan: every change of the master file is seen at the
next drop, and the program is byte for byte what the streaming rewriter writes."""

from __future__ import annotations

import io
import os
import time
from decimal import Decimal

import pytest
from support.service import (
    MASTER,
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


def check_program(profile_path, job, master) -> None:
    """The program without its header line is the master rewritten at the header's offset."""
    offset = program_header(job)[2]
    handle = io.StringIO(master.read_bytes().decode(ENCODING, ERRORS), newline="")
    expected = "".join(rewrite_pieces(handle, offset, load_profile(profile_path)))
    lines = job.read_bytes().splitlines(keepends=True)
    body = b"".join(line for line in lines if b"NCPOST PART=" not in line)
    assert body == expected.encode(ENCODING, ERRORS)


@pytest.mark.slow
def test_serve_sees_every_change_of_the_master(tmp_path) -> None:
    profile = write_profile(tmp_path)
    master, job = tmp_path / "master.nc", tmp_path / "jobs" / "O1234.nc"
    inbox = tmp_path / "inbox"
    time.sleep(2.1)  # old enough that the service trusts its timestamps from the start
    with Serve(profile) as serve:
        write_record(inbox, "000001.json", record_text(1, "9.4395"))
        wait_until(lambda: serve.events("drop"), what="first drop")
        check_program(profile, job, master)

        # same size, mtime put back as it was
        stat = master.stat()
        master.write_text(MASTER.replace("X9.4175", "X9.4275"))
        os.utime(master, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        assert (master.stat().st_size, master.stat().st_mtime_ns) == (stat.st_size,
                                                                       stat.st_mtime_ns)
        write_record(inbox, "000002.json", record_text(2, "9.4390"))
        wait_until(lambda: len(serve.events("drop")) == 2, what="second drop")
        check_program(profile, job, master)
        assert b"X9.42" in job.read_bytes()

        master.write_text(MASTER.replace("X9.41 Z-6.0", "X9.41 Z-6.25"))  # another size
        write_record(inbox, "000003.json", record_text(3, "9.4385"))
        wait_until(lambda: len(serve.events("drop")) == 3, what="third drop")
        check_program(profile, job, master)
        assert b"Z-6.25" in job.read_bytes()
    assert program_header(job)[0] == 4
    assert all(Decimal(e["offset"]) for e in serve.events("drop"))  # each one shifted X

"""Faults of the shop floor's runtime while `ncpost serve` runs: its stderr gone, its inbox
deleted or replaced, a hangup. After each the service still runs, alarms or says so, and
catches up by itself once the fault is gone."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys

import pytest
from support.service import program_header, record_text, wait_until, write_profile, write_record

from ncpost.loop.log import EventLog


def closed_pipe_stream() -> io.TextIOWrapper:
    """A text stream on a pipe whose reader is gone: every write is EPIPE (SIGPIPE is ignored
    in Python), as for `ncpost serve 2>&1 | tee` once tee died."""
    read, write = os.pipe()
    os.close(read)
    return open(write, "w", encoding="utf-8")  # noqa: SIM115


def closed_stream() -> io.StringIO:
    stream = io.StringIO()
    stream.close()
    return stream


@pytest.mark.parametrize("make_stream", [closed_pipe_stream, closed_stream])
def test_a_stderr_that_takes_no_more_lines_leaves_the_log_file_whole(tmp_path, make_stream):
    log_file = tmp_path / "ncpost.log"
    log = EventLog(log_file, stream=make_stream())
    for part in range(1, 4):
        log("record", part=part)
    log.close()
    lines = [json.loads(line) for line in log_file.read_text().splitlines()]
    # said once, before the line that found it; every line still in the file
    assert [e["event"] for e in lines] == ["log_stream_unwritable", "record", "record", "record"]
    assert [e["part"] for e in lines[1:]] == [1, 2, 3]
    assert lines[0]["detail"]


def test_serve_goes_on_when_its_stderr_pipe_breaks(tmp_path):
    profile = write_profile(tmp_path)
    log_file = tmp_path / "ncpost.log"
    read, write = os.pipe()
    serve = subprocess.Popen(
        [sys.executable, "-m", "ncpost", "serve", "--profile", str(profile), "--log-file",
         str(log_file)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=write,
        cwd=tmp_path)
    os.close(write)
    try:
        with open(read, encoding="utf-8") as reader:
            assert json.loads(reader.readline())["event"] == "master_ready"
        # the reader is gone: the next line to stderr is EPIPE
        job = tmp_path / "jobs" / "O1234.nc"
        for part in (1, 2):
            write_record(tmp_path / "inbox", f"{part:06d}.json", record_text(part, "9.4385"))
            wait_until(lambda n=part: (h := program_header(job)) and h[0] == n + 1,
                       what=f"the program for part {part + 1}")
        assert serve.poll() is None
    finally:
        serve.send_signal(signal.SIGTERM)
        assert serve.wait(10) == 0
    events = [json.loads(line)["event"] for line in log_file.read_text().splitlines()]
    assert events.count("log_stream_unwritable") == 1
    assert events.count("drop") == 2 and events[-1] == "stop"

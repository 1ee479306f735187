"""Faults of the shop floor's runtime while `ncpost serve` runs: its stderr gone, its inbox
deleted or replaced, a hangup. After each the service still runs, alarms or says so, and
catches up by itself once the fault is gone."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from decimal import Decimal
from pathlib import Path

import pytest
from support.service import (
    HEADER,
    MASTER,
    InProcessService,
    Serve,
    alarm_list,
    program_header,
    record_text,
    start_intake,
    wait_until,
    write_profile,
    write_record,
    x_values,
)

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


@pytest.mark.parametrize("stderr", ["reader gone", "closed"])
def test_serve_goes_on_when_its_stderr_takes_no_lines(tmp_path, stderr):
    profile = write_profile(tmp_path)
    log_file = tmp_path / "ncpost.log"
    command = [sys.executable, "-m", "ncpost", "serve", "--profile", str(profile), "--log-file",
               str(log_file)]
    if stderr == "closed":  # started by something that closed it (`2>&-`)
        serve = subprocess.Popen(["sh", "-c", 'exec "$@" 2>&-', "sh", *command],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 cwd=tmp_path)
    else:
        read, write = os.pipe()
        serve = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=write, cwd=tmp_path)
        os.close(write)
        with open(read, encoding="utf-8") as reader:
            assert json.loads(reader.readline())["event"] == "master_ready"
        # the reader is gone: the next line to stderr is EPIPE
    try:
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


# --- the inbox deleted, replaced or moved away while served ----------------------------------
def deleted(inbox: Path) -> Callable[[], None] | None:
    shutil.rmtree(inbox)
    return None  # the service makes it again, as at start


def deleted_and_made_again(inbox: Path) -> Callable[[], None] | None:
    shutil.rmtree(inbox)
    inbox.mkdir()  # by hand, without its rejected/
    return None


def replaced_by_a_file(inbox: Path) -> Callable[[], None] | None:
    shutil.rmtree(inbox)
    inbox.write_text("not a folder")
    return inbox.unlink  # until someone removes it, nothing can be made there


def moved_away(inbox: Path) -> Callable[[], None] | None:
    inbox.rename(inbox.with_name("inbox.old"))  # the watch follows the folder moved away
    inbox.mkdir()
    return None


def a_link_elsewhere(inbox: Path) -> Callable[[], None] | None:
    shutil.rmtree(inbox)
    elsewhere = inbox.with_name("share")
    (elsewhere / "rejected").mkdir(parents=True)
    inbox.symlink_to(elsewhere)
    return None


@pytest.mark.parametrize("observer", ["native", "polling"])
@pytest.mark.parametrize("fault", [deleted, deleted_and_made_again, replaced_by_a_file,
                                   moved_away, a_link_elsewhere])
def test_an_inbox_deleted_or_replaced_while_served_is_alarmed_and_watched_again(tmp_path,
                                                                               fault, observer):
    inbox, job = tmp_path / "inbox", tmp_path / "jobs" / "O1234.nc"

    def decided(part: int) -> None:
        wait_until(lambda: (h := program_header(job)) and h[0] == part + 1,
                   what=f"the program for part {part + 1}")

    service = {"observer": observer, "poll_interval": 0.1}
    # a poll lists the path: a folder made again at once (its inode number reused) is just
    # read as the old one, nothing to alarm
    unseen = observer == "polling" and fault is deleted_and_made_again
    with InProcessService(tmp_path, service=service) as served:
        write_record(inbox, "000001.json", record_text(1, "9.4385"))
        decided(1)
        wait_until(lambda: not (inbox / "000001.json").exists(), what="part 1 archived")
        undo = fault(inbox)
        if not unseen:
            wait_until(lambda: served.events("alarm"), what="the alarm")
        if undo is not None:
            undo()
        # at once, before the service may have looked again: taken all the same
        write_record(inbox, "000002.json", record_text(2, "9.4381"))
        decided(2)
        if unseen:
            return
        wait_until(lambda: served.events("alarm_cleared"), what="the alarm cleared")
        write_record(inbox, "000003.json", record_text(3, "9.4379"))
        decided(3)
        assert (inbox / "rejected").is_dir()
    [alarm] = alarm_list(tmp_path / "state", show_all=True)
    assert alarm["kind"] == "inbox_unavailable" and alarm["cleared_at"] is not None
    assert alarm["message"].startswith(f"{inbox}: ")
    assert [e["kind"] for e in served.events("alarm")] == ["inbox_unavailable"]
    assert served.events("inbox_watched")
    assert [e["part"] for e in served.events("decision")] == [1, 2, 3]


# --- signals: a pause, a hangup ----------------------------------------------------------------
def test_a_paused_service_catches_up_and_a_hangup_does_not_stop_it(tmp_path):
    profile = write_profile(tmp_path)
    job = tmp_path / "jobs" / "O1234.nc"
    with Serve(profile) as serve:
        assert serve.proc is not None
        serve.proc.send_signal(signal.SIGSTOP)  # paused (a debugger, a `kill -STOP`, Ctrl-Z)
        for part in (1, 2, 3):
            write_record(tmp_path / "inbox", f"{part:06d}.json", record_text(part, "9.4385"))
        serve.proc.send_signal(signal.SIGCONT)
        wait_until(lambda: (h := program_header(job)) and h[0] == 4, what="the program for 4")
        # the terminal it was started in hung up
        serve.proc.send_signal(signal.SIGHUP)
        wait_until(lambda: serve.events("signal_ignored"), what="the hangup told")
        write_record(tmp_path / "inbox", "000004.json", record_text(4, "9.4381"))
        wait_until(lambda: (h := program_header(job)) and h[0] == 5, what="the program for 5")
        assert serve.proc.poll() is None
        assert serve.stop() == 0
    assert serve.events("signal_ignored") == [
        {"ts": serve.events("signal_ignored")[0]["ts"], "event": "signal_ignored",
         "signal": "SIGHUP"}]
    assert [e["part"] for e in serve.events("decision")] == [1, 2, 3, 4]
    assert serve.events()[-1]["event"] == "stop"


# --- the state database replaced or emptied under the service ----------------------------------
def replaced_by_a_copy(db: Path) -> None:
    shutil.copy(db, db.with_name("copy.db"))  # a backup put back, `cp` over it
    os.replace(db.with_name("copy.db"), db)


def moved_away_db(db: Path) -> None:
    db.rename(db.with_name("old.db"))


def emptied(db: Path) -> None:
    os.truncate(db, 0)  # `> ncpost.db`


@pytest.mark.parametrize("fault", [replaced_by_a_copy, moved_away_db, emptied, Path.unlink])
def test_a_state_file_replaced_or_emptied_under_the_service_takes_no_more_records(tmp_path,
                                                                                 fault):
    inbox, job = tmp_path / "inbox", tmp_path / "jobs" / "O1234.nc"
    db = tmp_path / "state" / "ncpost.db"
    with InProcessService(tmp_path):
        write_record(inbox, "000001.json", record_text(1, "9.4385"))
        wait_until(lambda: (h := program_header(job)) and h[0] == 2, what="the program for 2")
    # started again: its first stop wrote every page into the file (as a while of serving does)
    with InProcessService(tmp_path) as served:
        dropped = job.read_text()
        fault(db)
        write_record(inbox, "000002.json", record_text(2, "9.4381"))
        wait_until(lambda: served.events("state_unwritable"), what="the state trouble told")
        assert served.thread.is_alive()
    # the record waits in the inbox for a service on the file that is there now; its
    # decision went nowhere, and no program was made from it
    assert (inbox / "000002.json").exists()
    assert job.read_text() == dropped
    assert served.events("decision") == []
    detail = served.events("state_unwritable")[0]["detail"]
    if fault is emptied and "malformed" in detail:  # SQLite may see it first, reading a page
        return
    why = "was emptied" if fault is emptied else "was replaced or removed"
    assert detail == (f"database: {db} {why} while the service had it open: restart the service "
                      "to use the file that is there now")


# --- the wall clock stepped: a bad record's mtime ahead of it -----------------------------------
@pytest.mark.parametrize("ahead", [1.0, 3600.0, 366 * 86400.0])
def test_a_bad_record_stamped_ahead_of_the_wall_clock_is_put_aside_after_settle(tmp_path,
                                                                                ahead):
    """The clock stepped back after the file was written (NTP), or a share's server clock is
    ahead: its mtime is in the future. It settles by this process's own clock all the same."""
    write_profile(tmp_path, service={"settle": 0.3, "hold_on": []})
    now = [1000.0]
    intake = start_intake(tmp_path, clock=lambda: now[0])
    try:
        pill = write_record(intake.inbox, "000001.json", "{not JSON")
        stamp = pill.stat().st_mtime + ahead
        os.utime(pill, (stamp, stamp))
        intake.run()
        assert pill.exists()  # maybe still being written: looked at again
        now[0] += 0.2
        intake.run()
        assert pill.exists()
        now[0] += 0.2  # left alone for 0.4 s > settle
        intake.run()
        assert not pill.exists()
        [alarm] = intake.alarms("bad_record")
        assert alarm.startswith("000001.json: ")
    finally:
        intake.close()


# --- a second service -----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("own", [(), ("--jobs", "jobs2")], ids=["same jobs", "own jobs"])
def test_a_second_serve_on_the_same_inbox_with_its_own_state_is_refused(tmp_path, own):
    """Each would take some of the records: two laws each learning from part of the parts."""
    profile = write_profile(tmp_path)
    (tmp_path / "jobs2").mkdir()
    job = tmp_path / "jobs" / "O1234.nc"
    with Serve(profile) as first:
        done = subprocess.run(
            [sys.executable, "-m", "ncpost", "serve", "--profile", str(profile), "--state",
             str(tmp_path / "state2"), *own], capture_output=True, text=True, timeout=60,
            cwd=tmp_path)
        assert done.returncode == 1
        assert done.stderr.strip().splitlines() == [
            "ncpost: error: RuntimeError: another `ncpost serve` is running on the inbox "
            f"{tmp_path / 'inbox'}"]
        write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4385"))
        wait_until(lambda: (h := program_header(job)) and h[0] == 2, what="the program for 2")
        assert first.stop() == 0
    # once the first is gone, the inbox is free
    with Serve(profile, "--state", str(tmp_path / "state2")) as second:
        assert second.stop() == 0


# --- the faults one after another, on one real service -------------------------------------------
def assert_master_with_x_shifted(program: str) -> None:
    """The master byte for byte but its header line and X values, each shifted by the
    header's OFFSET."""
    header = HEADER.search(program)
    assert header is not None
    offset = Decimal(header.group(3))
    lines = program.splitlines(keepends=True)
    assert lines.pop(2).startswith("(NCPOST PART=")
    master = MASTER.splitlines(keepends=True)
    assert [X_NUMBER.sub("X", line) for line in lines] == [X_NUMBER.sub("X", line)
                                                           for line in master]
    assert [x - m for x, m in zip(x_values(program), x_values(MASTER), strict=True)] == \
        [offset] * len(x_values(MASTER))


X_NUMBER = re.compile(r"X-?\d+\.\d*")


@pytest.mark.slow
def test_one_service_through_the_faults_one_after_another_loses_nothing(tmp_path):
    profile = write_profile(tmp_path)
    inbox, jobs, master = tmp_path / "inbox", tmp_path / "jobs", tmp_path / "master.nc"
    job = jobs / "O1234.nc"
    programs: dict[int, str] = {}

    def part(k: int, *, due: bool = True) -> None:
        write_record(inbox, f"{k:06d}.json", record_text(k, f"9.43{80 + k % 7}"))
        if due:
            take(k)

    def take(k: int) -> None:
        wait_until(lambda: (h := program_header(job)) and h[0] == k + 1,
                   what=f"the program for part {k + 1}")
        programs[k + 1] = job.read_text()

    with Serve(profile) as serve:
        assert serve.proc is not None
        part(1)
        serve.proc.send_signal(signal.SIGSTOP)
        part(2, due=False)
        part(3, due=False)
        serve.proc.send_signal(signal.SIGCONT)
        take(3)
        shutil.rmtree(jobs)  # the job folder gone (a share unmounted)
        part(4, due=False)
        wait_until(lambda: serve.events("drop_failed"), what="the drop failing")
        jobs.mkdir()
        take(4)
        inbox.rename(tmp_path / "inbox.old")  # the inbox moved away and made again
        inbox.mkdir()
        part(5)
        serve.proc.send_signal(signal.SIGHUP)
        part(6)
        master.write_text(MASTER[: MASTER.index("M30")])  # the master cut short
        part(7, due=False)
        wait_until(lambda: [e for e in serve.events("alarm") if e["kind"] == "master_refused"],
                   what="the master refused")
        assert program_header(job)[0] == 7  # the last good program stays
        master.write_text(MASTER)
        take(7)
        part(8)
        assert serve.stop() == 0
    raised = [e["kind"] for e in serve.events("alarm")]
    assert raised == ["jobs_unwritable", "inbox_unavailable", "master_refused"]
    assert len(serve.events("alarm_cleared")) == 3
    assert [e["part"] for e in serve.events("decision")] == list(range(1, 9))
    assert sorted(p.name for p in (tmp_path / "state" / "archive").glob("*.json")) == [
        f"{k:06d}.json" for k in range(1, 9)]
    # part 2 was decided while paused, before part 3: only the newest program was dropped
    assert sorted(inbox.glob("*.json")) == [] and sorted(programs) == [2, *range(4, 10)]
    for program in programs.values():
        assert_master_with_x_shifted(program)

"""A full state disk, for real: the state folder on a small tmpfs, filled to the last page.

The service alarms (`state_unwritable`), keeps every record in the inbox, retries with backoff
and goes on when there is room again, with exactly the decisions of a run that never ran out.
Needs root (to mount a tmpfs); skipped elsewhere.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sqlite3
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.service import (
    Intake,
    Serve,
    history,
    record_text,
    start_intake,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.loop.store import DB_NAME, Store


@contextlib.contextmanager
def small_disk(folder: Path, size: str = "4m") -> Iterator[Path]:
    """A tmpfs of `size` mounted on `folder` (created), unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    folder.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def fill(folder: Path, leave: int = 0, *, wal: str = "truncated") -> Path:
    """Fill the disk of `folder` up to `leave` bytes. The database's WAL is checkpointed first:
    truncated, the next commit needs new pages; kept ("reused"), SQLite writes the next
    commits over its old frames and needs none, so the disk runs out elsewhere first."""
    db = folder / DB_NAME
    if db.exists():
        with contextlib.closing(sqlite3.connect(db)) as conn:
            conn.execute(f"PRAGMA wal_checkpoint({'TRUNCATE' if wal == 'truncated' else 'FULL'})")
    filler = folder / "filler"
    with open(filler, "wb", buffering=0) as out:  # unbuffered: nothing left to flush at close
        chunk = b"\0" * 65536
        with contextlib.suppress(OSError):
            while out.write(chunk):
                pass
    stat = os.statvfs(folder)
    assert stat.f_bavail * stat.f_frsize < 65536  # full, to the last page or so
    if leave:
        os.truncate(filler, max(0, filler.stat().st_size - leave))
    return filler


class Clock:
    """The service's clock for retries, moved by the test."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def parts(n: int, start: int = 1) -> list[tuple[int, str]]:
    return [(k, f"9.43{60 + (k * 7) % 30:02d}") for k in range(start, start + n)]


def put(intake: Intake, records: list[tuple[int, str]]) -> None:
    for part, dim in records:
        write_record(intake.inbox, f"{part:06d}.json", record_text(part, dim))


def reference(tmp_path: Path, batches: list[list[tuple[int, str]]]) -> list[tuple]:
    clean = start_intake(tmp_path / "clean")
    try:
        for batch in batches:
            put(clean, batch)
            clean.run()
        return clean.decisions()
    finally:
        clean.close()


def test_a_full_state_disk_waits_with_backoff_and_loses_nothing(tmp_path):
    root = tmp_path / "shop"
    write_profile(root, service={"settle": 0, "hold_on": [], "drop_retry_min": 1,
                                 "drop_retry_max": 4})
    with small_disk(root / "state"):
        clock = Clock()
        intake = start_intake(root, clock=clock)
        try:
            put(intake, parts(2))
            intake.run()
            assert [d[0] for d in intake.decisions()] == [1, 2]
            filler = fill(root / "state")
            put(intake, parts(3, start=3))
            intake.run()
            assert intake.left_in_inbox() == ["000003.json", "000004.json", "000005.json"]
            [first] = intake.events("state_unwritable")
            assert "database or disk is full" in first["detail"] and first["retry_in"] == 1
            waits = []
            for step in (0.5, 0.5, 2, 4, 4):  # not before the retry time, then 1, 2, 4, 4 s
                clock.now += step
                intake.run()
                waits = [e["retry_in"] for e in intake.events("state_unwritable")]
            assert waits == [1, 2, 4, 4, 4]
            assert intake.left_in_inbox() == ["000003.json", "000004.json", "000005.json"]
            filler.unlink()  # room again
            clock.now += 4
            intake.run()
            assert intake.left_in_inbox() == []
            assert len(intake.events("state_writable")) == 1
            decided = intake.decisions()
            with Store(root / "state", create=False) as store:
                [alarm] = [a for a in store.alarms() if a.kind == "state_unwritable"]
            assert alarm.cleared_at is not None and "database or disk is full" in alarm.message
            assert sorted(p.name for p in (root / "state" / "archive").glob("*.json")) == [
                f"{k:06d}.json" for k in range(1, 6)]
        finally:
            intake.close()
    assert decided == reference(tmp_path, [parts(2), parts(3, start=3)])


@pytest.mark.slow
@pytest.mark.parametrize("leave", [0, 20_000, 150_000])
@pytest.mark.parametrize("wal", ["truncated", "reused"])
@pytest.mark.parametrize("layout", ["state apart", "inbox on the state disk"])
def test_the_disk_may_fill_at_any_step(tmp_path, leave, wal, layout):
    """With a little room left the disk fills somewhere inside a batch: in a commit, the drop's
    bookkeeping, the archive copy, an alarm file. Wherever it is, nothing is lost or doubled."""
    root = tmp_path / "shop"
    write_profile(root, service={"settle": 0, "hold_on": [], "drop_retry_min": 1,
                                 "drop_retry_max": 1, "max_out_of_tolerance_in_row": 2,
                                 **({"inbox": "state/inbox"} if layout != "state apart" else {})})
    batches = [parts(12), parts(25, start=13)]
    with small_disk(root / "state"):
        clock = Clock()
        (root / "state" / "inbox").mkdir()
        intake = start_intake(root, clock=clock)
        intake_inbox = root / "state" / "inbox" if layout != "state apart" else intake.inbox
        try:
            for part, dim in batches[0]:
                write_record(intake_inbox, f"{part:06d}.json", record_text(part, dim))
            intake.service.watcher.request_rescan()
            intake.run()
            filler = fill(root / "state", leave, wal=wal)
            for part, dim in batches[1]:
                with contextlib.suppress(OSError):  # the inbox itself may be full
                    write_record(intake_inbox, f"{part:06d}.json", record_text(part, dim))
            missing = [(p, d) for p, d in batches[1]
                       if not (intake_inbox / f"{p:06d}.json").exists()]
            for _ in range(3):
                clock.now += 1
                intake.run()
            filler.unlink()
            for part, dim in missing:  # what the full disk refused to the writer
                write_record(intake_inbox, f"{part:06d}.json", record_text(part, dim))
            for _ in range(3):
                clock.now += 1
                intake.run()
            assert sorted(p.name for p in intake_inbox.glob("*.json")) == []
            decided = intake.decisions()
            archive = root / "state" / "archive"
            assert sorted(p.name for p in archive.glob("*.json")) == [
                f"{k:06d}.json" for k in range(1, 38)]
            assert not list(archive.glob("bad/*"))
        finally:
            intake.close()
    assert decided == reference(tmp_path, batches)


@pytest.mark.slow
def test_serve_on_a_full_state_disk_stays_up_and_catches_up(tmp_path):
    """The real `ncpost serve`, its log file on the full disk too: it alarms on stderr, keeps
    the records, and when space comes back decides them all; SIGTERM then exits 0."""
    profile = write_profile(tmp_path, service={"drop_retry_min": 0.1, "drop_retry_max": 0.4})
    state = tmp_path / "state"
    with small_disk(state), Serve(profile, "--log-file", str(state / "ncpost.log")) as serve:
        write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4380"))
        wait_until(lambda: not (tmp_path / "inbox" / "000001.json").exists(), what="part 1")
        filler = fill(state)
        for k in (2, 3, 4):
            write_record(tmp_path / "inbox", f"{k:06d}.json", record_text(k, "9.4372"))
        wait_until(lambda: len(serve.events("state_unwritable")) >= 3, what="retries")
        assert serve.proc.poll() is None  # still running
        assert sorted(p.name for p in (tmp_path / "inbox").glob("*.json")) == [
            "000002.json", "000003.json", "000004.json"]
        filler.unlink()
        wait_until(lambda: len(serve.events("drop")) == 4, what="parts 2-4 after the space")
        wait_until(lambda: not list((tmp_path / "inbox").glob("*.json")), what="inbox empty")
        assert serve.stop() == 0
        assert [h["part"] for h in history(state)] == [1, 2, 3, 4]
        logged = (state / "ncpost.log").read_text()
        assert '"event": "state_writable"' in logged  # the log file caught up too


def test_enospc_is_what_the_kernel_says(tmp_path):
    """The fixture is a real full disk: a write there fails with ENOSPC."""
    with small_disk(tmp_path / "disk", "1m") as disk:
        fill(disk)
        with pytest.raises(OSError) as caught, open(disk / "more", "wb") as out:
            out.write(b"x" * 65536)
            out.flush()
        assert caught.value.errno == errno.ENOSPC


@pytest.mark.slow
def test_serve_started_on_a_full_state_disk_waits_for_room(tmp_path):
    """Started (or restarted by a supervisor) on a full disk, it waits instead of exiting 1."""
    profile = write_profile(tmp_path, service={"drop_retry_min": 0.1, "drop_retry_max": 0.4})
    state = tmp_path / "state"
    with small_disk(state):
        with Serve(profile) as serve:
            write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4380"))
            wait_until(lambda: not (tmp_path / "inbox" / "000001.json").exists(), what="part 1")
            assert serve.stop() == 0
        filler = fill(state)
        write_record(tmp_path / "inbox", "000002.json", record_text(2, "9.4372"))
        serve = Serve(profile).start(wait=False)
        try:
            wait_until(lambda: len(serve.events("state_unwritable")) >= 3, what="retries")
            assert serve.proc.poll() is None and not serve.events("start")
            filler.unlink()
            wait_until(lambda: serve.events("drop"), what="part 2 after the space")
            assert serve.stop() == 0
        finally:
            serve.__exit__()
        assert [h["part"] for h in history(state)] == [1, 2]

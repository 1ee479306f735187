"""The inbox watcher with real watchdog observers on a temp folder."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from watchdog.events import EventsLostEvent

from ncpost.loop.watcher import InboxWatcher


@pytest.fixture
def watched(tmp_path):
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    made: list[InboxWatcher] = []

    def start(**kwargs) -> InboxWatcher:
        watcher = InboxWatcher([inbox], **kwargs)
        watcher.start()
        made.append(watcher)
        return watcher

    yield inbox, start
    for watcher in made:
        watcher.stop()


def take_until(watcher: InboxWatcher, want: int, timeout: float = 3.0) -> list[Path]:
    got: list[Path] = []
    deadline = time.monotonic() + timeout
    while len(got) < want and time.monotonic() < deadline:
        watcher.wait(0.05)
        got += watcher.take()
    return got


def test_start_lists_what_is_already_there(watched):
    inbox, start = watched
    (inbox / "000001.json").write_text("{}")
    (inbox / ".000002.json.tmp").write_text("{")  # a writer's temporary: never a record
    (inbox / "notes.txt").write_text("x")
    watcher = start()
    assert [p.name for p in watcher.take()] == ["000001.json"]
    assert watcher.take() == []


@pytest.mark.slow
def test_native_reports_close_and_move_not_create(watched, tmp_path):
    inbox, start = watched
    watcher = start()
    watcher.take()
    handle = open(inbox / "000001.json", "w")  # noqa: SIM115  (created, still open: not ready)
    handle.write('{"part": 1')
    handle.flush()
    assert take_until(watcher, 1, timeout=0.5) == []
    handle.write("}")
    handle.close()
    assert [p.name for p in take_until(watcher, 1)] == ["000001.json"]

    tmp = inbox / ".000002.tmp"  # atomic writer: temp in the folder, then rename
    tmp.write_text("{}")
    os.replace(tmp, inbox / "000002.json")
    outside = tmp_path / "elsewhere.json"  # moved in from an unwatched folder
    outside.write_text("{}")
    os.replace(outside, inbox / "000003.json")
    assert sorted(p.name for p in take_until(watcher, 2)) == ["000002.json", "000003.json"]


def test_events_lost_rescans_the_folder(watched):
    inbox, start = watched
    watcher = start()
    watcher.take()
    (inbox / "000001.json").write_text("{}")
    take_until(watcher, 1)
    # What the inotify emitter queues on IN_Q_OVERFLOW, through the observer's own dispatch.
    watcher.observer.event_queue.put((EventsLostEvent(str(inbox)), watcher.watches[0]))
    assert [p.name for p in take_until(watcher, 1)] == ["000001.json"]


def test_polling_observer_sees_files_appear(watched):
    inbox, start = watched
    watcher = start(polling=True, poll_interval=0.05)
    watcher.take()
    tmp = inbox / ".x.tmp"
    tmp.write_text("{}")
    os.replace(tmp, inbox / "000001.json")
    assert [p.name for p in take_until(watcher, 1)] == ["000001.json"]


def test_entries_never_closed_after_writing_are_reported_when_created(watched, tmp_path):
    """A FIFO, a link, a directory get no close event: offered when they appear (so the
    service moves them aside), where a regular file still waits for its close."""
    inbox, start = watched
    watcher = start()
    watcher.take()
    os.mkfifo(inbox / "a.json")
    (inbox / "b.json").symlink_to(tmp_path)
    (inbox / "c.json").mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.rename(tmp_path / "elsewhere", inbox / "d.json")  # a directory moved in
    got = take_until(watcher, 4)
    assert sorted(p.name for p in got) == ["a.json", "b.json", "c.json", "d.json"]

"""Poison pills: whatever lands in the inbox, the service's intake stays alive, takes every entry
out of the inbox exactly once (archived, or quarantined with a `bad_record` alarm) and learns
from good records only. In-process: the real Service, watcher, SQLite file and folders."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.service import (
    Intake,
    Serve,
    record_text,
    start_intake,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.loop.archive import Archive
from ncpost.loop.store import Store
from ncpost.loop.watcher import InboxWatcher


@pytest.fixture
def intake(tmp_path: Path) -> Iterator[Intake]:
    made = start_intake(tmp_path)
    yield made
    made.close()


# --- the listed poison pills, one by one ---------------------------------------------------------
GOOD = {"part": 2, "dimension": 9.4372, "unit": "mm", "gauge": "MT60K-1",
        "measured_at": "2026-12-14T10:00:02.000Z", "raw": "+    9.4372  =A"}


def _record(**changes: object) -> str:
    return json.dumps({**GOOD, **changes})


def _raw_value(key: str, token: str) -> str:
    return _record(**{key: "@@"}).replace('"@@"', token)


def _fifo(path: Path) -> None:
    os.mkfifo(path)


def _socket(path: Path) -> None:
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(path))


def _device(path: Path) -> None:
    try:
        os.mknod(path, 0o600 | 0o020000, os.makedev(1, 3))  # /dev/null's numbers
    except PermissionError:
        pytest.skip("making a device node needs root")


def _text(text: str) -> Callable[[Path], None]:
    return lambda path: path.write_text(text)


def _symlink_to(target: str) -> Callable[[Path], None]:
    return lambda path: path.symlink_to(target)


def _symlink_to_dir(path: Path) -> None:
    (path.parent.parent / "somewhere").mkdir(exist_ok=True)
    path.symlink_to(path.parent.parent / "somewhere")


def _symlink_to_record(path: Path) -> None:
    outside = path.parent.parent / "outside.json"
    outside.write_text(_record())
    path.symlink_to(outside)


# (id, how to make the entry at the path, what the bad_record alarm must say)
PILLS = [
    ("fifo", _fifo, "not a regular file but a FIFO"),
    ("socket", _socket, "not a regular file but a socket"),
    ("device", _device, "not a regular file but a character device"),
    ("directory", lambda p: p.mkdir(), "not a regular file but a directory"),
    ("symlink-to-directory", _symlink_to_dir, "a symbolic link (links are not followed)"),
    ("symlink-to-dev-zero", _symlink_to("/dev/zero"), "a symbolic link"),
    ("symlink-to-a-record", _symlink_to_record, "a symbolic link"),
    ("part-2**63-1", _text(_record(part=9223372036854775807)), "key 'part': 9223372036854775807"),
    ("part-10**9", _text(_record(part=10**9)), "key 'part': 1000000000 is not a part number"),
    ("part-2**63", _text(_record(part=2**63)), "key 'part': 9223372036854775808 is not"),
    ("part-2**70", _text(_record(part=2**70)), "key 'part'"),
    ("part-5000-digits", _text(_raw_value("part", "7" * 5000)),
     "key 'part': a 5000-character number"),
    ("dimension-5000-digits", _text(_raw_value("dimension", "9" * 5000)),
     "key 'dimension': a 5000-character number"),
    ("nested-100000", _text("[" * 100_000 + "]" * 100_000), "larger than 65536 bytes"),
    ("nested-30000", _text("[" * 30_000 + "]" * 30_000), "nested too deep"),
    ("measured-at-overflow", _text(_record(measured_at="0001-01-01T00:00:00+14:00")),
     "key 'measured_at': '0001-01-01T00:00:00+14:00' is not a time that exists in UTC"),
    ("rejected-empty", _text(_record(dimension=None, rejected="")),
     "key 'rejected': must say why"),
    ("too-large", _text(_record(raw="x" * 70_000)), "larger than 65536 bytes"),
    ("nan", _text(_raw_value("dimension", "NaN")), "key 'dimension': 'NaN' is not a finite"),
    ("duplicate-key", _text(_record().replace('"unit": "mm"', '"unit": "mm", "unit": "inch"')),
     "key 'unit': the key appears twice"),
]


# A directory takes no hard link: it is renamed aside, and stopping the watcher (the restart)
# waits out watchdog's 0.5 s hold on that unpaired move: slow.
@pytest.mark.parametrize(("make", "says"), [
    pytest.param(*p[1:], id=p[0], marks=[pytest.mark.slow] if p[0] == "directory" else [])
    for p in PILLS])
def test_a_poison_pill_is_quarantined_once_and_the_next_part_is_decided(intake, make, says):
    write_record(intake.inbox, "000001.json", record_text(1, "9.4380"))
    pill = intake.inbox / "0000000002-000002.json"
    make(pill)
    write_record(intake.inbox, "000003.json", record_text(3, "9.4371"))
    intake.run()

    assert intake.left_in_inbox() == []
    assert [p.name for p in (intake.state / "archive" / "bad").iterdir()] == [pill.name]
    assert [d[0] for d in intake.decisions()] == [1, 3]
    [alarm] = intake.alarms("bad_record")
    assert alarm.startswith(f"{pill.name}: ") and says in alarm, alarm
    # the gap says what came for part 2, never "no reading came" when a bad record came
    [gap] = intake.events("part_gap")
    assert "no reading came" not in gap["detail"]
    again = intake.restart()  # a restart does not meet it again
    again.run()
    assert again.events("record_bad") == [] and again.left_in_inbox() == []
    again.close()


@pytest.mark.parametrize("make", [_fifo, _socket, _symlink_to("/dev/zero"),
                                  _text("not JSON")], ids=["fifo", "socket", "link", "file"])
def test_a_pill_put_aside_holds_up_no_later_record(tmp_path, make):
    """Quarantined by link + unlink, not a rename out of the watched inbox: watchdog held such
    an unpaired move 0.5 s, and every event queued behind it (the next record) with it."""
    inbox, bad = tmp_path / "inbox", tmp_path / "state" / "archive" / "bad"
    (inbox / "rejected").mkdir(parents=True)
    watcher = InboxWatcher([inbox, inbox / "rejected"])
    watcher.start()
    try:
        watcher.take()
        make(pill := inbox / "pill.json")
        wait_until(lambda: watcher.take(), what="the pill offered")
        began = time.monotonic()
        Archive(tmp_path / "state", inbox, log=lambda *a, **k: None).quarantine(pill)
        write_record(inbox, "000001.json", record_text(1, "9.4380"))
        wait_until(lambda: inbox / "000001.json" in watcher.take(), what="the record offered")
        assert time.monotonic() - began < 0.45  # held: 0.5 s at least
    finally:
        watcher.stop()
    assert [p.name for p in bad.iterdir()] == ["pill.json"] and not pill.exists()


def test_a_pill_linked_aside_before_a_crash_is_not_put_aside_twice(tmp_path):
    inbox, bad = tmp_path / "inbox", tmp_path / "state" / "archive" / "bad"
    inbox.mkdir()
    bad.mkdir(parents=True)
    _fifo(pill := inbox / "pill.json")
    os.link(pill, bad / "pill.json")  # the crash came between the link and the unlink
    Archive(tmp_path / "state", inbox, log=lambda *a, **k: None).quarantine(pill)
    assert [p.name for p in bad.iterdir()] == ["pill.json"] and not pill.exists()


def test_nothing_outside_the_inbox_is_touched(intake):
    """A link is moved aside as a link: what it points to stays as it was."""
    outside = intake.root / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("keep")
    (intake.inbox / "a.json").symlink_to(outside)
    (intake.inbox / "b.json").symlink_to(outside / "keep.txt")
    intake.run()
    assert (outside / "keep.txt").read_text() == "keep"
    bad = intake.state / "archive" / "bad"
    assert sorted((p.name, os.readlink(p)) for p in bad.iterdir()) == [
        ("a.json", str(outside)), ("b.json", str(outside / "keep.txt"))]


def test_a_huge_part_within_the_bound_neither_hangs_nor_holds_the_lock(intake):
    """Part 999999999 after part 1: a gap of a billion parts is told, not walked part by part
    while the write lock is held (`history`, `alarm ack`, `resume` then said "database is
    locked"). Whether such a part is learned is the part-number policy's business, not this."""
    write_record(intake.inbox, "000001.json", record_text(1, "9.4380"))
    intake.run()
    write_record(intake.inbox, "far.json", record_text(999_999_999, "9.4371"))
    intake.run(timeout=5)
    assert intake.left_in_inbox() == []
    with Store(intake.state, create=False) as store:
        store.ack(None, note="the lock is free")  # a write from another connection
        assert store.db.execute("SELECT COUNT(*) FROM readings").fetchone()[0] == 2


def test_a_name_that_is_not_utf8_is_just_a_name(intake):
    """Read and archived under its own bytes; shown with \\x escapes in the store and alarms."""
    inbox = os.fsencode(intake.inbox)
    with open(inbox + b"/\xff\xfe-000001.json", "w") as out:
        out.write(record_text(1, "9.4380"))
    with open(inbox + b"/\xff-bad.json", "w") as out:
        out.write("not JSON")
    intake.run()
    assert intake.left_in_inbox() == []
    assert [d[0] for d in intake.decisions()] == [1]
    archive = os.fsencode(intake.state / "archive")
    assert b"\xff\xfe-000001.json" in os.listdir(archive)
    assert os.listdir(archive + b"/bad") == [b"\xff-bad.json"]
    [alarm] = intake.alarms("bad_record")
    assert alarm.startswith("\\xff-bad.json: ")
    with Store(intake.state, create=False) as store:
        assert sorted(r["record"] for r in store.readings()) == [
            "\\xff-bad.json", "\\xff\\xfe-000001.json"]


def test_two_records_with_one_255_byte_name_are_both_archived(intake):
    path = intake.inbox / ("r" * 250 + ".json")  # no room for a writer's temp name: direct
    path.write_text(record_text(1, "9.4380"))
    intake.run()
    path.write_text(record_text(2, "9.4371"))  # different bytes, the same name
    intake.run()
    path.write_text(record_text(3, "9.4362"))
    intake.run()
    assert intake.left_in_inbox() == []
    assert [d[0] for d in intake.decisions()] == [1, 2, 3]
    archived = sorted(p.name for p in (intake.state / "archive").iterdir() if p.is_file())
    # cut to leave room for a temporary's ".<name>.XXXXXXXX.tmp" (a copy across disks)
    assert archived == ["r" * 234 + ".1.json", "r" * 234 + ".2.json", "r" * 236 + ".json"]
    texts = sorted(json.loads((intake.state / "archive" / n).read_text())["part"]
                   for n in archived)
    assert texts == [1, 2, 3]


def test_a_bad_record_with_a_readable_part_names_it_in_the_gap(intake):
    write_record(intake.inbox, "000001.json", record_text(1, "9.4380"))
    write_record(intake.inbox, "000002.json", _record(part=2, dimension="9.43"))
    write_record(intake.inbox, "mystery.json", "{ not json")
    write_record(intake.inbox, "000004.json", record_text(4, "9.4371"))
    intake.run()
    [gap] = intake.events("part_gap")
    assert gap["detail"] == (
        "no decision for parts 2-3 (2: bad: " + str(intake.inbox / "000002.json") +
        ": key 'dimension': must be a number; 3: no readable reading: 1 unreadable record "
        "came since the start)")
    [missing] = intake.alarms("part_missing")  # part 3: perhaps the unreadable one
    assert "no reading came" not in missing and "3: no readable reading" in missing


# --- the class: many hostile entries at once, and a run with only the good ones to compare ------
HOSTILE_VALUES = st.sampled_from([
    None, True, -1, 0, 10**9, 2**63, 2**70, -(2**63), 1e308, -1e308, 1e-320, "", " ", "x" * 2000,
    "0001-01-01T00:00:00+14:00", "9999-12-31T23:59:59-14:00", "2026-12-14T10:00:00", [], {},
    [[[]]], 9.4372, "mm", "inch", "cm", "fault: hostile", 10_001, -10_001,
])
FIELDS = ["part", "dimension", "unit", "gauge", "measured_at", "raw", "rejected", "extra"]
KINDS = ["record", "fields", "bytes", "fifo", "directory", "symlink-dir", "symlink-zero",
         "large", "deep", "digits", "not-utf8-name"]


@st.composite
def entries(draw: st.DrawFn) -> list[tuple[str, object]]:
    """A list of inbox entries: good records (parts in any order, duplicates) and hostile ones."""
    found: list[tuple[str, object]] = []
    for _ in range(draw(st.integers(1, 12))):
        kind = draw(st.sampled_from(KINDS))
        if kind == "record":
            found.append((kind, (draw(st.integers(1, 12)),
                                 draw(st.sampled_from(["9.4380", "9.4372", "9.4350"])))))
        elif kind == "fields":
            changes = draw(st.dictionaries(st.sampled_from(FIELDS), HOSTILE_VALUES, min_size=1,
                                           max_size=3))
            found.append((kind, changes))
        elif kind == "bytes":
            found.append((kind, draw(st.binary(max_size=60))))
        else:
            found.append((kind, None))
    return found


def _place(inbox: Path, index: int, kind: str, value: object, *, good_only: bool) -> bool:
    """Put entry `index` into the inbox; False if it is hostile (and `good_only` skips it)."""
    name = f"{index:04d}.json"
    path = inbox / name
    if kind == "record":
        part, dim = value  # type: ignore[misc]
        write_record(inbox, name, record_text(part, dim, measured_at=f"2026-12-14T10:00:"
                                                                     f"{index:02d}.000Z"))
        return True
    if good_only:
        return False
    if kind == "fields":
        path.write_text(json.dumps({**GOOD, **value}))  # type: ignore[dict-item]
    elif kind == "bytes":
        path.write_bytes(value)  # type: ignore[arg-type]
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    elif kind == "symlink-dir":
        path.symlink_to(inbox)
    elif kind == "symlink-zero":
        path.symlink_to("/dev/zero")
    elif kind == "large":
        path.write_text(_record(raw="y" * 100_000))
    elif kind == "deep":
        path.write_text("{\"a\": " * 20_000 + "1" + "}" * 20_000)
    elif kind == "digits":
        path.write_text(_raw_value("part", "1" * 5000))
    elif kind == "not-utf8-name":
        with open(os.fsencode(inbox) + b"/\xff" + name.encode(), "w") as out:
            out.write("\xff")
    return False


def _good_fields(changes: dict) -> bool:
    """A `fields` entry that is a valid record after all (a hostile value can be harmless)."""
    from ncpost.errors import BadInput
    from ncpost.gauge.records import parse_record

    try:
        parse_record(json.dumps({**GOOD, **changes}))
    except BadInput:
        return False
    return True


@pytest.mark.slow
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(batches=st.lists(entries(), min_size=1, max_size=3))
def test_hostile_inboxes_never_stop_the_intake(tmp_path_factory, batches):
    """Every entry ends archived or quarantined exactly once; the decisions are exactly those
    of a run that saw only the good records (nothing learned from a bad one)."""
    hostile = start_intake(tmp_path_factory.mktemp("hostile"))
    clean = start_intake(tmp_path_factory.mktemp("clean"))
    try:
        placed = 0
        index = 0
        for batch in batches:
            for kind, value in batch:
                index += 1
                if kind == "fields" and _good_fields(value):  # type: ignore[arg-type]
                    kind, value = "bytes", b"{}"  # keep the good ones to the `record` kind
                _place(hostile.inbox, index, kind, value, good_only=False)
                _place(clean.inbox, index, kind, value, good_only=True)
                placed += 1
            hostile.run()
            clean.run()
            assert hostile.left_in_inbox() == []
        assert hostile.decisions() == clean.decisions()
        names = hostile.moved_aside()
        assert len(names) == placed, names  # each exactly once: none lost, none twice
    finally:
        hostile.close()
        clean.close()


@pytest.fixture(autouse=True)
def _unblock_fifos(tmp_path: Path) -> Iterator[None]:
    """On code that still opens a FIFO to read it, open its other end so the thread ends."""
    yield
    for fifo in tmp_path.rglob("*"):
        with contextlib.suppress(OSError):
            if fifo.is_fifo():
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))


@pytest.mark.slow
def test_serve_survives_every_pill_at_start_and_while_running_and_restarts_clean(tmp_path):
    """The real `ncpost serve`: every listed pill in the inbox before it starts, the same kinds
    again while it runs (a FIFO, a link, a directory are never closed after writing: seen when
    created); it decides the good parts, stops on SIGTERM and starts again clean."""
    profile = write_profile(tmp_path, service={"settle": 0.2, "hold_on": []})
    inbox = tmp_path / "inbox"
    names = []
    for index, (name, make, _says) in enumerate(PILLS):
        if name == "device" and os.geteuid() != 0:
            continue
        path = inbox / f"{index:02d}-{name}.json"
        make(path)
        names.append(path.name)
    write_record(inbox, "000001.json", record_text(1, "9.4380"))
    with Serve(profile) as serve:
        wait_until(lambda: serve.events("drop"), what="part 1")
        late = {"fifo": _fifo, "directory": Path.mkdir, "dev-zero": _symlink_to("/dev/zero"),
                "rejected-empty": _text(_record(part=4, dimension=None, rejected="")),
                "part-2**71": _text(_record(part=2**71))}
        for name, make in late.items():
            make(inbox / f"late-{name}.json")
            names.append(f"late-{name}.json")
        write_record(inbox, "000002.json", record_text(2, "9.4372"))
        wait_until(lambda: len(serve.events("drop")) == 2, what="part 2")
        wait_until(lambda: not [p for p in inbox.iterdir() if p.name.endswith(".json")],
                   what="the inbox emptied", timeout=15)
        assert serve.stop() == 0  # a FIFO being opened once made it deaf to SIGTERM
        bad = serve.events("record_bad")
    assert sorted(e["record"] for e in bad) == sorted(names)
    assert sorted(p.name for p in (tmp_path / "state" / "archive" / "bad").iterdir()) == sorted(
        names)
    with Serve(profile) as again:
        time.sleep(1)
        assert again.stop() == 0
        assert again.events("record_bad") == [] and again.events("record_failed") == []

"""Process events through the inbox and the service, in this process (real store, real watcher,
real files): `ncpost event` writes the record, the service tells the law, keeps the event and
drops the changed program before the part it came before is ground; history and report show it."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path

import pytest
from support.service import (
    InProcessService,
    program_header,
    record_text,
    start_intake,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.loop.store import Store
from ncpost.process_events import EventKind, ProcessEvent, write_event
from ncpost.profile import load_profile
from ncpost.sim.report import run_from_state

WEAR = Decimal("0.00025")


class Running(InProcessService):
    def __init__(self, root: Path, law: str) -> None:
        super().__init__(root, law=law)
        self.root = root

    def __exit__(self, *exc: object) -> None:
        super().__exit__(*exc)
        self.service.close()

    def grind(self, parts: range, size) -> None:
        """Each part measured with the compensation of the program in the job folder."""
        for part in parts:
            header = program_header(self.root / "jobs" / "O1234.nc")
            com = Decimal(0) if header is None else header[1]
            write_record(self.root / "inbox", f"{part:06d}.json",
                         record_text(part, size(part) + com))
            wait_until(lambda p=part: (program_header(self.root / "jobs" / "O1234.nc")
                                       or (0,))[0] == p + 1, what=f"program for {part + 1}")


def worn(part: int) -> Decimal:
    return Decimal("9.435") + WEAR * (part - 1)


@pytest.mark.slow
def test_a_dressing_changes_the_program_before_the_dressed_part(tmp_path):
    with Running(tmp_path, "robust") as run:
        run.grind(range(1, 31), worn)
        before = program_header(tmp_path / "jobs" / "O1234.nc")
        assert before[0] == 31 and before[1] < Decimal("-0.004")  # following the wear
        done = subprocess.run([sys.executable, "-m", "ncpost", "event", "dress", "--inbox",
                               str(tmp_path / "inbox"), "--part", "31"],
                              capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 0, done.stderr
        told = wait_until(lambda: run.events("event"), what="the event")[0]
        after = program_header(tmp_path / "jobs" / "O1234.nc")
        # the program for part 31 now aims at the size the wheel had after the set-up
        assert after[0] == 31 and abs(after[1]) < Decimal("0.0010")
        assert told["program"] == "O1234.nc" and told["kind"] == "dress"
        assert Decimal(repr(told["compensation_next"])) == after[1]
        assert not list((tmp_path / "inbox").glob("event-*.json"))  # archived
        # the dressed part is ground with it and comes out good; the law learns from it
        run.grind(range(31, 33), lambda p: Decimal("9.435") + WEAR * (p - 31))
    with Store(tmp_path / "state", create=False) as store:
        events = store.events()
        finals = store.final_decisions()
    assert [(e["kind"], e["part"]) for e in events] == [("dress", 31)]
    assert finals[30].part == 31 and Decimal(repr(finals[30].applied)) == after[1]
    assert abs(Decimal("9.435") - Decimal(repr(finals[30].measured))) < Decimal("0.001")


def test_the_peers_ignore_events_and_the_state_survives_a_restart(tmp_path):
    with Running(tmp_path, "smtilc") as run:
        run.grind(range(1, 6), lambda p: Decimal("9.439"))
        before = (tmp_path / "jobs" / "O1234.nc").read_bytes()
        write_event(tmp_path / "inbox", ProcessEvent(EventKind.RESTART, datetime.now(UTC)))
        told = wait_until(lambda: run.events("event"), what="the event")[0]
        assert (told["part"], told["program"], told["action"]) == (6, None, "hold")
        assert (tmp_path / "jobs" / "O1234.nc").read_bytes() == before
    with Running(tmp_path, "robust") as run:  # the stored law, not the profile's, goes on
        assert run.service.law().name == "smtilc"


def test_a_robust_restart_event_is_kept_in_the_law_state_across_a_service_restart(tmp_path):
    with Running(tmp_path, "robust") as run:
        run.grind(range(1, 6), lambda p: Decimal("9.439"))
        write_event(tmp_path / "inbox", ProcessEvent(EventKind.RESTART, datetime.now(UTC), 6))
        wait_until(lambda: run.events("event"), what="the event")
        state = run.service.law().state()
    assert state["own"]["bank"] is None and state["own"]["learn_from"] == 6
    with Running(tmp_path, "robust") as run:
        assert run.service.law().state() == state


@pytest.mark.parametrize(("text", "words"), [
    ('{"event": "dressing", "at": "2026-12-15T06:00:00Z"}', "key 'event'"),
    ('{"event": "dress", "at": "2026-12-15T06:00:00Z", "part": 0}', "key 'part'"),
    ('{"event": "dress", "at": "yesterday"}', "key 'at'"),
    ('{"event": "dress"}', "key 'at': missing key"),
])
def test_a_bad_event_record_is_a_bad_record_naming_the_key(tmp_path, text, words):
    # one turn of the service's loop, by hand: no settling wait for a file that will not parse
    write_profile(tmp_path, law="robust", service={"settle": 0})
    intake = start_intake(tmp_path)
    try:
        write_record(intake.inbox, "event-bad.json", text)
        intake.run()
        alarm = intake.events("alarm")[0]
    finally:
        intake.close()
    assert alarm["kind"] == "bad_record"
    assert "event-bad.json" in alarm["message"] and words in alarm["message"]


@pytest.mark.slow
def test_history_and_report_show_the_events(tmp_path):
    with Running(tmp_path, "robust") as run:
        run.grind(range(1, 4), lambda p: Decimal("9.436"))
        write_event(tmp_path / "inbox", ProcessEvent(EventKind.DRESS, datetime.now(UTC), 4))
        wait_until(lambda: run.events("event"), what="the event")
        run.grind(range(4, 6), lambda p: Decimal("9.436"))
    done = subprocess.run([sys.executable, "-m", "ncpost", "history", "--state",
                           str(tmp_path / "state")], capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 0, done.stderr
    tail = done.stdout.split("process events (each happened before that part was ground):\n")[1]
    header, row = tail.splitlines()
    assert header.split() == ["part", "event", "compensation_next", "program", "record", "at"]
    assert row.split()[:2] == ["4", "dress"] and "event-" in row
    report = run_from_state(tmp_path / "state", load_profile(tmp_path / "profile.toml"))
    assert report.events == ((4, "dress"),)


@pytest.mark.slow
def test_the_demo_tells_the_service_of_the_dressings_and_charts_them(tmp_path):
    """`ncpost demo --scenario wheel_wear`: the simulated machine writes the dressing before
    part 36 into the inbox; the service stores it, the run chart marks it."""
    from ncpost.sim.demo import Demo
    from ncpost.sim.report import chart_png

    # not `keep`: the state is read before cleanup() removes the folder (kept, it was left
    # in the machine's /tmp by every run of the suite)
    run = Demo(scenario="wheel_wear", law="robust", parts=40, speed=20.0, noise=0.0, seed=1,
               keep=False, chart=tmp_path / "chart.png")
    try:
        result = run.run()
        report = run_from_state(result.folder / "state")
    finally:
        run.cleanup()
    assert report.events == ((36, "dress"),)
    without = chart_png(replace(report, events=()))
    assert (tmp_path / "chart.png").read_bytes() != without


def test_a_state_of_schema_1_gains_the_events_table_and_keeps_its_data(tmp_path):
    import re
    import sqlite3

    from ncpost.loop.store import DB_NAME, MIGRATIONS, SCHEMA_VERSION

    db = sqlite3.connect(tmp_path / DB_NAME)
    for statement in re.sub(r"--[^\n]*", "", MIGRATIONS[0]).split(";"):
        if statement.strip():
            db.execute(statement)
    db.execute("INSERT INTO readings(record, sha256, part, status, received_at) "
               "VALUES('000001.json', 'abc', 1, 'applied', 'now')")
    db.execute("PRAGMA user_version=1")
    db.commit()
    db.close()
    with Store(tmp_path) as store:
        assert store.version == SCHEMA_VERSION  # every step since 1
        assert store.reading_status("abc") == "applied"
        assert store.events() == [] and store.latest_event() is None


@pytest.mark.parametrize(("args", "expected"), [
    (["explode"], "key 'KIND': 'explode' is not an event (known: dress, wheel_change, "
                  "restart, new_batch)"),
    (["dress", "--part", "0"], "key '--part': 0 is not a part number 1..999999999"),
    (["dress", "--part", "1000000000"], "key '--part': 1000000000 is not a part number"),
    (["dress", "--feature", "a b"], "key '--feature': 'a b' is not a feature name"),
])
def test_a_bad_event_option_is_exit_2_naming_the_option(tmp_path, args, expected, cli):
    """`ncpost event`'s own arguments are `<input>`, named as the user typed them (they were
    'ncpost event: key 'event''); nothing is written."""
    (tmp_path / "inbox").mkdir()
    done = cli("event", *args, "--inbox", tmp_path / "inbox")
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"ncpost: <input>: {expected}"), line
    assert list((tmp_path / "inbox").iterdir()) == []

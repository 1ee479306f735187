"""Bad inputs in a row (bad record files, implausible readings, fault records): one alarm per
run, never a flood, but none unseen: the alarm counts the run and names the latest input, its
file in `state/alarms/` says the same; each bad file is moved aside, logged with its reason
and stored; a good decision ends the run, and the next bad input starts a new alarm.
In-process: the real Service, watcher, SQLite file and folders."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.service import Intake, record_text, start_intake, write_record

from ncpost.loop.store import Store

# (kind, the n-th bad input's file name and text) for each kind raised about one input
BAD_INPUTS = {
    "bad_record": lambda n: (f"{n:06d}.json", "{not json " + "x" * n),
    "implausible": lambda n: (f"{n:06d}.json", record_text(n, "10.5000")),
    "fault": lambda n: (f"{n:06d}.json", json.dumps(
        {"part": n, "dimension": None, "unit": "mm", "gauge": "MT60K-1",
         "measured_at": f"2026-12-14T10:00:{n:02d}.000Z", "raw": "+      9.4362 ? A",
         "rejected": f"fault: the counter sent a '?' fault record ({n})"})),
}


@pytest.fixture
def intake(tmp_path: Path) -> Iterator[Intake]:
    made = start_intake(tmp_path)
    yield made
    made.close()


def open_alarms(state: Path, kind: str) -> list[dict]:
    with Store(state, create=False) as store:
        return [a.to_dict() for a in store.alarms() if a.kind == kind]


@pytest.mark.parametrize("kind", list(BAD_INPUTS))
@pytest.mark.parametrize("run", [1, 2, 5])
def test_bad_inputs_in_a_row_are_one_alarm_that_counts_them_and_names_the_latest(
        intake: Intake, kind: str, run: int) -> None:
    names = []
    for n in range(1, run + 1):
        name, text = BAD_INPUTS[kind](n)
        folder = intake.inbox / "rejected" if kind == "fault" else intake.inbox
        write_record(folder, name, text)
        names.append(name)
        intake.run()
    [alarm] = open_alarms(intake.state, kind)
    assert alarm["count"] == run
    latest = f"part {run}" if kind != "bad_record" else names[-1]
    assert latest in alarm["message"]
    if run > 1:
        assert alarm["message"].startswith(f"the latest of {run} since {alarm['raised_at']}: ")
    # its file for the PLC says the same; the log has the raise and each repeat
    [file] = (intake.state / "alarms").glob(f"alarm-*-{kind}.json")
    assert json.loads(file.read_text())["count"] == run
    assert json.loads(file.read_text())["message"] == alarm["message"]
    assert [e["count"] for e in intake.events("alarm_repeated")] == list(range(2, run + 1))
    # each input stored with its reason; each bad file moved aside and logged
    with Store(intake.state, create=False) as store:
        stored = [r for r in store.readings() if r["status"] in ("bad", "rejected")]
    assert [r["record"] for r in stored] == names and all(r["reason"] for r in stored)
    if kind == "bad_record":
        assert sorted(p.name for p in (intake.state / "archive" / "bad").iterdir()) == names
        assert [e["record"] for e in intake.events("record_bad")] == names
    assert intake.left_in_inbox() == []


def test_a_good_decision_ends_the_run_and_the_next_bad_record_is_a_new_alarm(
        intake: Intake) -> None:
    for n in (1, 2):
        write_record(intake.inbox, f"bad-{n}.json", "{not json" + "x" * n)
        intake.run()
    write_record(intake.inbox, "000003.json", record_text(3, "9.4350"))
    intake.run()
    write_record(intake.inbox, "bad-4.json", "[]")
    intake.run()
    first, second = open_alarms(intake.state, "bad_record")
    assert first["count"] == 2 and first["cleared_at"] is not None
    assert "bad-2.json" in first["message"]
    assert second["count"] == 1 and second["cleared_at"] is None
    assert second["message"].startswith("bad-4.json: ")


def test_a_standing_condition_is_not_counted(intake: Intake, tmp_path: Path) -> None:
    """Only alarms about one input count: a master that stays refused (no program end) is one
    alarm, its message as raised, however many decisions meet it."""
    master = tmp_path / "master.nc"
    master.write_text(master.read_text().replace("M30", "M05"))
    for part in (1, 2, 3):
        write_record(intake.inbox, f"{part:06d}.json", record_text(part, f"9.43{part}0"))
        intake.run()
    [alarm] = open_alarms(intake.state, "master_refused")
    assert alarm["count"] == 1 and not alarm["message"].startswith("the latest of")
    assert not intake.events("alarm_repeated")

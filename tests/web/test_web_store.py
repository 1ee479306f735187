"""Acknowledgements in the store: who, when, cause, action; a migration for old state folders;
shown by `ncpost alarm list`, `ncpost history` and the report."""

from __future__ import annotations

import json
import re
import sqlite3

import pytest
from support.web import make_state

from ncpost.loop.store import DB_NAME, MIGRATIONS, SCHEMA_VERSION, Store

HISTORY_KEYS = {"part", "feature", "measured", "action", "compensation_next", "offset_next",
                "program", "program_sha256", "reason"}


def test_a_version_1_state_folder_is_migrated_and_keeps_its_alarms(tmp_path):
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.executescript(re.sub(r"--[^\n]*", "", MIGRATIONS[0]))
    db.execute("INSERT INTO alarms(kind, part, message, stops, raised_at, acked_at, note) "
               "VALUES('fault', 4, 'fault record', 0, '2026-12-14T10:00:00.000Z', "
               "'2026-12-14T10:05:00.000Z', 'old note')")
    db.execute("PRAGMA user_version=1")
    db.commit()
    db.close()
    with Store(tmp_path) as store:
        assert store.version == SCHEMA_VERSION == 6
        (old,) = store.alarms()
        assert (old.kind, old.part, old.note, old.acked_at) == (
            "fault", 4, "old note", "2026-12-14T10:05:00.000Z")
        assert (old.acked_by, old.ack_cause, old.ack_action, old.resumed_by) == (None,) * 4
        assert old.acknowledgement() == ("alarm 1 fault (part 4): acknowledged "
                                         "2026-12-14T10:05:00.000Z by unknown; note: old note")


def test_ack_and_resume_store_who_cause_and_action(tmp_path):
    make_state(tmp_path)
    with Store(tmp_path) as store:
        (acked,) = store.ack([2], by="anna", cause="gauge dirty", action="gauge cleaned")
        assert acked.id == 2
        (released,) = store.resume(by="ben")
        hold, info = store.alarms()
    assert (info.acked_by, info.ack_cause, info.ack_action) == ("anna", "gauge dirty",
                                                                "gauge cleaned")
    assert info.acked_at is not None and info.resumed_at is None
    # resuming an unacknowledged holding alarm acknowledges it too, in the resumer's name
    assert released.id == hold.id == 1
    assert (hold.acked_by, hold.resumed_by, hold.ack_cause) == ("ben", "ben", None)
    assert hold.to_dict()["resumed_by"] == "ben"


def test_acknowledgements_show_in_alarm_list_history_and_report(cli, tmp_path):
    state = make_state(tmp_path / "state")
    done = cli("alarm", "ack", "--state", str(state), "1", "--by", "anna",
                  "--cause", "wheel <worn>", "--action", "wheel dressed", "--note", "at 10:40")
    assert done.returncode == 0, done.stderr
    done = cli("resume", "--state", str(state), "--by", "ben")
    assert "released alarm 1" in done.stdout

    listed = cli("alarm", "list", "--state", str(state), "--all")
    header, first = listed.stdout.splitlines()[:2]
    assert header.split()[7:10] == ["acked_by", "ack_cause", "ack_action"]
    assert "anna" in first and "wheel <worn>" in first and "wheel dressed" in first
    (as_json,) = [a for a in json.loads(cli("alarm", "list", "--state", str(state), "--all",
                                               "--json").stdout) if a["id"] == 1]
    assert (as_json["acked_by"], as_json["ack_cause"], as_json["ack_action"],
            as_json["resumed_by"]) == ("anna", "wheel <worn>", "wheel dressed", "ben")

    text = cli("history", "--state", str(state)).stdout
    line = text.split("acknowledgements:\n", 1)[1].strip()
    assert re.fullmatch(r"alarm 1 out_of_tolerance \(part 2\): acknowledged \S+Z by anna; "
                        r"cause: wheel <worn>; action: wheel dressed; note: at 10:40; "
                        r"resumed \S+Z by ben", line), line
    # the JSON history keeps the contract's shape: no acknowledgement in it
    rows = json.loads(cli("history", "--state", str(state), "--json").stdout)
    assert [set(r) for r in rows] == [HISTORY_KEYS] * 2


@pytest.mark.slow  # the report's chart: matplotlib's import and a render, seconds
def test_acknowledgements_show_in_the_report(cli, tmp_path):
    state = make_state(tmp_path / "state")
    done = cli("alarm", "ack", "--state", state, "1", "--by", "anna", "--cause", "wheel <worn>",
               "--action", "wheel dressed")
    assert done.returncode == 0, done.stderr
    report = tmp_path / "report.html"
    done = cli("report", "--state", str(state), "-o", str(report))
    assert done.returncode == 0, done.stderr
    page = report.read_text()
    items = re.search(r'<ul id="acknowledgements">(.*?)</ul>', page, re.S).group(1)
    assert "by anna; cause: wheel &lt;worn&gt;; action: wheel dressed" in items
    assert "<worn>" not in page


def test_ack_by_defaults_to_the_login_name(cli, tmp_path):
    import getpass

    state = make_state(tmp_path)
    assert cli("alarm", "ack", "--state", str(state), "2").returncode == 0
    with Store(state) as store:
        assert store.alarms()[1].acked_by == getpass.getuser()

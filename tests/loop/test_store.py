"""The SQLite store on a real file: schema version, WAL, one transaction, history shape, alarms."""

from __future__ import annotations

import json
import sqlite3

import pytest
from support.store import decision, reading

from ncpost.errors import BadInput
from ncpost.loop.alarms import sync_alarm_files
from ncpost.loop.store import DB_NAME, SCHEMA_VERSION, NewAlarm, Reading, Store


def test_new_store_is_wal_and_versioned(tmp_path):
    with Store(tmp_path) as store:
        assert store.version == SCHEMA_VERSION == 6
        assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        tables = {r[0] for r in store.db.execute("SELECT name FROM sqlite_master "
                                                 "WHERE type='table'")}
        assert tables == {"readings", "decisions", "alarms", "meta", "events", "alarm_inputs"}
    # Opening again migrates nothing and keeps the data.
    with Store(tmp_path) as store:
        assert store.version == SCHEMA_VERSION


def test_newer_schema_is_refused_with_a_clear_error(tmp_path):
    Store(tmp_path).close()
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute("PRAGMA user_version=99")
    db.commit()
    db.close()
    with pytest.raises(BadInput, match="schema version 99 is newer"):
        Store(tmp_path)


def test_history_needs_an_existing_state(tmp_path):
    with pytest.raises(BadInput, match="no ncpost state here"):
        Store(tmp_path / "nothing", create=False)
    assert not (tmp_path / "nothing").exists()


def test_reading_and_decisions_commit_together_or_not_at_all(tmp_path):
    with Store(tmp_path) as store:
        with pytest.raises(RuntimeError), store.transaction():
            rid = store.add_reading(reading("a.json", 1))
            store.add_decision(rid, decision(1, 0.0031, "0.00155"))
            raise RuntimeError("crash before commit")
        assert store.reading_status("sha-a.json") is None
        assert store.history() == []
        with store.transaction():
            rid = store.add_reading(reading("a.json", 1))
            store.add_decision(rid, decision(1, 0.0031, "0.00155"))
        assert store.reading_status("sha-a.json") == "applied"
        with pytest.raises(sqlite3.IntegrityError), store.transaction():
            store.add_reading(reading("a.json", 1))  # the same record twice: refused


def test_history_has_the_contract_shape(tmp_path):
    with Store(tmp_path) as store:
        with store.transaction():
            rid = store.add_reading(reading("a.json", 17))
            first = store.add_decision(rid, decision(17, 0.0031, "0.00155"))
        with store.transaction():
            store.set_drop(first, "dropped", program="O1234.nc", sha256="ab" * 32,
                           in_force=0.0031)
        with store.transaction():
            rid = store.add_reading(reading("b.json", 18, "9.4350"))
            store.add_decision(rid, decision(18, 0.0, "0"))
        rows = store.history()
        latest = store.latest_decision(final=True)
    assert rows == [
        {"part": 17, "feature": "main", "measured": 9.4362, "action": "compensate",
         "compensation_next": 0.0031,
         "offset_next": 0.00155, "program": "O1234.nc", "program_sha256": "ab" * 32,
         "reason": "Eq. 27"},
        {"part": 18, "feature": "main", "measured": 9.4362, "action": "compensate",
         "compensation_next": 0,
         "offset_next": 0, "program": None, "program_sha256": None, "reason": "Eq. 27"},
    ]
    assert json.dumps(rows)  # plain JSON types only
    assert latest is not None and latest.seq == 1 and latest.drop_status == "pending"
    assert latest.law_state == {"law": "smtilc", "current": 0.0}


def test_only_final_decisions_are_numbered(tmp_path):
    with Store(tmp_path) as store, store.transaction():
        rid = store.add_reading(reading("a.json", 1))
        store.add_decision(rid, decision(1, 0.0, "0", final=False))
        store.add_decision(rid, decision(1, 0.002, "0.001"))
        assert store.final_decision_up_to(1).compensation_next == 0.002
        assert store.final_decision_up_to(0) is None
        assert store.decided(1) and not store.decided(2)


def test_the_decision_a_part_was_ground_after_skips_parts_without_one(tmp_path):
    with Store(tmp_path) as store, store.transaction():
        for part, com in ((1, 0.001), (2, 0.002), (5, 0.005)):  # parts 3 and 4: no decision
            rid = store.add_reading(reading(f"{part}.json", part))
            store.add_decision(rid, decision(part, com, "0"))
        store.add_reading(Reading("3.json", "c" * 64, 3, None, "rejected", "fault: '?'"))
        store.add_reading(Reading("x.json", "d" * 64, None, None, "bad", "not JSON"))
        found = {part: store.final_decision_up_to(part) for part in range(7)}
        assert {p: d and d.part for p, d in found.items()} == {
            0: None, 1: 1, 2: 2, 3: 2, 4: 2, 5: 5, 6: 5}
        assert store.reading_reasons(3, 4) == {3: "rejected: fault: '?'"}
        assert store.reading_reasons(1, 2) == {1: "applied", 2: "applied"}


def test_alarm_files_follow_ack_and_resume(tmp_path):
    with Store(tmp_path) as store:
        with store.transaction():
            info = store.add_alarm(NewAlarm("implausible", "part 3: 9.9 too far", 3))
            hold = store.add_alarm(NewAlarm("out_of_tolerance", "parts 4..6", 6, stops=True))
        files = sorted(p.name for p in sync_alarm_files(store))
        assert files == ["alarm-000001-implausible.json", "alarm-000002-out_of_tolerance.json"]
        body = json.loads((tmp_path / "alarms" / files[1]).read_text())
        assert body["kind"] == "out_of_tolerance" and body["stops_compensation"] is True
        assert body["part"] == 6 and body["acked_at"] is None
        assert [a.id for a in store.holding()] == [hold]

        # Acknowledging both: the informational alarm closes, the holding one keeps holding.
        assert [a.id for a in store.ack(None, note="seen")] == [info, hold]
        assert [p.name for p in sync_alarm_files(store)] == [files[1]]
        assert [a.id for a in store.holding()] == [hold]
        with pytest.raises(BadInput, match="no alarm with id 7"):
            store.ack([7])

        assert [a.id for a in store.resume()] == [hold]
        assert sync_alarm_files(store) == [] and store.holding() == []
        assert list((tmp_path / "alarms").iterdir()) == []
        assert store.resume() == []


def test_cleared_alarms_stay_until_acknowledged(tmp_path):
    with Store(tmp_path) as store:
        with store.transaction():
            store.add_alarm(NewAlarm("jobs_unwritable", "cannot write", 5))
        assert store.uncleared("jobs_unwritable") is not None
        with store.transaction():
            assert store.clear("jobs_unwritable") == [1]
        assert store.uncleared("jobs_unwritable") is None
        (alarm,) = store.alarms(open_only=True)
        assert alarm.cleared_at is not None and alarm.acked_at is None


def test_final_decisions_are_one_per_part_in_order(tmp_path):
    with Store(tmp_path) as store, store.transaction():
        rid = store.add_reading(reading("a.json", 1))
        store.add_decision(rid, decision(1, 0.0, "0", final=False))
        store.add_decision(rid, decision(1, 0.002, "0.001"))
        rid = store.add_reading(reading("b.json", 2))
        store.add_decision(rid, decision(2, 0.003, "0.0015"))
        rows = store.final_decisions()
    assert [(r.part, r.seq, r.compensation_next) for r in rows] == [(1, 0, 0.002), (2, 1, 0.003)]

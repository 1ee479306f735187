"""Schema step 5 on copies of real version-4 states (made by ncpost at schema 4, see their
README): the events table applied once per (record, feature) instead of once per record, what
the old state held kept (an event of no feature was the one feature `main`'s), and the service
going on from the migrated state."""

from __future__ import annotations

import json
import shutil
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import pytest
from support.features import shaft_profile
from support.run import ROOT
from support.service import start_intake

from ncpost.loop.store import MAIN, SCHEMA_VERSION, NewEvent, Store
from ncpost.process_events import EventKind, ProcessEvent, write_event

OLD = ROOT / "tests" / "data"
STATES = ("state_v4", "state_v4_main")


def copy(name: str, tmp_path: Path) -> Path:
    state = tmp_path / name
    state.mkdir()
    shutil.copyfile(OLD / name / "ncpost.db", state / "ncpost.db")
    return state


@pytest.mark.parametrize("name", STATES)
def test_the_old_states_are_version_4_with_one_event_per_record(name: str) -> None:
    db = sqlite3.connect(f"file:{OLD / name / 'ncpost.db'}?mode=ro", uri=True)
    try:
        assert db.execute("PRAGMA user_version").fetchone()[0] == 4
        table = db.execute("SELECT sql FROM sqlite_master WHERE name = 'events'").fetchone()[0]
        assert "sha256 TEXT NOT NULL UNIQUE" in table
    finally:
        db.close()


@pytest.mark.parametrize("name", STATES)
def test_a_version_4_state_keeps_its_events_and_history(name: str, tmp_path: Path) -> None:
    before = json.loads((OLD / name / "events_v4.json").read_text())
    history = json.loads((OLD / name / "history_v4.json").read_text())
    with Store(copy(name, tmp_path)) as store:
        assert store.version == SCHEMA_VERSION == 6
        assert store.events() == [{**e, "feature": e["feature"] or MAIN} for e in before]
        assert store.history() == history
        for event in before:  # the law state after each event is found for its feature
            found = store.latest_event(feature=event["feature"] or MAIN)
            assert found is not None and found["part"] >= event["part"]


def test_after_the_step_an_event_is_kept_once_per_feature(tmp_path: Path) -> None:
    with Store(copy("state_v4", tmp_path)) as store:
        old = store.events()[-1]
        row = store.db.execute("SELECT sha256 FROM events WHERE id = ?",
                               (old["id"],)).fetchone()[0]
        assert store.event_known(row, old["feature"])
        assert not store.event_known(row, "od2")

        def event(feature: str) -> NewEvent:
            return NewEvent(old["record"], row, old["kind"], old["part"], feature, old["at"],
                            0.0, {"law": "smtilc"})

        with store.transaction():
            store.add_event(event("od2"))
            store.add_event(event("od3"))
        assert store.event_known(row, "od2") and store.event_known(row, "od3")
        with pytest.raises(sqlite3.IntegrityError), store.transaction():
            store.add_event(event("od2"))
        assert [e["feature"] for e in store.events()][-3:] == [old["feature"], "od2", "od3"]


def test_the_service_goes_on_from_a_migrated_state(tmp_path: Path) -> None:
    shaft_profile(tmp_path)
    shutil.copyfile(OLD / "state_v4" / "ncpost.db", tmp_path / "state" / "ncpost.db")
    intake = start_intake(tmp_path)
    try:
        write_event(tmp_path / "inbox", ProcessEvent(
            EventKind.DRESS, datetime(2026, 12, 15, 9, 0, 9, tzinfo=UTC), 9))
        intake.run()
    finally:
        intake.service.watcher.stop()
        intake.service.close()
    with Store(tmp_path / "state", create=False) as store:
        found = [(e["kind"], e["part"], e["feature"]) for e in store.events()]
    assert found == [("dress", 5, "od2"), ("wheel_change", 7, "od1"),
                     *[("dress", 9, name) for name in ("od1", "od2", "od3")]]

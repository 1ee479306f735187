"""The store per feature: schema step 4 on a copy of a real version-3 state (made by `ncpost
demo --keep` before features), decisions exactly once per (part, feature), feature-keyed
queries, and the old method names answering for `main` as before."""

from __future__ import annotations

import json
import shutil
import sqlite3
from decimal import Decimal
from pathlib import Path

import pytest
from support.run import ROOT

from ncpost.loop.store import (
    MAIN,
    SCHEMA_VERSION,
    DropStatus,
    NewAlarm,
    NewDecision,
    Reading,
    ReadingStatus,
    Store,
)

OLD = ROOT / "tests" / "data" / "state_v3"


@pytest.fixture
def old_state(tmp_path: Path) -> Path:
    state = tmp_path / "state"
    state.mkdir()
    shutil.copyfile(OLD / "ncpost.db", state / "ncpost.db")
    return state


def test_the_old_state_is_version_3() -> None:
    db = sqlite3.connect(f"file:{OLD / 'ncpost.db'}?mode=ro", uri=True)
    try:
        assert db.execute("PRAGMA user_version").fetchone()[0] == 3
        columns = {row[1] for row in db.execute("PRAGMA table_info(decisions)")}
        assert "feature" not in columns
    finally:
        db.close()


def test_a_version_3_state_migrates_to_main_and_keeps_its_history(old_state: Path, cli) -> None:
    before = json.loads((OLD / "history_v3.json").read_text())
    alarms_before = json.loads((OLD / "alarms_v3.json").read_text())
    with Store(old_state) as store:
        assert store.version == SCHEMA_VERSION
        assert store.history() == [{**row, "feature": MAIN} for row in before]
        assert [a.to_dict() for a in store.alarms()] == [
            {**a, "feature": MAIN if a["part"] is not None else None, "count": 1}
            for a in alarms_before]
        assert {r["feature"] for r in store.readings() if r["status"] != "bad"} == {MAIN}
        assert store.decided_features() == [MAIN]
        # the old names answer as before, and the same for main
        assert store.final_decisions() == store.final_decisions(feature=MAIN)
        assert store.latest_decision(final=True) == store.latest_decision(final=True,
                                                                          feature=MAIN)
        assert store.remeasured() == store.remeasured(feature=MAIN) != []
        assert store.final_decisions(feature="od1") == []
    # and through the command line: every object says its feature
    done = cli("history", "--state", old_state, "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == [{**row, "feature": MAIN} for row in before]


def reading(name: str, part: int, feature: str | None, value: str = "20.001") -> Reading:
    return Reading(name, name * 4, part, Decimal(value), ReadingStatus.APPLIED, unit="mm",
                   feature=feature)


def decision(part: int, feature: str, com: float, final: bool = True) -> NewDecision:
    return NewDecision(part, final, 20.001, -0.001, 0.0, com, Decimal(str(com / 2)),
                       "compensate" if final else "remeasure", "test", {}, 0.0, 0,
                       DropStatus.PENDING if final else DropStatus.NONE, feature)


def test_a_part_is_decided_once_per_feature(tmp_path: Path) -> None:
    with Store(tmp_path) as store:
        with store.transaction():
            for n, feature in enumerate(("od1", "od2", "od3")):
                rid = store.add_reading(reading(f"r{n}", 7, feature))
                store.add_decision(rid, decision(7, feature, 0.001 * (n + 1)))
        with pytest.raises(sqlite3.IntegrityError), store.transaction():
            rid = store.add_reading(reading("again", 7, "od2"))
            store.add_decision(rid, decision(7, "od2", 0.005))
        with store.transaction():  # a re-measure request is no final decision: allowed
            rid = store.add_reading(reading("asked", 8, "od2"))
            store.add_decision(rid, decision(8, "od2", 0.0, final=False))
            rid = store.add_reading(reading("second", 8, "od2"))
            store.add_decision(rid, decision(8, "od2", 0.004))
        assert [(d.part, d.feature) for d in store.final_decisions()] == [
            (7, "od1"), (7, "od2"), (7, "od3"), (8, "od2")]
        assert [d.compensation_next for d in store.final_decisions(feature="od2")] == [
            0.002, 0.004]
        assert store.latest_decision(final=True, feature="od1").compensation_next == 0.001
        assert store.latest_decision(feature="od2").part == 8
        assert store.decided(8, feature="od2") and not store.decided(8, feature="od1")
        assert store.decided(8)  # of any feature
        assert store.remeasured(feature="od2") == [(8, 20.001)]
        assert store.remeasured(feature="od1") == []
        assert store.final_decision_up_to(8, feature="od3").part == 7
        assert store.last_part(feature="od1") == 7 and store.last_part() == 8
        assert store.decided_features() == ["od1", "od2", "od3"]
        assert [(h["part"], h["feature"]) for h in store.history()][-2:] == [(8, "od2")] * 2


def test_a_features_hold_holds_that_feature_and_a_machine_alarm_holds_all(tmp_path) -> None:
    with Store(tmp_path) as store:
        with store.transaction():
            store.add_alarm(NewAlarm("out_of_tolerance", "od2 out", 5, True, "od2"))
        assert [a.feature for a in store.holding(feature="od2")] == ["od2"]
        assert store.holding(feature="od1") == [] and len(store.holding()) == 1
        assert store.uncleared("out_of_tolerance", feature="od1") is None
        assert store.uncleared("out_of_tolerance", feature="od2").part == 5
        with store.transaction():
            store.add_alarm(NewAlarm("state_unwritable", "disk", None, True))
        assert [a.kind for a in store.holding(feature="od1")] == ["state_unwritable"]
        (od2,) = [a for a in store.alarms() if a.feature == "od2"]
        assert od2.to_dict()["feature"] == "od2"

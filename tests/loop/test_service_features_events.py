"""Process events with several features (a stepped shaft: od1 smtilc, od2 robust, od3 ewma),
through the service in this process (real store, real watcher, real files): an event naming no
feature happened to the machine and is told to every feature's law, one naming a feature to that
one only; each (event, feature) is kept once; the program a dressing dropped stays in force when
another feature's decision drops the next one; an event for a feature the profile does not have
is a bad record."""

from __future__ import annotations

import re
import shutil
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path

import pytest
from support.features import record, shaft_profile
from support.run import run_ncpost
from support.service import start_intake, write_record

from ncpost.loop.store import Store
from ncpost.process_events import KINDS, EventKind, ProcessEvent, write_event

FEATURES = ("od1", "od2", "od3")
SIZE = {"od1": Decimal("20.0000"), "od2": Decimal("25.0000"), "od3": Decimal("30.0000")}
WEAR = Decimal("0.0004")  # per part, on every diameter: the wheel wears
HEADER = re.compile(r"\(NCPOST PART=(\d+) COM=(\S+) OFFSET=\S+ LAW=\w+ FEATURE=(\w+)\)")


def coms(root: Path) -> dict[str, tuple[int, Decimal]]:
    """Per feature, (part, compensation) in the job folder's program header."""
    text = (root / "jobs" / "O2000.nc").read_text()
    return {m[2]: (int(m[0]), Decimal(m[1])) for m in HEADER.findall(text)}


def grind(intake, root: Path, parts: range) -> None:
    """Each feature measured with its compensation in the program, the wheel wearing."""
    for part in parts:
        now = coms(root) if (root / "jobs" / "O2000.nc").exists() else {}
        for name in FEATURES:
            com = now.get(name, (0, Decimal(0)))[1]
            size = SIZE[name] + WEAR * (part - 1) + com
            write_record(root / "inbox", f"{part:06d}-{name}.json", record(part, name, size))
        intake.run()


def event(root: Path, kind: EventKind, part: int | None, feature: str | None,
          second: int = 0) -> None:
    write_event(root / "inbox",
                ProcessEvent(kind, datetime(2026, 12, 15, 9, 0, second, tzinfo=UTC), part,
                             feature))


def stored_events(root: Path) -> list[tuple[str, int, str]]:
    with Store(root / "state", create=False) as store:
        return [(e["kind"], e["part"], e["feature"]) for e in store.events()]


@pytest.fixture(scope="module")
def six_parts(tmp_path_factory) -> Path:
    """A shop folder whose service has decided parts 1-6 of every feature and stopped: made
    once, copied for each test (18 records each was most of these tests' time)."""
    root = tmp_path_factory.mktemp("six_parts")
    shaft_profile(root)
    intake = start_intake(root)
    try:
        grind(intake, root, range(1, 7))
    finally:
        intake.close()
    return root


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("feature", [None, *FEATURES])
def test_an_event_is_told_to_every_feature_without_one_and_to_its_own_with_one(
        tmp_path, six_parts, kind, feature) -> None:
    tmp_path = tmp_path / "shop"
    shutil.copytree(six_parts, tmp_path, symlinks=True)
    intake = start_intake(tmp_path)
    try:
        event(tmp_path, EventKind(kind), 7, feature)
        intake.run()
        told = intake.events("event")
        # the same file again (a PLC writing it twice) is known: not told again
        event(tmp_path, EventKind(kind), 7, feature)
        intake.run()
    finally:
        intake.service.watcher.stop()
        intake.service.close()
    concerned = list(FEATURES) if feature is None else [feature]
    assert stored_events(tmp_path) == [(kind, 7, name) for name in concerned]
    assert [(e["kind"], e["part"], e["feature"]) for e in told] == [
        (kind, 7, name) for name in concerned]
    assert len(intake.events("event_known")) == 1
    with Store(tmp_path / "state", create=False) as store:
        for name in FEATURES:  # the law of each concerned feature was told: robust remembers
            state = store.latest_event(feature=name)
            assert (state is not None) == (name in concerned), name
        if "od2" in concerned:
            assert store.latest_event(feature="od2")["law_state"]["own"]["learn_from"] == 7


@pytest.mark.slow
def test_a_dressing_of_the_machine_reaches_the_robust_feature_and_stays_in_its_program(
        tmp_path) -> None:
    shaft_profile(tmp_path)
    intake = start_intake(tmp_path)
    try:
        grind(intake, tmp_path, range(1, 21))
        before = coms(tmp_path)
        assert before["od2"][0] == 21 and before["od2"][1] < Decimal("-0.004")  # follows wear
        event(tmp_path, EventKind.DRESS, 21, None)
        intake.run()
        dressed = coms(tmp_path)
        # robust (od2) aims at the dressed wheel for part 21; the peers keep their programs
        assert dressed["od2"][0] == 21 and abs(dressed["od2"][1]) < Decimal("0.002")
        assert dressed["od1"] == before["od1"] and dressed["od3"] == before["od3"]
        # part 21's od1 reading drops the next program: od2's dressed compensation stays in it
        write_record(tmp_path / "inbox", "000021-od1.json",
                     record(21, "od1", SIZE["od1"] + before["od1"][1]))
        intake.run()
        after_od1 = coms(tmp_path)
        assert after_od1["od1"][0] == 22
        assert after_od1["od2"] == dressed["od2"]
    finally:
        intake.service.watcher.stop()
        intake.service.close()
    with Store(tmp_path / "state", create=False) as store:
        assert store.final_decisions(feature="od2")[-1].part == 20
    assert stored_events(tmp_path) == [("dress", 21, name) for name in FEATURES]
    # the history shows the event once per feature, each with its law's compensation
    done = run_ncpost("history", "--state", tmp_path / "state")
    assert done.returncode == 0, done.stderr
    table = done.stdout.split("process events")[1].splitlines()[1:]
    assert table[0].split()[:4] == ["part", "event", "feature", "compensation_next"]
    assert [line.split()[:3] for line in table[1:]] == [["21", "dress", name]
                                                        for name in FEATURES]
    assert Decimal(table[2].split()[3]) == dressed["od2"][1]


def test_an_event_for_a_feature_the_profile_does_not_have_is_a_bad_record(tmp_path) -> None:
    shaft_profile(tmp_path)
    intake = start_intake(tmp_path)
    try:
        grind(intake, tmp_path, range(1, 3))
        event(tmp_path, EventKind.DRESS, 3, "od4")
        intake.run()
    finally:
        intake.service.watcher.stop()
        intake.service.close()
    assert stored_events(tmp_path) == []
    alarm = intake.events("alarm")[-1]
    assert alarm["kind"] == "bad_record"
    assert "key 'feature'" in alarm["message"] and "'od4'" in alarm["message"]
    assert "od1, od2, od3" in alarm["message"]

"""Exactly once per (part, feature) and per (process event, feature), whatever crashes: SIGKILL
`ncpost serve` at random moments over a stream of three features per part (interleaved in any
order, duplicates, a second reading of one feature, process events of the machine and of one
feature) and compare with a run that was never interrupted."""

from __future__ import annotations

import json
import random
import sqlite3
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path

import pytest
from support.features import record, shaft_profile
from support.service import Serve, feed_killing, history, wait_until

from ncpost.process_events import EventKind, ProcessEvent

FEATURES = {"od1": 20.0, "od2": 25.0, "od3": 30.0}
PARTS = 45
# before part: what happened; None: to the machine, told to every feature's law
EVENTS = {10: (EventKind.DRESS, None), 19: (EventKind.DRESS, "od2"),
          27: (EventKind.WHEEL_CHANGE, None), 36: (EventKind.NEW_BATCH, "od1")}
MIN_KILLS = 15


def stream(seed: int) -> list[tuple[str, str]]:
    """(file name, text) in arrival order; the features of a part in any order."""
    rng = random.Random(seed)
    items: list[tuple[str, str]] = []
    for part in range(1, PARTS + 1):
        if part in EVENTS:  # between the parts: after part - 1's readings, before part's
            kind, feature = EVENTS[part]
            text = ProcessEvent(kind, datetime(2026, 12, 15, 9, 0, part % 60, tzinfo=UTC), part,
                                feature).to_json()
            items.append((f"{len(items):06d}-event.json", text))
        names = list(FEATURES)
        rng.shuffle(names)
        for feature in names:
            value = Decimal(f"{FEATURES[feature] + rng.gauss(0.0, 0.003):.4f}")
            text = record(part, feature, value)
            items.append((f"{len(items):06d}-{part:06d}.json", text))
            if part % 11 == 0 and feature == "od2":  # the very same record again
                items.append((f"{len(items):06d}-{part:06d}.json", text))
            if part % 13 == 0 and feature == "od3":  # a second reading after the decision
                again = json.loads(text)
                again["dimension"] = float(value + Decimal("0.0003"))
                items.append((f"{len(items):06d}-{part:06d}.json", json.dumps(again)))
    return items


def put(root: Path, item: tuple[str, str]) -> None:
    tmp = root / "inbox" / f".{item[0]}.tmp"
    tmp.write_text(item[1])
    tmp.replace(root / "inbox" / item[0])


def outcome(root: Path) -> dict:
    db = sqlite3.connect(root / "state" / "ncpost.db")
    readings = sorted(db.execute("SELECT record, part, feature, dimension, status FROM readings"))
    finals = db.execute("SELECT part, feature FROM decisions WHERE seq IS NOT NULL").fetchall()
    events = db.execute("SELECT kind, part, feature, compensation_next, law_state, program_sha256"
                        " FROM events ORDER BY kind, part, feature").fetchall()
    db.close()
    return {"history": history(root / "state"), "readings": readings, "finals": finals,
            "events": events, "program": (root / "jobs" / "O2000.nc").read_bytes(),
            "jobs": sorted(p.name for p in (root / "jobs").iterdir())}


def run(root: Path, items: list[tuple[str, str]], kill_seed: int | None) -> tuple[dict, Serve]:
    serve = Serve(shaft_profile(root))
    pending = list(items)
    try:
        if kill_seed is None:
            serve.start()
            for item in pending:
                put(root, item)
        else:
            feed_killing(serve, pending, lambda item: put(root, item), random.Random(kill_seed),
                         MIN_KILLS)
        wait_until(lambda: not list((root / "inbox").glob("*.json")), timeout=60,
                   what="every record processed")
        assert serve.stop() == 0
        return outcome(root), serve
    finally:
        if serve.proc is not None and serve.proc.poll() is None:
            serve.kill()


@pytest.mark.slow
def test_sigkill_over_three_features_decides_each_part_and_feature_once(tmp_path) -> None:
    items = stream(seed=5)
    reference, _ = run(tmp_path / "calm", items, kill_seed=None)
    crashed, serve = run(tmp_path / "crash", items, kill_seed=17)
    assert serve.runs > MIN_KILLS
    for key in ("history", "readings", "finals", "events", "program"):
        assert crashed[key] == reference[key], key
    assert crashed["jobs"] == ["O2000.nc"]  # no temporary file left
    finals = reference["finals"]
    assert len(finals) == len(set(finals)) == PARTS * len(FEATURES)
    assert {feature for _, feature in finals} == set(FEATURES)
    told = [(kind, part, feature) for kind, part, feature, *_ in reference["events"]]
    assert sorted(told) == sorted((kind.value, part, name) for part, (kind, feature)
                                  in EVENTS.items() for name in ([feature] if feature
                                                                 else FEATURES))
    statuses = [r[4] for r in reference["readings"]]
    assert statuses.count("not_applied") == PARTS // 13  # the second readings
    # duplicates: known; the events are not readings
    assert len(reference["readings"]) == len(items) - PARTS // 11 - len(EVENTS)
    program = reference["program"].decode()
    assert [line.split("FEATURE=")[1].rstrip(")") for line in program.splitlines()
            if "FEATURE=" in line and "PART=" in line] == list(FEATURES)

"""Exactly once, whatever crashes: SIGKILL `ncpost serve` at random moments over a 200-record
stream (duplicates, re-measures, rejected readings, records arriving while it is down) and
compare with a run that was never interrupted."""

from __future__ import annotations

import random
import sqlite3
from decimal import Decimal
from pathlib import Path

import pytest
from support.service import (
    Serve,
    feed_killing,
    history,
    record_text,
    rejected_text,
    wait_until,
    write_profile,
)

RECORDS = 200
MIN_KILLS = 20


def stamp(n: int, millis: str = ".000") -> str:
    return f"2026-12-14T12:{n // 60:02d}:{n % 60:02d}{millis}Z"


def stream(seed: int) -> list[tuple[str, str, str]]:
    """(sub-folder, file name, text) in arrival order; names sort in arrival order."""
    rng = random.Random(seed)
    items: list[tuple[str, str, str]] = []
    part = 0
    while len(items) < RECORDS:
        part += 1
        n = len(items)
        name = f"{n:06d}-{part:09d}.json"
        if part % 37 == 0:  # the listener rejected it: a fault record, its own part number
            items.append(("inbox/rejected", name, rejected_text(part, measured_at=stamp(n))))
            continue
        # Open loop (the stream cannot depend on the kills): centred, so the law stays busy.
        value = Decimal(f"{9.435 + rng.gauss(0, 0.003):.4f}")
        if part % 53 == 0:
            value = Decimal("9.9400")  # implausible: never reaches the law
        text = record_text(part, value)
        items.append(("inbox", name, text))
        if part % 23 == 0:  # the very same record again, under another name
            items.append(("inbox", f"{len(items):06d}-{part:09d}.json", text))
        if part % 29 == 0:  # a second reading of the same part: a re-measure, not a new part
            again = record_text(part, value + Decimal("0.0004"), measured_at=stamp(n, ".500"))
            items.append(("inbox", f"{len(items):06d}-{part:09d}.json", again))
    return items[:RECORDS]


def put(root: Path, item: tuple[str, str, str]) -> None:
    folder = root / item[0]
    tmp = folder / f".{item[1]}.tmp"
    tmp.write_text(item[2])
    tmp.replace(folder / item[1])


def inbox_empty(root: Path) -> bool:
    return not [p for sub in ("inbox", "inbox/rejected") for p in (root / sub).glob("*.json")]


def outcome(root: Path) -> dict:
    state = root / "state"
    db = sqlite3.connect(state / "ncpost.db")
    readings = sorted(db.execute("SELECT record, part, dimension, status FROM readings"))
    alarms = db.execute("SELECT kind, part, message FROM alarms ORDER BY id").fetchall()
    db.close()
    return {
        "history": history(state),
        "program": (root / "jobs" / "O1234.nc").read_bytes(),
        "jobs": sorted(p.name for p in (root / "jobs").iterdir()),
        "readings": readings,
        "alarms": alarms,
        "archive": sorted(str(p.relative_to(state / "archive"))
                          for p in (state / "archive").rglob("*.json")),
    }


def run(root: Path, items: list, *, kill_seed: int | None) -> tuple[dict, Serve]:
    profile = write_profile(root, service={"hold_on": [], "max_out_of_tolerance_in_row": 3})
    (root / "inbox" / "rejected").mkdir(parents=True, exist_ok=True)
    serve = Serve(profile)
    try:
        return _feed(root, serve, list(items), kill_seed), serve
    finally:
        if serve.proc is not None and serve.proc.poll() is None:
            serve.kill()


def _feed(root: Path, serve: Serve, pending: list, kill_seed: int | None) -> dict:
    if kill_seed is None:
        serve.start()
        for item in pending:
            put(root, item)
    else:
        kills = feed_killing(serve, pending, lambda item: put(root, item),
                             random.Random(kill_seed), MIN_KILLS)
        assert kills >= MIN_KILLS
    wait_until(lambda: inbox_empty(root), timeout=60, what="every record processed")
    assert serve.stop() == 0
    return outcome(root)


@pytest.mark.slow
def test_sigkill_at_random_moments_changes_nothing(tmp_path):
    items = stream(seed=7)
    assert len(items) == RECORDS
    reference, _ = run(tmp_path / "calm", items, kill_seed=None)
    crashed, serve = run(tmp_path / "crash", items, kill_seed=11)

    assert serve.runs > MIN_KILLS
    assert crashed["history"] == reference["history"]
    assert crashed["program"] == reference["program"]
    assert crashed["jobs"] == reference["jobs"] == ["O1234.nc"]  # no temp file left behind
    assert crashed["readings"] == reference["readings"]
    assert crashed["alarms"] == reference["alarms"]
    assert crashed["archive"] == reference["archive"]

    # The stream really holds what it claims, and each record was applied once.
    hist = reference["history"]
    parts = [h["part"] for h in hist]
    assert len(parts) == len(set(parts)) == len({h["part"] for h in hist})
    statuses = [r[3] for r in reference["readings"]]
    texts = [text for _, _, text in items]
    faults = sum(sub == "inbox/rejected" for sub, _, _ in items)
    implausible = sum('"dimension": 9.94,' in text for text in texts)
    remeasures = sum('.500Z"' in text for text in texts)
    duplicates = len(texts) - len(set(texts))
    assert (faults, implausible, remeasures, duplicates) == (5, 3, 6, 8)
    assert statuses.count("rejected") == faults + implausible
    assert statuses.count("not_applied") == remeasures
    assert len(reference["readings"]) == RECORDS - duplicates  # same bytes: known, not stored
    assert len(hist) == statuses.count("applied") == RECORDS - duplicates - 14
    assert {a[0] for a in reference["alarms"]} >= {"fault", "implausible"}

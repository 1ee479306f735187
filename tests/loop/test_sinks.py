"""Sinks: committed events reach every sink in commit order; a failing sink is logged and told
the same events again per its own retry policy, while the others and the decisions go on.
The publisher on its own (an injectable clock, no sleeps), and the real Service in-process with
an output that fails."""

from __future__ import annotations

import errno
import sqlite3
from collections.abc import Sequence
from pathlib import Path

import pytest
from support.service import record_text, start_intake, write_profile, write_record

from ncpost.loop.events import AlarmRaised, DecisionMade, Event, PartGap, ProgramDropped
from ncpost.loop.sinks import Publisher, Retry
from ncpost.loop.store import Store


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Output:
    """A sink that fails its first `fails` calls (with `error`), then keeps what it is told."""

    def __init__(self, name: str, fails: int = 0, error: Exception | None = None,
                 retry: Retry | None = None) -> None:
        self.name = name
        self.retry = retry or Retry(first=1.0, most=4.0)
        self.fails = fails
        self.error = error or RuntimeError("the plant is down")
        self.calls = 0
        self.told: list[Event] = []

    def handle(self, events: Sequence[Event], store: Store) -> None:
        self.calls += 1
        if self.calls <= self.fails:
            raise self.error
        self.told.extend(events)


def gap(part: int) -> PartGap:
    return PartGap(part, part - 2, 1, f"no decision for part {part - 1}")


def test_a_failing_sink_is_retried_with_its_backoff_and_gets_every_batch_in_order() -> None:
    clock, lines = Clock(), []
    ok, failing = Output("ok"), Output("plant", fails=3)
    publisher = Publisher([failing, ok], None, lambda event, **f: lines.append((event, f)),
                          clock)  # type: ignore[arg-type]
    batches = [[gap(2)], [gap(4), gap(5)], [gap(7)]]
    publisher.publish(batches[0])
    publisher.publish(batches[1])
    assert ok.told == [*batches[0], *batches[1]]  # the other sink is not held up
    assert failing.told == [] and failing.calls == 1  # behind: not called for the second
    assert publisher.next_retry() == 101.0
    waits = []
    for step in (0.5, 0.5, 2.0, 4.0):  # not before its time; then 1, 2, 4 s
        clock.now += step
        publisher.retry_due()
        waits = [f["retry_in"] for _, f in lines]
    assert waits == [1.0, 2.0, 4.0]
    assert [(e, f["sink"], f["detail"]) for e, f in lines] == [
        ("sink_failed", "plant", "RuntimeError: the plant is down")] * 3
    # the 4th and 5th calls: the two batches it missed, oldest first
    assert failing.calls == 5 and failing.told == [*batches[0], *batches[1]]
    publisher.publish(batches[2])
    assert failing.told == ok.told == [e for b in batches for e in b]
    assert publisher.next_retry() is None


def test_the_retry_backoff_is_capped() -> None:
    retry = Retry(first=0.5, most=3.0)
    waits, wait = [], None
    for _ in range(5):
        wait = retry.after(wait)
        waits.append(wait)
    assert waits == [0.5, 1.0, 2.0, 3.0, 3.0]


def test_state_trouble_in_a_sink_is_raised_once_every_sink_had_its_turn() -> None:
    full = sqlite3.OperationalError("database or disk is full")
    clock = Clock()
    failing, after = Output("alarm_files", fails=1, error=full), Output("log")
    publisher = Publisher([failing, after], None, lambda *a, **k: None,  # type: ignore[arg-type]
                          clock)
    with pytest.raises(sqlite3.OperationalError):
        publisher.publish([gap(3)])
    assert after.told == [gap(3)]
    clock.now += 1.0
    publisher.retry_due()  # room again: the same batch
    assert failing.told == [gap(3)]


def test_an_output_that_fails_loses_and_doubles_nothing(tmp_path: Path) -> None:
    """The real Service with one more sink, down for its first three calls: every decision is
    committed and dropped as without it, and the sink, once up, is told each exactly once."""
    root = tmp_path / "shop"
    write_profile(root, service={"settle": 0, "hold_on": []})
    clock = Clock()
    plant = Output("plant", fails=3, error=OSError(errno.ECONNREFUSED, "connection refused"))
    intake = start_intake(root, clock=clock, outputs=[plant])
    try:
        for part in (1, 2, 3):
            write_record(intake.inbox, f"{part:06d}.json", record_text(part, "9.4380"))
            intake.run()
        assert [d[0] for d in intake.decisions()] == [1, 2, 3]
        assert [e["part"] for e in intake.events("drop")] == [1, 2, 3]  # the drop went on
        assert [e["sink"] for e in intake.events("sink_failed")] == ["plant"]
        for _ in range(4):
            clock.now += 60
            intake.service.publisher.retry_due()
        decided = [e.row.part for e in plant.told if isinstance(e, DecisionMade)]
        dropped = [e.part for e in plant.told if isinstance(e, ProgramDropped)]
        assert decided == [1, 2, 3] and dropped == [1, 2, 3]
        with Store(root / "state", create=False) as store:
            ids = [d.id for d in store.final_decisions()]
        assert [e.decision_id for e in plant.told if isinstance(e, DecisionMade)] == ids
        assert not any(isinstance(e, AlarmRaised) for e in plant.told)
    finally:
        intake.close()

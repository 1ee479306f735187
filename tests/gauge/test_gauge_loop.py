"""The listener against a counter the test plays on pyserial's loop:// (no pty needed): lines
cut by read timeouts, stale halves, garbage of every kind, part numbers, and request mode's
retries."""

from __future__ import annotations

import json
import threading
import time
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest
from support.loop_line import LoopLine, wait_for_counts

from ncpost.gauge.listener import Listener
from ncpost.gauge.records import DC1, STX, format_line
from ncpost.profile import Gauge, Profile

LINE = format_line(Decimal("9.4362"))
GAUGE = Gauge(timeout=0.2, retries=3, backoff_initial=0.05, backoff_max=0.2)


class Counter:
    """The test plays the counter at the far end of the line; the listener reads it."""

    def __init__(self, tmp: Path, mode: str = "free") -> None:
        self.line = LoopLine()
        self.inbox = tmp / "inbox"
        self.events: list[dict[str, Any]] = []
        self.trigger = tmp / "part-ready"  # request mode: the machine says a part is ready
        trigger = ({"trigger": "file", "trigger_file": str(self.trigger)}
                   if mode == "request" else {})
        profile = Profile(gauge=Gauge(**{**GAUGE.model_dump(), "mode": mode, **trigger}))
        self.listener = Listener(profile, "loop://", self.inbox, log=self.events.append,
                                 open_port=self.line.reopen)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.listener.run, args=(self.stop,), daemon=True)

    def __enter__(self) -> Counter:
        self.thread.start()
        assert self.listener.connected.wait(5)  # opened and flushed: now lines are safe
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)

    def send(self, data: bytes) -> None:
        self.line.send(data)

    def take(self, want: int, timeout: float = 3.0) -> bytes:
        """What the listener sent the counter."""
        return self.line.take(want, timeout)

    def part_ready(self) -> None:
        self.trigger.touch()

    def wait(self, accepted: int = 0, rejected: int = 0) -> None:
        wait_for_counts(self.listener, accepted, rejected)

    def files(self, folder: str = "") -> list[dict[str, Any]]:
        return [json.loads(p.read_text()) for p in sorted((self.inbox / folder).glob("*.json"))]


def test_a_line_split_by_a_read_timeout_is_put_back_together(tmp_path: Path) -> None:
    with Counter(tmp_path) as counter:
        counter.send(b"+    9.43")
        time.sleep(0.08)  # several read timeouts, less than the line timeout
        counter.send(b"62  =A\r\n")
        counter.wait(accepted=1)
    assert [(r["part"], r["dimension"], r["raw"]) for r in counter.files()] == [
        (1, 9.4362, "+    9.4362  =A")]
    assert "rejected" not in counter.listener.stats


def test_a_line_that_stops_halfway_is_rejected_not_guessed(tmp_path: Path) -> None:
    with Counter(tmp_path) as counter:
        counter.send(b"+    9.43")
        counter.wait(rejected=1)  # after the line timeout without a byte
        counter.send(LINE)
        counter.wait(accepted=1)
    bad = counter.files("rejected")
    assert [(r["part"], r["dimension"], r["raw"]) for r in bad] == [(1, None, "+    9.43")]
    assert bad[0]["rejected"] == "unterminated: no CR LF after 9 bytes"
    assert [r["part"] for r in counter.files()] == [2]  # free mode: the cut line was part 1


def test_the_rest_of_a_line_paused_halfway_is_not_taken_for_another_part(tmp_path: Path) -> None:
    # A stray XOFF pauses the counter mid-line: the start goes stale and is rejected, the rest
    # comes after the listener's DC1. One part, one number; the next line is the next part.
    with Counter(tmp_path) as counter:
        counter.send(b"+    9.43")
        counter.wait(rejected=1)
        assert counter.take(1) == DC1
        counter.send(b"62  =A\r\n")
        counter.send(format_line(Decimal("9.4363")))
        counter.wait(accepted=1, rejected=2)
    bad = counter.files("rejected")
    assert [(r["part"], r["raw"], r["rejected"].split(":")[0]) for r in bad] == [
        (1, "+    9.43", "unterminated"), (1, "62  =A", "short")]
    assert [(r["part"], r["dimension"]) for r in counter.files()] == [(2, 9.4363)]


def test_garbage_of_every_kind_is_counted_and_the_next_line_still_read(tmp_path: Path) -> None:
    garbage = [b"x" * 200 + b"\r\n", b"+    9.4\xb362  =A\r\n", b"9.4362\r\n",
               b"+    9.4362  =A+    9.4363  =A\r\n", b"+    9.4362 ? A\r\n",
               b"+    9.4362  =Z\r\n"]
    with Counter(tmp_path) as counter:
        for chunk in garbage:
            counter.send(chunk)
        counter.send(LINE)
        counter.wait(accepted=1, rejected=len(garbage))
    kinds = [r["rejected"].split(":")[0] for r in counter.files("rejected")]
    assert kinds == ["overlong", "non-ascii", "short", "overlong", "fault", "garbled"]
    assert counter.files("rejected")[0]["raw"] == "x" * 80
    # free mode: each bad line is taken for a part (nothing tells noise from a spoiled part)
    assert [r["part"] for r in counter.files("rejected")] == [1, 2, 3, 4, 5, 6]
    assert [(r["part"], r["dimension"]) for r in counter.files()] == [(7, 9.4362)]
    stats = counter.listener.stats
    assert (stats["rejected.overlong"], stats["rejected.fault"]) == (2, 1)
    reasons = [e["reason"] for e in counter.events if e["event"] == "gauge.rejected"]
    assert reasons == kinds


SPOILED = b"+    9.43#2  =A\r\n"  # a line hit by noise on the wire


def test_free_mode_numbers_every_line_of_a_part_good_or_bad(tmp_path: Path) -> None:
    # The machine's contact sends one line per part, so a bad line is a part too: the parts
    # after it keep their own numbers, which the service pairs with the programs by.
    lines = [format_line(Decimal("9.4361")), SPOILED, format_line(Decimal("9.4363")),
             b"+    9.4364 ? A\r\n", format_line(Decimal("9.4365"))]
    with Counter(tmp_path) as counter:
        counter.send(b"".join(lines))  # back to back: nothing lost, nothing doubled
        counter.wait(accepted=3, rejected=2)
        time.sleep(0.3)  # a doubled line would show up by now
    assert [(r["part"], r["dimension"]) for r in counter.files()] == [
        (1, 9.4361), (3, 9.4363), (5, 9.4365)]
    bad = counter.files("rejected")
    assert [(r["part"], r["dimension"], r["raw"], r["rejected"].split(":")[0]) for r in bad] == [
        (2, None, "+    9.43#2  =A", "garbled"), (4, None, "+    9.4364 ? A", "fault")]
    assert sorted(p.name for p in counter.inbox.rglob("*.json")) == [
        "0000000001-000001.json", "0000000002-garbled.json", "0000000003-000003.json",
        "0000000004-fault.json", "0000000005-000005.json"]
    assert json.loads((tmp_path / "inbox.gauge-state.json").read_text()) == {
        "next_part": 6, "next_seq": 6}
    assert dict(counter.listener.stats) == {"accepted": 3, "rejected": 2, "rejected.garbled": 1,
                                            "rejected.fault": 1}
    told = [(e["part"], e["part_used"]) for e in counter.events if e["event"] == "gauge.rejected"]
    assert told == [(2, True), (4, True)]


def test_request_mode_asks_again_for_a_spoiled_answer_not_an_implausible_one(
        tmp_path: Path) -> None:
    # A request is one part: the retry after a spoiled line reads the same part (a real counter
    # answers with what it shows); an implausible value is the part's reading, so the next STX
    # asks for the next part.
    with Counter(tmp_path, mode="request") as counter:
        counter.part_ready()
        assert counter.take(1) == STX
        counter.send(SPOILED)
        assert counter.take(2) == DC1 + STX  # the retry
        counter.send(format_line(Decimal("9.4362")))
        counter.part_ready()
        assert counter.take(1) == STX
        counter.send(format_line(Decimal("12.0000")))
        counter.part_ready()
        assert counter.take(1) == STX  # no DC1: a new request, not a retry
        counter.send(format_line(Decimal("9.4363")))
        counter.wait(accepted=2, rejected=2)
    assert [(r["part"], r["dimension"]) for r in counter.files()] == [(1, 9.4362), (3, 9.4363)]
    assert [(r["part"], r["rejected"].split(":")[0]) for r in counter.files("rejected")] == [
        (1, "garbled"), (2, "implausible")]
    told = [(e["part"], e["part_used"]) for e in counter.events if e["event"] == "gauge.rejected"]
    assert told == [(1, False), (2, True)]


@pytest.mark.slow  # waits out real timeouts (1.4 s)
def test_request_mode_sends_stx_and_retries_with_xon_first(tmp_path: Path) -> None:
    with Counter(tmp_path, mode="request") as counter:
        assert counter.take(1, timeout=0.5) == b""  # no part ready: nothing is asked
        counter.part_ready()
        assert counter.take(1) == STX
        assert not counter.trigger.exists()  # taken once
        assert counter.take(2) == DC1 + STX  # no answer in 0.2 s: XON, then ask again
        counter.send(LINE)
        counter.wait(accepted=1)
        assert counter.take(1, timeout=0.5) == b""  # the counter would answer: no STX
        counter.part_ready()
        assert counter.take(1) == STX  # the next part
    assert [r["part"] for r in counter.files()] == [1]

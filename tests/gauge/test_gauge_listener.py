"""The listener against the emulator on a real pty pair: order, faults, outages, restarts."""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest

from ncpost.errors import BadInput
from ncpost.gauge.emulator import Emulator, Fault
from ncpost.gauge.listener import Listener, PartCounter, write_record
from ncpost.gauge.records import DC3, format_line, parse_record, raw_text
from ncpost.profile import Gauge, Profile


def fast_profile(**gauge: Any) -> Profile:
    """Short timeouts and backoff, so outages and retries take tenths of a second."""
    settings = {"timeout": 0.2, "retries": 3, "backoff_initial": 0.05, "backoff_max": 0.2,
                **gauge}
    return Profile(gauge=Gauge(**settings))


def values(n: int, start: str = "9.4000") -> list[Decimal]:
    """Distinct plausible readings, so order, loss and doubles all show."""
    return [Decimal(start) + Decimal("0.0001") * i for i in range(n)]


def wait_for(condition: Callable[[], bool], timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError("timed out waiting")
        time.sleep(0.005)


def records(inbox: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(inbox.glob("*.json"))]


def rejected(inbox: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted((inbox / "rejected").glob("*.json"))]


def dims(found: list[dict[str, Any]]) -> list[Decimal]:
    return [Decimal(str(r["dimension"])) for r in found]


class Loop:
    """An emulator and a listener, each in its own thread, as the service and demo run them."""

    def __init__(self, tmp: Path, source: Iterable[Any] | Callable[[], Any] | queue.Queue, *,
                 mode: str = "request", interval: float = 0.0, faults: Any = None,
                 outage: float = 0.3, every_stx: bool = False, **gauge: Any) -> None:
        trigger_file = None
        if mode == "request":  # the emulator says when a part is ready, as a machine does
            if "request_interval" in gauge:
                gauge.setdefault("trigger", "interval")
            elif "trigger" not in gauge:
                trigger_file = tmp / "part-ready"
                gauge.update(trigger="file", trigger_file=str(trigger_file))
        self.profile = fast_profile(mode=mode, **gauge)
        self.inbox = tmp / "inbox"
        self.state = tmp / "state"
        self.events: list[dict[str, Any]] = []
        self.emulator = Emulator(source, profile=self.profile, on_request=mode == "request",
                                 interval=interval, link=tmp / "ttyGAUGE", faults=faults,
                                 outage=outage, every_stx=every_stx, trigger_file=trigger_file)
        self.stop_emulator = threading.Event()
        self.stop_listener = threading.Event()
        self.listener = self.new_listener()
        self._threads: list[threading.Thread] = []

    def new_listener(self) -> Listener:
        return Listener(self.profile, self.emulator.open(), self.inbox, state_dir=self.state,
                        log=self.events.append)

    def start_listener(self, listener: Listener | None = None) -> threading.Thread:
        self.stop_listener = threading.Event()
        self.listener = listener or self.listener
        thread = threading.Thread(target=self.listener.run, args=(self.stop_listener,),
                                  daemon=True)
        thread.start()
        self._threads.append(thread)
        return thread

    def __enter__(self) -> Loop:
        self.emulator_thread = threading.Thread(target=self.emulator.run,
                                                args=(self.stop_emulator,), daemon=True)
        self.emulator_thread.start()
        self.start_listener()
        return self

    def finish(self, lines: int, timeout: float = 20.0) -> None:
        """Wait until the emulator has served its whole source and the reader took it: `lines`
        lines read (accepted or rejected) by the current listener, and only then stop it. The
        emulator's end is no proof: its drain stops waiting for a reader that takes nothing for
        DRAIN_LIMIT (5 s), and a listener stalled that long in one fsync on a loaded, shared
        disk was then stopped with half the lines unread (529 of 1000; a 6 s stall at record
        500 gives 519 every time)."""
        self.emulator_thread.join(timeout)
        assert not self.emulator_thread.is_alive(), "the emulator did not finish"
        wait_for(lambda: self.lines_read() >= lines, timeout)
        self.stop_listener.set()
        for thread in self._threads:
            thread.join(5)
            assert not thread.is_alive(), "the listener did not stop"

    def __exit__(self, *exc: object) -> None:
        self.stop_emulator.set()
        self.stop_listener.set()
        for thread in [self.emulator_thread, *self._threads]:
            thread.join(5)
        self.emulator.close()

    def lines_read(self) -> int:
        stats = self.listener.stats
        return stats.get("accepted", 0) + stats.get("rejected", 0)

    def kinds(self, event: str) -> list[Any]:
        return [e.get("reason") for e in self.events if e["event"] == event]


def assert_in_order(found: list[dict[str, Any]], expected: list[Decimal]) -> None:
    assert [r["part"] for r in found] == list(range(1, len(expected) + 1))
    assert dims(found) == expected


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["request", "free"])
def test_a_thousand_readings_arrive_once_each_in_order(tmp_path: Path, mode: str) -> None:
    expected = values(1000)
    with Loop(tmp_path, expected, mode=mode, interval=0.0005) as loop:
        loop.finish(1000, timeout=90)  # 2-5 s alone; fsync-bound, 20 s on a shared disk
    found = records(loop.inbox)
    assert len(found) == 1000
    assert_in_order(found, expected)
    # sign and value as sent; the status is the counter's sorting against desired +- tolerance
    assert [r["raw"][:11] for r in found] == [raw_text(format_line(v))[:11] for v in expected]
    assert {r["raw"][13] for r in found} == {"<", "=", ">"}
    assert sorted(p.name for p in loop.inbox.glob("*.json"))[:2] == [
        "0000000001-000001.json", "0000000002-000002.json"]
    assert loop.listener.stats["accepted"] == 1000
    assert "rejected" not in loop.listener.stats
    assert not (loop.inbox / "rejected").exists()
    state = json.loads((loop.state / "gauge-state.json").read_text())
    assert state == {"next_part": 1001, "next_seq": 1001}


@pytest.mark.slow
def test_every_fault_in_request_mode_is_rejected_logged_and_retried(tmp_path: Path) -> None:
    expected = values(20)
    faults = {3: Fault.GARBLED, 5: Fault.FAULT, 7: Fault.LOST, 9: [Fault.GARBLED, Fault.LOST],
              12: Fault.XOFF, 15: Fault.DISCONNECT}
    with Loop(tmp_path, expected, faults=faults) as loop:
        loop.finish(20 + 3)
    # the part stays in the gauge after a bad answer, so the retry reads it: nothing is missing
    assert_in_order(records(loop.inbox), expected)
    bad = rejected(loop.inbox)
    assert [(r["part"], r["rejected"].split(":")[0], r["dimension"]) for r in bad] == [
        (3, "garbled", None), (5, "fault", None), (9, "garbled", None)]
    assert bad[0]["raw"] == "+    9.400r  <A"  # the digit 2 with bit 6 flipped
    assert bad[1]["raw"] == "+    9.4004 ? A"
    stats = loop.listener.stats
    assert (stats["accepted"], stats["rejected"]) == (20, 3)
    assert (stats["rejected.garbled"], stats["rejected.fault"]) == (2, 1)
    assert stats["port_lost"] >= 1
    assert loop.kinds("gauge.rejected") == ["garbled", "fault", "garbled"]
    assert any(e["event"] == "gauge.port_lost" for e in loop.events)


@pytest.mark.slow
def test_every_fault_in_free_mode_spoils_only_its_own_line(tmp_path: Path) -> None:
    expected = values(20)
    faults = {3: Fault.GARBLED, 5: Fault.FAULT, 7: Fault.LOST, 12: Fault.XOFF,
              15: Fault.DISCONNECT}
    with Loop(tmp_path, expected, mode="free", interval=0.01, faults=faults) as loop:
        loop.finish(17 + 2)
    # free-running, a spoiled line is gone; a paused (XOFF) or cut-off line still arrives
    kept = [v for i, v in enumerate(expected, start=1) if i not in (3, 5, 7)]
    found = records(loop.inbox)
    assert dims(found) == kept
    # a spoiled line is still a part and keeps its number; a line never sent cannot be counted,
    # so from the lost 7th value on, the numbers are one lower than the emulator's
    assert [r["part"] for r in found] == [1, 2, 4, *range(6, 20)]
    bad = rejected(loop.inbox)
    assert [(r["part"], r["rejected"].split(":")[0]) for r in bad] == [(3, "garbled"),
                                                                        (5, "fault")]
    assert loop.listener.stats["rejected"] == 2
    assert loop.listener.stats["port_lost"] == 1


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["request", "free"])
def test_disconnects_mid_series_lose_and_double_nothing(tmp_path: Path, mode: str) -> None:
    expected = values(200)
    faults = {60: Fault.DISCONNECT, 140: Fault.DISCONNECT}
    with Loop(tmp_path, expected, mode=mode, interval=0.001, faults=faults) as loop:
        loop.finish(200)
    assert_in_order(records(loop.inbox), expected)
    assert loop.listener.stats["port_lost"] == 2
    events = [e["event"] for e in loop.events]
    assert events.count("gauge.connected") == 3
    assert "gauge.port_unavailable" in events  # the link was gone for the outage


def test_implausible_readings_are_kept_aside_with_their_own_part_number(tmp_path: Path) -> None:
    # Request mode: an implausible value is the part's reading, not asked again; the emulator
    # answers the next STX with the next part, which gets the next number.
    series = [Decimal("9.4350"), Decimal("12.0000"), Decimal("9.4360"), Decimal("-1.0000"),
              Decimal("61.0000"), Decimal("9.9351"), Decimal("9.9350"), Decimal("9.4370")]
    with Loop(tmp_path, series, range_max=60.0) as loop:
        loop.finish(len(series))
    assert dims(records(loop.inbox)) == [Decimal("9.4350"), Decimal("9.4360"),
                                         Decimal("9.9350"), Decimal("9.4370")]
    assert [r["part"] for r in records(loop.inbox)] == [1, 3, 7, 8]
    bad = rejected(loop.inbox)
    assert [(r["part"], Decimal(str(r["dimension"]))) for r in bad] == [
        (2, Decimal("12")), (4, Decimal("-1")), (5, Decimal("61")), (6, Decimal("9.9351"))]
    assert bad[0]["rejected"] == ("implausible: 12.0000 mm is more than 0.5 mm from the desired "
                                  "9.435 mm")
    assert bad[2]["rejected"] == "implausible: 61.0000 mm is outside the gauge range 0.0..60.0 mm"
    assert bad[0]["raw"] == "+   12.0000  >A"  # the counter's own sorting: above the limit
    assert loop.listener.stats["rejected.implausible"] == 4
    assert len(loop.emulator.sent) == len(series)  # one STX each: no retry took a later part
    assert "no_reading" not in loop.listener.stats
    state = json.loads((loop.state / "gauge-state.json").read_text())
    assert state == {"next_part": 9, "next_seq": 9}


@pytest.mark.slow
def test_a_restart_continues_the_count(tmp_path: Path) -> None:
    expected = values(12)
    with Loop(tmp_path, expected) as loop:
        wait_for(lambda: len(records(loop.inbox)) >= 5)
        loop.stop_listener.set()
        loop._threads[0].join(5)
        first = len(records(loop.inbox))
        assert first >= 5 and not loop.listener.connected.is_set()
        # the emulator saw its reader go (EIO on the master) and waits for the next one
        loop.start_listener(loop.new_listener())
        loop.finish(len(expected) - first)
    found = records(loop.inbox)
    assert_in_order(found, expected)
    assert loop.listener.stats["accepted"] == len(expected) - first


def test_the_count_survives_a_lost_state_file_and_refuses_a_broken_one(tmp_path: Path) -> None:
    inbox = tmp_path / "inbox"
    counter = PartCounter(inbox)
    assert counter.path == tmp_path / "inbox.gauge-state.json"
    counter.open()
    assert counter.reserve(new_part=True) == (1, 1, 0)
    assert counter.reserve(new_part=False) == (2, 2, 0)  # a rejected reading: seq only
    counter.close()
    # records still in the inbox outrank a state file that went missing
    inbox.mkdir()
    (inbox / "0000000041-000017.json").write_text("{}")
    (inbox / "rejected").mkdir()
    (inbox / "rejected" / "0000000050-garbled.json").write_text("{}")
    counter.path.unlink()
    again = PartCounter(inbox)
    again.open()
    assert (again.next_part, again.next_seq) == (18, 51)
    # a second listener on the same count is refused
    with pytest.raises(BadInput, match="in use by another gauge listener"):
        PartCounter(inbox).open()
    again.close()
    counter.path.write_text('{"next_part": 0, "next_seq": 3}')
    with pytest.raises(BadInput, match="key 'next_part'"):
        PartCounter(inbox).open()
    counter.path.write_text("garbage")
    with pytest.raises(BadInput, match="not a gauge state file"):
        PartCounter(inbox).open()


@pytest.mark.parametrize(("mode", "next_part"), [("free", 10), ("request", 8)])
def test_a_lost_state_file_counts_the_rejected_records_that_used_a_part(
        tmp_path: Path, mode: str, next_part: int) -> None:
    inbox = tmp_path / "inbox"
    (inbox / "rejected").mkdir(parents=True)
    (inbox / "0000000011-000006.json").write_text("{}")
    for seq, kind, part in ((12, "implausible", 7), (13, "garbled", 9)):
        record = {"part": part, "dimension": None, "rejected": f"{kind}: x"}
        (inbox / "rejected" / f"00000000{seq}-{kind}.json").write_text(json.dumps(record))
    (inbox / "rejected" / "0000000009-fault.json").write_text("not JSON")  # says no part
    counter = PartCounter(inbox, mode=mode)
    counter.open()
    counter.close()
    # free mode: every rejected line was a part; request mode: only the implausible one (the
    # garbled answer's number went to the retry, which would be in the inbox)
    assert (counter.next_part, counter.next_seq) == (next_part, 14)


def test_write_record_is_atomic_and_sorts_by_arrival(tmp_path: Path) -> None:
    from datetime import UTC, datetime

    from ncpost.gauge.records import MeasurementRecord
    now = datetime(2026, 12, 14, tzinfo=UTC)
    late = MeasurementRecord(17, Decimal("9.4362"), "mm", "g", now, "+    9.4362  =A")
    path = write_record(tmp_path, late, 9)
    assert path == tmp_path / "0000000009-000017.json"
    assert parse_record(path.read_text()).dimension == Decimal("9.4362")
    bad = MeasurementRecord(18, None, "mm", "g", now, "x", rejected="garbled: x")
    assert write_record(tmp_path, bad, 10) == tmp_path / "rejected" / "0000000010-garbled.json"
    assert sorted(os.listdir(tmp_path)) == ["0000000009-000017.json", "rejected"]  # no temp left


def _queue_loop(tmp_path: Path, **gauge: Any) -> tuple[Loop, queue.Queue]:
    box: queue.Queue = queue.Queue()
    return Loop(tmp_path, box, **gauge), box


@pytest.mark.slow
def test_a_remeasure_is_a_second_record_for_the_same_part(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, request_interval=60.0)
    with loop:
        box.put(Decimal("9.4410"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        box.put(Decimal("9.4350"))
        path = loop.listener.request_remeasure(1, timeout=5.0)
        assert path is not None and path.name == "0000000002-000001.json"
        assert parse_record(path.read_text()).dimension == Decimal("9.4350")
        # nothing to read: None after the timeout, and the loop goes on
        started = time.monotonic()
        assert loop.listener.request_remeasure(1, timeout=0.3) is None
        assert time.monotonic() - started < 2.0
        box.put(Decimal("9.4351"))
        again = loop.listener.request_remeasure(1, timeout=5.0)
        assert again is not None
    found = records(loop.inbox)
    assert [(r["part"], r["dimension"]) for r in found] == [(1, 9.441), (1, 9.435), (1, 9.4351)]
    assert loop.listener.stats["remeasured"] == 2


@pytest.mark.slow
def test_a_remeasure_cut_off_by_a_lost_port_is_asked_again_after_it(tmp_path: Path) -> None:
    box: queue.Queue = queue.Queue()
    loop = Loop(tmp_path, box, request_interval=60.0, faults={2: Fault.DISCONNECT})
    with loop:
        box.put(Decimal("9.4410"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        box.put(Decimal("9.4350"))
        path = loop.listener.request_remeasure(1, timeout=10.0)  # its STX takes the port down
        assert path is not None
        assert parse_record(path.read_text()).dimension == Decimal("9.4350")
    assert loop.listener.stats["port_lost"] == 1
    assert [(r["part"], r["dimension"]) for r in records(loop.inbox)] == [(1, 9.441), (1, 9.435)]


def test_remeasures_from_many_threads_each_get_their_own_reading(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, request_interval=60.0)
    with loop:
        box.put(Decimal("9.4400"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        wanted = values(6, "9.4300")
        for value in wanted:
            box.put(value)
        results: list[Path | None] = []
        threads = [threading.Thread(target=lambda: results.append(
            loop.listener.request_remeasure(1, timeout=10.0))) for _ in wanted]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(15)
    assert len(results) == 6 and None not in results
    assert len({str(p) for p in results}) == 6
    again = [parse_record(p.read_text()) for p in results if p is not None]
    assert {r.part for r in again} == {1}
    assert sorted(r.dimension for r in again) == wanted
    assert len(records(loop.inbox)) == 7


def test_a_remeasure_free_running_reads_the_part_on_the_gauge_again(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, mode="free")
    with loop:
        box.put(Decimal("9.4400"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        path = loop.listener.request_remeasure(1, timeout=5.0)
        assert path is not None and path.name == "0000000002-000001.json"
        assert parse_record(path.read_text()).dimension == Decimal("9.4400")
        box.put(Decimal("9.4410"))  # the machine's contact: the next part
        wait_for(lambda: len(records(loop.inbox)) == 3)
        again = loop.listener.request_remeasure(2, timeout=5.0)
        assert again is not None and again.name == "0000000004-000002.json"
        box.put(Decimal("9.4420"))
        wait_for(lambda: len(records(loop.inbox)) == 5)
    found = records(loop.inbox)
    assert [(r["part"], r["dimension"]) for r in found] == [
        (1, 9.44), (1, 9.44), (2, 9.441), (2, 9.441), (3, 9.442)]
    assert [line[:12] for line in loop.emulator.sent] == [format_line(Decimal(v))[:12] for v in
                                                          ("9.4400", "9.4400", "9.4410",
                                                           "9.4410", "9.4420")]
    stats = loop.listener.stats
    assert (stats["accepted"], stats["remeasured"]) == (5, 2)
    assert "no_reading" not in stats and "rejected" not in stats
    state = json.loads((loop.state / "gauge-state.json").read_text())
    assert state == {"next_part": 4, "next_seq": 6}


@pytest.mark.slow
def test_a_free_remeasure_frees_a_paused_counter_and_gets_one_line(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, mode="free", timeout=0.3)
    with loop:
        box.put(Decimal("9.4400"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        stray = os.open(loop.emulator.device, os.O_WRONLY | os.O_NOCTTY)
        try:
            os.write(stray, DC3)  # a stray XOFF: the answer to the STX waits in the counter
        finally:
            os.close(stray)
        time.sleep(0.1)
        started = time.monotonic()
        path = loop.listener.request_remeasure(1, timeout=5.0)
        waited = time.monotonic() - started
        assert path is not None and parse_record(path.read_text()).part == 1
        box.put(Decimal("9.4410"))
        wait_for(lambda: len(records(loop.inbox)) == 3)
        time.sleep(0.3)  # a doubled answer would show up as a part by now
    assert waited >= 0.3  # the first STX went unanswered; DC1 + STX brought the line
    assert [(r["part"], r["dimension"]) for r in records(loop.inbox)] == [
        (1, 9.44), (1, 9.44), (2, 9.441)]
    assert len(loop.emulator.sent) == 3


def test_a_free_remeasure_of_a_part_no_longer_on_display_is_refused(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, mode="free", faults={3: Fault.GARBLED})
    with loop:
        box.put(Decimal("9.4400"))
        box.put(Decimal("9.4410"))
        wait_for(lambda: len(records(loop.inbox)) == 2)
        assert loop.listener.request_remeasure(1, timeout=5.0) is None  # part 2 is on display
        box.put(Decimal("9.4420"))  # its line is garbled: the display shows an unknown part
        wait_for(lambda: len(rejected(loop.inbox)) == 1)
        assert loop.listener.request_remeasure(2, timeout=5.0) is None
        time.sleep(0.3)
    assert [(r["part"], r["dimension"]) for r in records(loop.inbox)] == [(1, 9.44), (2, 9.441)]
    assert len(loop.emulator.sent) == 3  # no STX went out
    assert loop.listener.stats["remeasure_stale"] == 2
    stale = [(e["part"], e["on_display"]) for e in loop.events
             if e["event"] == "gauge.remeasure_stale"]
    assert stale == [(1, 2), (2, None)]


@pytest.mark.slow
def test_a_free_remeasure_with_no_answer_gives_up_after_its_retries(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, mode="free")
    with loop:
        box.put(Decimal("9.4400"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        loop.stop_emulator.set()  # the counter goes silent, its port stays
        loop.emulator_thread.join(5)
        started = time.monotonic()
        assert loop.listener.request_remeasure(1, timeout=5.0) is None
        assert 0.8 <= time.monotonic() - started < 3.0  # four tries of 0.2 s each
        assert loop.listener.connected.is_set()
    assert [(r["part"], r["dimension"]) for r in records(loop.inbox)] == [(1, 9.44)]
    assert loop.listener.stats["no_reading"] == 1
    idle = Listener(fast_profile(mode="free"), "/nonexistent", tmp_path / "other")
    assert idle.request_remeasure(1, timeout=5.0) is None  # not running
    with pytest.raises(ValueError):
        idle.request_remeasure(0, timeout=1.0)


def test_the_emulator_takes_values_from_a_callable(tmp_path: Path) -> None:
    parts: Iterator[Decimal] = iter(values(5))
    calls = {"n": 0}

    def grinder() -> Decimal | None:
        calls["n"] += 1
        if calls["n"] % 3:  # not ready most of the time
            return None
        return next(parts)  # StopIteration ends the emulator

    with Loop(tmp_path, grinder, mode="free") as loop:
        loop.finish(5)
    assert_in_order(records(loop.inbox), values(5))


@pytest.mark.slow
def test_a_port_that_never_comes_is_retried_with_backoff_until_stop(tmp_path: Path) -> None:
    events: list[dict[str, Any]] = []
    listener = Listener(fast_profile(), str(tmp_path / "ttyUSB9"), tmp_path / "inbox",
                        log=events.append)
    stop = threading.Event()
    thread = threading.Thread(target=listener.run, args=(stop,))
    thread.start()
    time.sleep(0.6)
    stop.set()
    thread.join(2)
    assert not thread.is_alive()
    kinds = [e["event"] for e in events]
    assert kinds == ["gauge.port_unavailable", "gauge.stopped"]  # said once, not every retry
    assert events[0]["retry_in"] == 0.05


def test_faults_can_be_injected_while_it_runs(tmp_path: Path) -> None:
    loop, box = _queue_loop(tmp_path, mode="free")
    with loop:
        box.put(Decimal("9.4350"))
        wait_for(lambda: len(records(loop.inbox)) == 1)
        loop.emulator.inject(Fault.FAULT)
        loop.emulator.inject(Fault.GARBLED)
        for value in values(3, "9.4360"):
            box.put(value)
        wait_for(lambda: loop.listener.stats.get("accepted") == 2)
    assert dims(records(loop.inbox)) == [Decimal("9.4350"), Decimal("9.4362")]
    assert [r["rejected"].split(":")[0] for r in rejected(loop.inbox)] == ["fault", "garbled"]
    assert loop.emulator.sent[1] == b"+    9.4360 ? A\r\n"


def test_an_inch_counter_is_read_in_the_profiles_unit(tmp_path: Path) -> None:
    inch = Profile.model_validate({"process": {"unit": "inch", "desired": 0.3715,
                                               "tolerance": 0.0002},
                                   "law": {"e_lim": 0.0001}})
    emulator = Emulator([Decimal("0.3715"), Decimal("0.3716")], profile=inch, interval=0.0)
    stop = threading.Event()
    listener = Listener(fast_profile(mode="free"), emulator.open(), tmp_path / "inbox")
    threads = [threading.Thread(target=emulator.run, args=(stop,)),
               threading.Thread(target=listener.run, args=(stop,))]
    for thread in threads:
        thread.start()
    try:
        threads[0].join(10)
        wait_for(lambda: listener.stats.get("accepted") == 2)
    finally:
        stop.set()
        for thread in threads:
            thread.join(5)
        emulator.close()
    found = records(tmp_path / "inbox")
    assert [(r["dimension"], r["unit"], r["raw"]) for r in found] == [
        (9.4361, "mm", '+    0.3715 "=A'), (9.43864, "mm", '+    0.3716 "=A')]

"""Re-measures, with a law that screens readings: the service in this process (real store,
real watcher, real files) so the test can register that law."""

from __future__ import annotations

import contextlib
import io
import queue
import threading
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import pytest
from support.remeasure import Running, Screening
from support.service import (
    record_text,
    wait_until,
    write_profile,
    write_record,
)

from ncpost.laws import LAWS, register
from ncpost.laws.smtilc import SMTILC
from ncpost.loop.config import resolve_config
from ncpost.loop.log import EventLog
from ncpost.loop.service import Service
from ncpost.loop.store import Store
from ncpost.profile import load_profile


@pytest.fixture(autouse=True)
def screening_law():
    register(Screening)
    yield
    LAWS.pop(Screening.name)


def decisions(state: Path) -> list[tuple[int, str, float]]:
    with Store(state, create=False) as store:
        return [(h["part"], h["action"], h["measured"]) for h in store.history()]


def test_without_a_gauge_port_it_decides_on_the_first_reading(tmp_path):
    with Running(tmp_path) as run:
        write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4450"))
        wait_until(lambda: run.events("drop"), what="the drop")
    with Store(tmp_path / "state", create=False) as store:
        first, final = store.history()
    assert (first["action"], first["program"]) == ("remeasure", None)
    assert "chip on the part" in first["reason"]
    assert final["measured"] == 9.445 and final["action"] in ("compensate", "limit")
    assert final["reason"].startswith("no gauge port to ask for a re-measure")
    expected = Screening(SMTILC(None).settings)
    assert final["compensation_next"] == expected.update(9.445, 0.0, remeasured=True
                                                         ).compensation_next


def test_the_second_reading_is_the_one_learned_from(tmp_path):
    inbox = tmp_path / "inbox"
    asked: list[tuple[int, float]] = []

    def gauge_again(part: int, timeout: float) -> Path | None:
        # What the gauge listener does on request: the next reading, as a record for `part`.
        asked.append((part, timeout))
        return write_record(inbox, f"{part:06d}-again.json", record_text(part, "9.4362"))

    with Running(tmp_path, gauge_again) as run:
        write_record(inbox, "000001.json", record_text(1, "9.4450"))
        wait_until(lambda: run.events("drop"), what="the drop")
        write_record(inbox, "000002.json", record_text(2, "9.4390"))  # no re-measure needed
        wait_until(lambda: len(run.events("drop")) == 2, what="part 2")
    assert asked == [(1, 2.0)]
    assert decisions(tmp_path / "state") == [
        (1, "remeasure", 9.445), (1, "hold", 9.4362), (2, "compensate", 9.439)]
    with Store(tmp_path / "state", create=False) as store:
        statuses = [(r["record"], r["status"]) for r in store.readings()]
    assert statuses == [("000001.json", "applied"), ("000001-again.json", "remeasure"),
                        ("000002.json", "applied")]


def test_no_second_reading_alarms_and_decides_on_the_first(tmp_path):
    with Running(tmp_path, lambda part, timeout: None) as run:
        write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4450"))
        wait_until(lambda: run.events("drop"), what="the drop")
        alarms = run.events("alarm")
    assert decisions(tmp_path / "state") == [(1, "remeasure", 9.445), (1, "compensate", 9.445)]
    assert [a["kind"] for a in alarms] == ["remeasure_failed"]


def test_a_pending_remeasure_survives_a_restart(tmp_path):
    """Killed after the re-measure decision was committed, before the second reading came."""
    inbox = tmp_path / "inbox"

    def dies(part: int, timeout: float) -> Path | None:
        raise SystemExit("killed while waiting for the gauge")

    service = Running(tmp_path, dies).service
    write_record(inbox, "000001.json", record_text(1, "9.4450"))
    with pytest.raises(SystemExit):
        service.process_ready()  # the first take() lists the inbox
    service.close()
    assert decisions(tmp_path / "state") == [(1, "remeasure", 9.445)]
    assert not list(inbox.glob("*.json"))  # the first reading is committed and archived

    # Restarted, it asks the gauge again before anything else, and learns from the answer.
    asked = []

    def gauge_again(part: int, timeout: float) -> Path | None:
        asked.append(part)
        return write_record(inbox, "000001-again.json", record_text(1, "9.4355"))

    with Running(tmp_path, gauge_again) as run:
        wait_until(lambda: run.events("drop"), what="the drop")
    assert asked == [1]
    assert decisions(tmp_path / "state") == [(1, "remeasure", 9.445), (1, "hold", 9.4355)]
    assert Decimal(str(decisions(tmp_path / "state")[1][2])) == Decimal("9.4355")


@contextlib.contextmanager
def real_gauge(root: Path, emulator, gauge_toml: str) -> Iterator[tuple[io.StringIO, list]]:
    """The emulator, the gauge listener and the service, each on its own thread."""
    from ncpost.gauge.listener import Listener

    port = emulator.open()
    path = write_profile(root, law=Screening.name, service={"remeasure_timeout": 3.0})
    path.write_text(path.read_text() + f'[gauge]\nport = "{port}"\n{gauge_toml}')
    profile = load_profile(path)
    config = resolve_config(profile)
    gauge_log: list[dict] = []
    listener = Listener(profile, port, config.inbox, state_dir=config.state / "gauge",
                        log=gauge_log.append)
    out = io.StringIO()
    service = Service(config, EventLog(stream=out), listener.request_remeasure)
    stop, gauge_stop = threading.Event(), threading.Event()
    threads = [threading.Thread(target=emulator.run, args=(gauge_stop,)),
               threading.Thread(target=listener.run, args=(gauge_stop,)),
               threading.Thread(target=service.run, args=(stop,))]
    for thread in threads:
        thread.start()
    try:
        yield out, gauge_log
    finally:
        stop.set()
        gauge_stop.set()
        for thread in threads:
            thread.join(10)
        emulator.close()


def remeasured(gauge_log: list[dict]) -> list[tuple[int, str]]:
    return [(e["part"], e["dimension"]) for e in gauge_log
            if e["event"] == "gauge.reading" and e["remeasure"]]


@pytest.mark.slow
def test_remeasure_through_the_real_gauge(tmp_path):
    """STX in request mode: the listener's request_remeasure writes the second reading. The
    counter answers every STX with what it shows, as a real one; the machine's trigger file
    says when a new part is on the gauge."""
    from ncpost.gauge.emulator import Emulator, Part

    box: queue.Queue = queue.Queue()
    trigger = tmp_path / "part-ready"
    emulator = Emulator(box, on_request=True, every_stx=True, interval=0.0, trigger_file=trigger)
    toml = f'mode = "request"\ntrigger = "file"\ntrigger_file = "{trigger}"\ntimeout = 0.5\n'
    with real_gauge(tmp_path, emulator, toml) as (out, gauge_log):
        box.put(Part(Decimal("9.4450"), Decimal("9.4362")))  # part 1, its re-measure
        wait_until(lambda: '"event": "drop", "part": 1' in out.getvalue(), timeout=15,
                   what="part 1's program")
        box.put(Decimal("9.4390"))  # part 2
        wait_until(lambda: '"event": "drop", "part": 2' in out.getvalue(), timeout=15,
                   what="part 2's program")
    assert decisions(tmp_path / "state") == [
        (1, "remeasure", 9.445), (1, "hold", 9.4362), (2, "compensate", 9.439)]
    assert remeasured(gauge_log) == [(1, "9.4362")]


@pytest.mark.slow
def test_remeasure_through_the_real_gauge_free_running(tmp_path):
    """STX in free mode: the counter reads the part on the gauge again; the next part the
    machine triggers after the program still gets the next part number."""
    from ncpost.gauge.emulator import Emulator

    box: queue.Queue = queue.Queue()
    emulator = Emulator(box, interval=0.0)
    with real_gauge(tmp_path, emulator, 'mode = "free"\ntimeout = 0.5\n') as (out, gauge_log):
        box.put(Decimal("9.4450"))
        wait_until(lambda: '"event": "drop", "part": 1' in out.getvalue(), timeout=15,
                   what="part 1's program")
        box.put(Decimal("9.4390"))  # ground with that program
        wait_until(lambda: '"event": "drop", "part": 2' in out.getvalue(), timeout=15,
                   what="part 2's program")
    law = Screening(SMTILC(None).settings)
    first = law.update(9.445, 0.0, part=1)
    second = law.update(9.445, 0.0, part=1, remeasured=True)
    third = law.update(9.439, second.compensation_next, part=2)
    assert first.action == "remeasure"
    assert decisions(tmp_path / "state") == [
        (1, "remeasure", 9.445), (1, second.action, 9.445), (2, third.action, 9.439)]
    assert remeasured(gauge_log) == [(1, "9.4450")]  # what the display still showed
    parts = [e["part"] for e in gauge_log if e["event"] == "gauge.reading"]
    assert parts == [1, 1, 2]
    assert len(emulator.sent) == 3  # part 1, its re-measure, part 2


def test_a_gap_before_a_remeasured_part_is_told_once_by_its_final_decision(tmp_path):
    inbox = tmp_path / "inbox"

    def gauge_again(part: int, timeout: float) -> Path | None:
        return write_record(inbox, f"{part:06d}-again.json", record_text(part, "9.4362"))

    with Running(tmp_path, gauge_again) as run:
        write_record(inbox, "000001.json", record_text(1, "9.4390"))
        wait_until(lambda: run.events("drop"), what="part 1")
        write_record(inbox, "000003.json", record_text(3, "9.4450"))  # part 2 never came
        wait_until(lambda: len(run.events("drop")) == 2, what="part 3")
        gaps = [(e["part"], e["after"], e["missing"]) for e in run.events("part_gap")]
    with Store(tmp_path / "state", create=False) as store:
        rows = [(h["part"], h["action"], h["reason"]) for h in store.history()]
        alarms = [(a.kind, a.part, a.message, a.cleared_at) for a in store.alarms()]
    assert [(part, action) for part, action, _ in rows] == [
        (1, "compensate"), (3, "remeasure"), (3, "hold")]
    note = "no decision for part 2 (no reading came)"
    assert [reason.endswith(f"; {note}") for _, _, reason in rows] == [False, False, True]
    assert gaps == [(3, 1, 1)]
    assert alarms == [("part_missing", 2, f"{note}, seen at part 3", None)]

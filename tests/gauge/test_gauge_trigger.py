"""Request mode reads a part only when the machine says one is ready.

A real ND 28x answers every STX with what it shows; polling it without a trigger made one reading
into 410 parts in 2.5 s. The shipped profiles are run here against an emulator that answers every
STX (`every_stx`), the modem-line trigger on pyserial's `loop://` (whose DTR is its DSR), and the
profile refuses request mode without a trigger.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest
import serial
from support.loop_line import LoopCounter
from support.service import history, program_header, wait_until

from ncpost.errors import BadInput
from ncpost.gauge.emulator import Emulator, Part
from ncpost.gauge.listener import Listener
from ncpost.gauge.trigger import FileTrigger, IntervalTrigger, LineTrigger
from ncpost.profile import PROFILE_DIR, Gauge, Profile, load_profile, profile_from_dict

SHIPPED_REQUEST = ["insert_grinder_linuxcnc", "insert_grinder_sinumerik"]


# --- the profile --------------------------------------------------------------------------------

@pytest.mark.parametrize(("gauge", "key", "says"), [
    ({"mode": "request"}, "gauge.trigger", "request mode needs a trigger for each part"),
    ({"mode": "request", "request_interval": 0.0}, "gauge.trigger", "needs a trigger"),
    ({"mode": "request", "trigger": "interval"}, "gauge.request_interval",
     "0 s is no grinding cycle"),
    ({"mode": "request", "trigger": "interval", "request_interval": 4.9},
     "gauge.request_interval", "4.9 s is no grinding cycle"),
    ({"mode": "request", "trigger": "dsr", "request_interval": 30.0}, "gauge.request_interval",
     'only with trigger = "interval"'),
    ({"mode": "request", "trigger": "cts", "trigger_file": "x"}, "gauge.trigger_file",
     'only with trigger = "file"'),
    ({"mode": "free", "trigger": "file"}, "gauge.trigger", "only in request mode"),
    ({"mode": "request", "trigger": "rts"}, "gauge.trigger", "Input should be"),
    ({"protocol": "nd29x"}, "gauge.protocol", "'nd29x' is not a gauge protocol (nd28x)"),
])
def test_a_profile_that_would_poll_without_a_trigger_is_refused(
        tmp_path: Path, gauge: dict[str, Any], key: str, says: str) -> None:
    path = tmp_path / "shop.toml"
    path.write_text("[gauge]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in gauge.items()))
    with pytest.raises(BadInput) as caught:
        load_profile(path)
    line = caught.value.one_line()
    assert "\n" not in line
    assert line.startswith(f"{path}: key '{key}': ")
    assert says in line


@pytest.mark.parametrize("gauge", [
    {"mode": "request", "trigger": "dsr"}, {"mode": "request", "trigger": "ri"},
    {"mode": "request", "trigger": "file", "trigger_file": "/srv/share/part-ready"},
    {"mode": "request", "trigger": "interval", "request_interval": 5.0},
    {"mode": "free"}, {"mode": "free", "request_interval": 0.0}])
def test_a_profile_with_a_real_trigger_is_taken(gauge: dict[str, Any]) -> None:
    assert profile_from_dict({"gauge": gauge}).gauge.mode == gauge["mode"]


def test_serve_refuses_such_a_profile_in_one_line_with_exit_2(cli, tmp_path: Path) -> None:
    shipped = (PROFILE_DIR / "insert_grinder_linuxcnc.toml").read_text()
    path = tmp_path / "shop.toml"
    path.write_text(shipped.replace('trigger = "file"\n', ""))
    done = cli("serve", "--profile", path)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1
    assert f"{path}: key 'gauge.trigger': request mode needs a trigger" in done.stderr


# --- the triggers, one clock tick at a time ----------------------------------------------------

@pytest.fixture
def loop() -> Iterator[serial.SerialBase]:
    port = serial.serial_for_url("loop://", timeout=0.02)
    port.dtr = False  # loop:// wires DTR to DSR and RTS to CTS
    yield port
    port.close()


def test_a_modem_line_counts_on_its_rising_edge_once_it_stopped_bouncing(
        loop: serial.SerialBase) -> None:
    trigger = LineTrigger("dsr", debounce=0.05)
    fired = []

    def at(now: float, level: bool) -> None:
        loop.dtr = level
        if trigger.ready(loop, now):
            fired.append(now)

    at(0.00, False)
    at(0.06, False)  # inactive, known
    for k in range(10):  # a bouncing contact: never 50 ms in one state
        at(0.10 + k * 0.01, k % 2 == 0)
    at(0.20, True)
    at(0.24, True)
    assert fired == []  # 40 ms active: not yet
    at(0.26, True)
    assert fired == [0.26]
    at(0.40, True)
    at(5.00, True)  # held: still one part
    for k in range(6):  # bouncing on release, then inactive, then the next part
        at(5.10 + k * 0.01, k % 2 == 1)
    at(5.20, False)
    at(5.30, False)
    at(5.40, True)
    at(5.46, True)
    assert fired == [0.26, 5.46]


def test_a_modem_line_already_active_at_connect_is_not_a_part(loop: serial.SerialBase) -> None:
    trigger = LineTrigger("cts", debounce=0.0)
    loop.rts = True
    assert [trigger.ready(loop, t) for t in (0.0, 1.0)] == [False, False]
    loop.rts = False
    assert trigger.ready(loop, 2.0) is False
    loop.rts = True
    assert trigger.ready(loop, 3.0) is True
    trigger.connected()  # the port came back: the line is high, but this part was read
    assert trigger.ready(loop, 4.0) is False


def test_a_pty_has_no_modem_lines_and_says_so() -> None:
    import os

    master, slave = os.openpty()
    try:
        port = serial.Serial(os.ttyname(slave))
        with pytest.raises(serial.SerialException, match="cannot report DSR"):
            LineTrigger("dsr", 0.05).ready(port, 0.0)
        port.close()
    finally:
        os.close(master)
        os.close(slave)


def test_a_trigger_file_is_taken_once(tmp_path: Path) -> None:
    events: list[tuple[str, dict[str, Any]]] = []
    path = tmp_path / "part-ready"
    trigger = FileTrigger(path, lambda event, **fields: events.append((event, fields)))
    assert trigger.ready(None, 0.0) is False
    path.touch()
    assert [trigger.ready(None, t) for t in (1.0, 1.1)] == [True, False]
    assert not path.exists()
    path.mkdir()  # cannot be taken: no part, said once, and never a part per poll
    assert [trigger.ready(None, t) for t in (2.0, 2.1, 2.2)] == [False, False, False]
    assert [e for e, _ in events] == ["gauge.trigger_failed"]
    path.rmdir()
    assert trigger.ready(None, 3.0) is False
    assert [e for e, _ in events] == ["gauge.trigger_failed", "gauge.trigger_ok"]


def test_an_interval_is_counted_from_the_last_reading_across_reconnects() -> None:
    trigger = IntervalTrigger(30.0)
    assert trigger.ready(None, 100.0) is True
    trigger.read(101.0)
    trigger.connected()  # a reconnect is no new part
    assert [trigger.ready(None, t) for t in (101.0, 130.9, 131.0)] == [False, False, True]


# --- the listener with a real counter on loop:// ------------------------------------------------

@pytest.mark.slow  # holds the line for real (1.5 s)
def test_the_listener_reads_one_part_per_rising_dsr_however_long_it_is_held(
        tmp_path: Path) -> None:
    port = LoopCounter()
    profile = Profile(gauge=Gauge(mode="request", trigger="dsr", trigger_debounce=0.02,
                                  timeout=0.2, backoff_initial=0.05, backoff_max=0.2))
    events: list[dict[str, Any]] = []

    def opened() -> serial.SerialBase:
        port.open()  # asserts DTR: the line is active at connect, which is not a part
        return port

    listener = Listener(profile, "loop://", tmp_path / "inbox", log=events.append,
                        open_port=opened)
    stop = threading.Event()
    thread = threading.Thread(target=listener.run, args=(stop,), daemon=True)
    thread.start()
    try:
        assert listener.connected.wait(5)
        port.shown = Decimal("9.4362")
        time.sleep(0.3)
        assert port.asked == 0
        for shown in ("9.4371", "9.4330"):  # two parts, each holding the line 0.5 s
            port.dtr = False
            time.sleep(0.1)
            port.shown = Decimal(shown)
            port.dtr = True
            time.sleep(0.5)
    finally:
        stop.set()
        thread.join(5)
    readings = [(e["part"], e["dimension"]) for e in events if e["event"] == "gauge.reading"]
    assert readings == [(1, "9.4371"), (2, "9.4330")]
    assert port.asked == 2


# --- the shipped profiles against a counter that answers every STX -----------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED_REQUEST)
def test_a_shipped_request_profile_reads_one_part_per_trigger_not_per_poll(
        tmp_path: Path, name: str) -> None:
    """Issue 11: with `request_interval = 0` and no trigger, `serve --profile
    insert_grinder_linuxcnc` made 410 parts of one reading and ran the compensation into
    com_limit. Now the listener asks only when the machine's trigger file appears."""
    box: queue.Queue = queue.Queue()
    emulator = Emulator(box, profile=load_profile(name), on_request=True, every_stx=True,
                        interval=0.0)
    stop = threading.Event()
    thread = threading.Thread(target=emulator.run, args=(stop,), daemon=True)
    port = emulator.open()
    thread.start()
    box.put(Part(Decimal("9.4390"), Decimal("9.4390")))  # one part on the gauge, 0.004 over
    for sub in ("inbox", "jobs", "state"):
        (tmp_path / sub).mkdir()
    state, log = tmp_path / "state", tmp_path / "serve.stderr"

    def events(kind: str) -> list[dict[str, Any]]:
        # whole lines only: serve may be writing the last one as we read
        lines = log.read_text().split("\n")[:-1] if log.exists() else []
        return [e for e in map(json.loads, filter(lambda x: x.startswith("{"), lines))
                if e["event"] == kind]

    try:
        with log.open("w") as err:  # the profile by its name, as a user gives it
            serve = subprocess.Popen(
                [sys.executable, "-m", "ncpost", "serve", "--profile", name, "--port", port,
                 "--inbox", str(tmp_path / "inbox"), "--jobs", str(tmp_path / "jobs"),
                 "--state", str(state)], stderr=err, stdout=subprocess.DEVNULL, cwd=tmp_path)
        try:
            wait_until(lambda: events("gauge.connected") or serve.poll() is not None,
                       what="the listener")
            assert serve.poll() is None, log.read_text()
            time.sleep(2.5)  # the counter answers any STX: unasked, it is not asked
            assert events("gauge.reading") == []
            (state / "gauge" / "part-ready").touch()  # the machine: a part is on the gauge
            wait_until(lambda: events("drop"), timeout=20, what="the part's program")
            time.sleep(1.0)
            readings = events("gauge.reading")
            serve.terminate()
            assert serve.wait(10) == 0
        finally:
            if serve.poll() is None:
                serve.kill()
                serve.wait(10)
    finally:
        stop.set()
        thread.join(5)
        emulator.close()
    assert [(r["part"], r["dimension"]) for r in readings] == [(1, "9.4390")]
    decided = history(state)
    assert [h["part"] for h in decided] == [1]
    program = next((tmp_path / "jobs").iterdir())
    header = program_header(program)
    assert header is not None and header[0] == 2
    assert abs(header[1]) <= Decimal("0.01")  # one error of 0.004, one step (c_max)

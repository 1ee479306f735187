"""Pseudo-terminal pitfalls, measured; and the emulator and listener each against a bare pty."""

from __future__ import annotations

import contextlib
import errno
import os
import queue
import select
import termios
import time
import tty
from collections.abc import Iterator
from decimal import Decimal
from typing import Any

import pytest
import serial
from support.pty import GAUGE, read_lines, served

from ncpost.gauge.emulator import READER_GRACE, Emulator, Fault
from ncpost.gauge.records import DC1, DC3, STX, RecordError, format_line, parse_line
from ncpost.gauge.serialport import is_pty, open_serial

LINE = format_line(Decimal("9.4362"))


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    """A raw pty; we hold the master, nobody holds the slave."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    tty.setraw(slave)
    os.close(slave)
    yield master, path
    os.close(master)


def read_master(master: int, want: int, timeout: float = 3.0) -> bytes:
    data = b""
    end = time.monotonic() + timeout
    while len(data) < want and time.monotonic() < end:
        if select.select([master], [], [], 0.05)[0]:
            data += os.read(master, 4096)
    return data


# --- the pitfalls ------------------------------------------------------------------------------

def test_pyserial_open_discards_what_was_written_before_it() -> None:
    master, slave = os.openpty()  # the naive emulator: it keeps the slave open and writes at once
    try:
        tty.setraw(slave)
        os.write(master, LINE)
        port = open_serial(os.ttyname(slave), GAUGE)
        try:
            assert port.read_until(b"\r\n") == b""  # gone: open() flushed the input queue
            os.write(master, LINE)
            assert port.read_until(b"\r\n") == LINE
        finally:
            port.close()
    finally:
        os.close(slave)
        os.close(master)


@pytest.mark.slow
def test_the_emulator_waits_for_a_late_reader_before_its_first_line() -> None:
    values = [Decimal("9.4350"), Decimal("9.4351"), Decimal("9.4352")]
    with Emulator(values, interval=0.0) as emulator:
        thread, stop = served(emulator)
        time.sleep(0.4)  # the emulator is running, nobody reads
        port = open_serial(emulator.path, GAUGE)
        try:
            assert read_lines(port, 3) == [format_line(v, status="=") for v in values]
        finally:
            port.close()
        thread.join(5)
        assert not thread.is_alive()


def test_reading_the_master_after_every_slave_is_closed_raises_eio(pty_pair: Any) -> None:
    master, path = pty_pair
    with pytest.raises(OSError) as caught:
        os.read(master, 10)
    assert caught.value.errno == errno.EIO
    assert _hup(master)  # poll says so without reading
    port = open_serial(path, GAUGE)
    assert not _hup(master)
    port.close()
    with pytest.raises(OSError) as again:
        os.read(master, 10)
    assert again.value.errno == errno.EIO


def _hup(fd: int) -> bool:
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    return any(event & select.POLLHUP for _, event in poller.poll(0))


def test_the_emulator_outlives_its_reader_leaving_and_coming_back() -> None:
    values = [Decimal("9.4350") + Decimal("0.0001") * i for i in range(4)]
    with Emulator(values, on_request=True) as emulator:
        thread, stop = served(emulator)
        got = []
        for _ in range(4):  # each time a new reader: the master sees EIO in between
            port = open_serial(emulator.path, GAUGE)
            port.write(STX)
            got += read_lines(port, 1)
            port.close()
        thread.join(5)
        assert got == [format_line(v) for v in values]
        assert not thread.is_alive()


def test_readline_with_a_timeout_returns_a_partial_line(pty_pair: Any) -> None:
    master, path = pty_pair
    port = open_serial(path, GAUGE)
    try:
        os.write(master, b"+    9.43")
        partial = port.readline()  # returns at the timeout, with no terminator
        assert partial == b"+    9.43"
        os.write(master, b"62  =A\r\n")
        assert port.read_until(b"\r\n") == b"62  =A\r\n"
        # taken as lines they would be two garbage readings; the terminator check refuses both
        with pytest.raises(RecordError, match="unterminated"):
            parse_line(partial)
        with pytest.raises(RecordError, match="short"):
            parse_line(b"62  =A\r\n")
    finally:
        port.close()


def test_a_pty_can_be_reopened_with_the_counters_frame(pty_pair: Any) -> None:
    master, path = pty_pair
    assert is_pty(path) and not is_pty("/dev/null")
    try:  # what pyserial alone does here: on Linux 6.x the second open fails
        for _ in range(2):
            serial.Serial(path, 9600, bytesize=7, parity="E", stopbits=2).close()
    except termios.error as exc:
        assert exc.args[0] == errno.EINVAL
    for _ in range(3):
        port = open_serial(path, GAUGE)
        os.write(master, LINE)
        assert port.read_until(b"\r\n") == LINE
        port.close()


# --- the emulator against a bare reader --------------------------------------------------------

@pytest.mark.slow
def test_the_emulator_pauses_on_xoff_and_resumes_on_xon() -> None:
    values = [Decimal("9.4330") + Decimal("0.0001") * i for i in range(30)]
    with Emulator(values, interval=0.02) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            stream = b"".join(read_lines(port, 2))
            port.write(DC3)
            time.sleep(0.1)
            stream += port.read(port.in_waiting)  # at most a line already on its way
            time.sleep(0.3)
            assert port.in_waiting == 0  # 15 lines were due; none came
            port.write(DC1)
            end = time.monotonic() + 5
            while len(stream) < 30 * len(LINE) and time.monotonic() < end:
                stream += port.read_until(b"\r\n")
            assert stream == b"".join(format_line(v) for v in values)
        finally:
            port.close()
            stop.set()
            thread.join(5)


@pytest.mark.slow
def test_the_emulator_waits_until_its_last_line_is_read_before_it_closes() -> None:
    values = [Decimal("9.4350"), Decimal("9.4351")]
    with Emulator(values, interval=0.0) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            time.sleep(0.4)  # both lines sent, none read: closing the master now would lose them
            assert thread.is_alive()
            assert read_lines(port, 2) == [format_line(v) for v in values]
            thread.join(5)
            assert not thread.is_alive()
        finally:
            port.close()


@pytest.mark.slow
def test_the_free_running_emulator_answers_stx_with_the_part_on_display() -> None:
    box: queue.Queue = queue.Queue()
    first, second = Decimal("9.4350"), Decimal("9.4351")
    with Emulator(box, interval=0.5) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            port.write(STX)  # no part yet: nothing on display, nothing to answer
            time.sleep(0.3)
            assert port.in_waiting == 0
            box.put(first)
            box.put(second)
            assert read_lines(port, 1) == [format_line(first)]
            port.write(STX)  # within the interval: the same part again, not the next one
            started = time.monotonic()
            assert read_lines(port, 1) == [format_line(first)]
            assert time.monotonic() - started < 0.3
            assert read_lines(port, 1) == [format_line(second)]
            port.write(DC3 + STX)  # paused: the answer waits; DC1 + STX sends it once
            time.sleep(0.2)
            assert port.in_waiting == 0
            port.write(DC1 + STX)
            assert read_lines(port, 1) == [format_line(second)]
            time.sleep(0.2)
            assert port.in_waiting == 0
            assert emulator.sent == [format_line(v) for v in (first, first, second, second)]
        finally:
            port.close()
            stop.set()
            thread.join(5)


@pytest.mark.parametrize("on_request", [False, True])
def test_the_emulator_on_a_given_port(pty_pair: Any, on_request: bool) -> None:
    master, path = pty_pair  # the emulator opens the slave; we read the other end
    values = [Decimal("9.4350"), Decimal("9.4351"), Decimal("9.4352")]
    emulator = Emulator(values, path, on_request=on_request, interval=0.0)
    assert emulator.open() == path
    thread, stop = served(emulator)
    try:
        if on_request:
            assert read_master(master, 1, timeout=0.3) == b""  # silent until asked
            os.write(master, STX)
            assert read_master(master, len(LINE)) == format_line(values[0])
            os.write(master, STX + STX)
            assert read_master(master, 2 * len(LINE)) == b"".join(
                format_line(v) for v in values[1:])
        else:
            assert read_master(master, 3 * len(LINE)) == b"".join(format_line(v) for v in values)
    finally:
        stop.set()
        thread.join(5)
        emulator.close()


@pytest.mark.parametrize("flush_after", [0.2, pytest.param(None, marks=pytest.mark.slow)])
def test_the_first_line_waits_for_the_readers_flush_not_just_its_open(
        flush_after: float | None) -> None:
    # pyserial opens, configures, then flushes: a line written in between is lost. A reader that
    # takes 0.2 s between the two still gets the first line (an emulator that wrote on the open
    # alone would lose it every time); one that never flushes (cat) gets it after the grace.
    with Emulator([Decimal("9.4350")], interval=0.0) as emulator:
        thread, stop = served(emulator)
        opened = time.monotonic()
        fd = os.open(emulator.path, os.O_RDWR | os.O_NOCTTY)
        try:
            if flush_after is not None:
                time.sleep(flush_after)
                termios.tcflush(fd, termios.TCIFLUSH)
            assert read_master(fd, len(LINE)) == format_line(Decimal("9.4350"))
            if flush_after is None:
                assert time.monotonic() - opened >= READER_GRACE - 0.05
        finally:
            stop.set()
            thread.join(5)
            os.close(fd)


def test_a_disconnect_on_a_given_port_closes_and_reopens_it(pty_pair: Any) -> None:
    master, path = pty_pair
    values = [Decimal("9.4350"), Decimal("9.4351")]
    emulator = Emulator(values, path, interval=0.0, faults={2: Fault.DISCONNECT}, outage=0.2)
    emulator.open()
    thread, stop = served(emulator)
    try:
        assert read_master(master, len(LINE)) == format_line(values[0])
        wait = time.monotonic() + 2
        while not _hup(master) and time.monotonic() < wait:  # the port went away...
            time.sleep(0.005)
        assert _hup(master)
        data = b""
        while len(data) < len(LINE) and time.monotonic() < wait + 3:  # ...and came back
            with contextlib.suppress(OSError):  # EIO while it is closed
                data += read_master(master, len(LINE), timeout=0.1)
        assert data == format_line(values[1])
    finally:
        stop.set()
        thread.join(5)
        emulator.close()

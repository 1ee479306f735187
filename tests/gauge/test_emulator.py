"""The emulated counter's parts that read differently the second time: a chip on the part spoils
the first reading only, a re-measure (STX, free-running) reads the part's true size."""

from __future__ import annotations

import queue
import subprocess
import time
from decimal import Decimal
from pathlib import Path

import pytest
from support.pty import GAUGE, first_line, ncpost, read_lines, served

from ncpost.errors import BadInput
from ncpost.gauge.emulator import Emulator, Fault, Part, series_readings
from ncpost.gauge.records import STX, format_line
from ncpost.gauge.serialport import open_serial
from ncpost.sim.series import parse_series

CHIP = Part(Decimal("9.4569"), Decimal("9.4350"))  # 21.9 um of chip on a part of 9.4350


def test_a_part_is_its_size_plus_the_gauge_error_then_its_size() -> None:
    assert Part.of(9.435, 0.0219) == CHIP
    assert Part.of(Decimal("9.4361")) == Part(Decimal("9.4361"), Decimal("9.4361"))
    series = parse_series("part,dimension,gauge_error\n1,9.435,0.0219\n2,9.4361,0\n3,9.43,-0.002\n")
    assert series_readings(series) == [
        CHIP, Part(Decimal("9.4361"), Decimal("9.4361")),
        Part(Decimal("9.428"), Decimal("9.43"))]


@pytest.mark.parametrize(("row", "message", "key"), [
    ("1,123456.5,0", "part 1: 123456.5 does not fit", "dimension"),
    ("1,9.4,999999", "part 1: 1000008.4 does not fit", "gauge_error"),
])
def test_a_reading_the_counter_cannot_show_is_bad_input(row: str, message: str, key: str) -> None:
    series = parse_series(f"part,dimension,gauge_error\n{row}\n", source="s.csv")
    with pytest.raises(BadInput) as caught:
        series_readings(series)
    assert message in str(caught.value) and f"'{key}'" in str(caught.value)


@pytest.mark.slow
def test_free_running_the_first_line_has_the_error_and_a_remeasure_has_not() -> None:
    box: queue.Queue = queue.Queue()
    clean = Decimal("9.4351")
    with Emulator(box, interval=1.0) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            box.put(CHIP)
            box.put(clean)  # a plain value reads the same both times
            assert read_lines(port, 1) == [format_line(CHIP.first, status=">")]
            port.write(STX)  # within the interval: the part on the gauge, cleaned
            assert read_lines(port, 1) == [format_line(CHIP.again)]
            port.write(STX)  # and again: still clean
            assert read_lines(port, 1) == [format_line(CHIP.again)]
            assert read_lines(port, 1) == [format_line(clean)]
            port.write(STX)
            assert read_lines(port, 1) == [format_line(clean)]
            assert emulator.sent == [format_line(CHIP.first, status=">")] + [
                format_line(v) for v in (CHIP.again, CHIP.again, clean, clean)]
        finally:
            port.close()
            stop.set()
            thread.join(5)


def test_a_fault_spoils_the_first_line_not_the_remeasure() -> None:
    box: queue.Queue = queue.Queue()
    with Emulator(box, interval=1.0, faults={1: Fault.GARBLED}) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            box.put(CHIP)
            assert read_lines(port, 1) == [b"+    9.456y  >A\r\n"]  # 9 with bit 6 flipped
            port.write(STX)
            assert read_lines(port, 1) == [format_line(CHIP.again)]
        finally:
            port.close()
            stop.set()
            thread.join(5)


def test_on_request_every_stx_is_the_next_parts_first_reading() -> None:
    """The counter cannot tell a re-measure's STX from the next part's, so `again` is unused."""
    parts = [CHIP, Part(Decimal("9.4330"), Decimal("9.4320"))]
    with Emulator(parts, on_request=True) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            port.write(STX)
            assert read_lines(port, 1) == [format_line(CHIP.first, status=">")]
            port.write(STX)
            assert read_lines(port, 1) == [format_line(Decimal("9.4330"))]
            thread.join(5)
            assert not thread.is_alive()  # no more parts, every line read: it ended
        finally:
            port.close()
            stop.set()


@pytest.mark.slow  # waits out the counter's real timing (~0.5 s)
def test_every_stx_is_answered_with_the_part_on_display_as_a_real_counter(
        tmp_path: Path) -> None:
    """A real ND 28x answers any STX with what it shows: the same part again and again, until
    the machine measures the next one (and says so: the trigger file)."""
    box: queue.Queue = queue.Queue()
    trigger = tmp_path / "part-ready"
    with Emulator(box, on_request=True, every_stx=True, interval=0.0, trigger_file=trigger,
                  faults={2: Fault.GARBLED}) as emulator:
        thread, stop = served(emulator)
        port = open_serial(emulator.path, GAUGE)
        try:
            port.write(STX)  # nothing measured yet: no answer
            assert read_lines(port, 1, timeout=0.5) == []
            box.put(CHIP)
            wait = time.monotonic() + 5
            while not trigger.exists() and time.monotonic() < wait:
                time.sleep(0.01)
            trigger.unlink()  # as the listener takes it
            answers = []
            for _ in range(3):
                port.write(STX)
                answers += read_lines(port, 1)
            assert answers == [format_line(CHIP.first, status=">")] + [
                format_line(CHIP.again)] * 2
            box.put(Decimal("9.4330"))  # the next part, its first answer spoiled by noise
            while not trigger.exists() and time.monotonic() < wait:
                time.sleep(0.01)
            port.write(STX)
            (garbled,) = read_lines(port, 1)
            assert garbled != format_line(Decimal("9.4330"))
            port.write(STX)  # the retry reads the part's first reading after all
            assert read_lines(port, 1) == [format_line(Decimal("9.4330"))]
        finally:
            port.close()
            stop.set()
            thread.join(5)
    with pytest.raises(ValueError, match="needs on_request"):
        Emulator([], every_stx=True)


@pytest.mark.slow
def test_emulate_a_series_with_a_gauge_error_column(tmp_path: Path) -> None:
    """`ncpost gauge emulate --series`: the first line with the gauge error, the STX answer
    without it, then the next part."""
    series = tmp_path / "series.csv"
    series.write_text("part,dimension,gauge_error\n1,9.4350,0.0219\n2,9.4362,0\n")
    emulate = ncpost("gauge", "emulate", "--series", str(series), "--interval", "2",
                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        port = open_serial(first_line(emulate), GAUGE)
        try:
            assert read_lines(port, 1) == [b"+    9.4569  >A\r\n"]
            started = time.monotonic()
            port.write(STX)
            assert read_lines(port, 1) == [b"+    9.4350  =A\r\n"]
            assert time.monotonic() - started < 1.5  # the answer, not the next part's line
            assert read_lines(port, 1) == [b"+    9.4362  =A\r\n"]
            assert emulate.wait(30) == 0  # its last line read, it ends
        finally:
            port.close()
    finally:
        if emulate.poll() is None:
            emulate.kill()
            emulate.wait()


@pytest.mark.parametrize(("args", "expected"), [
    (["--interval", "nan"], "key '--interval': --interval must be a number of seconds >= 0 "
                            "(got nan)"),
    (["--interval", "inf"], "key '--interval': --interval must be a number of seconds >= 0"),
    (["--outage", "nan"], "key '--outage': --outage must be a number of seconds >= 0 (got nan)"),
    (["--port", "bogus://x"], "key '--port': 'bogus://x': invalid URL, protocol 'bogus' not"),
    (["--port", "socket://host:notaport"], "key '--port': cannot open socket://host:notaport"),
    (["--port", "/dev/no-such-gauge"], "key '--port': cannot open /dev/no-such-gauge"),
])
def test_a_bad_emulator_option_is_exit_2_naming_it(tmp_path, args, expected, cli):
    """As the listener's: a nan interval (it passed `< 0` and waited), a port URL pyserial does
    not know or cannot open (exit 1, 'error: ValueError' / 'SerialException')."""
    series = tmp_path / "s.csv"
    series.write_text("part,dimension\n1,9.435\n")
    done = cli("gauge", "emulate", "--series", series, *args, timeout=20)
    assert done.returncode == 2, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"ncpost: <input>: {expected}"), line
    assert done.stdout == ""

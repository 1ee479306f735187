"""The ND 28x counter, emulated on a pseudo-terminal, so the whole loop runs with no hardware.

It behaves like the counter where the listener can tell: 15-character records with CR LF, one
line per STX (or free-running at an interval), DC3/DC1 pause and resume its output; and it can
misbehave on purpose (a garbled line, a `?` fault record, a lost line, an unplugged port, a stray
XOFF) so that tests can prove the listener outlives each of them.

Two traps of a pty pair shape the code. pyserial's open() flushes the input queue, so a line
written before the reader finished opening is silently lost: we keep no slave descriptor open
ourselves, so the master reports POLLHUP until a reader opens the slave, and packet mode
(TIOCPKT) tells us when that reader has flushed (TIOCPKT_FLUSHREAD); only then is a line safe.
And once every slave descriptor is closed, reading the master raises EIO: that means "the reader
went away", and we wait for the next one instead of dying.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import fcntl
import os
import queue
import select
import struct
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

import serial

from ncpost.errors import BadInput
from ncpost.gauge.protocols import find_protocol
from ncpost.gauge.records import VALUE_WIDTH, format_line
from ncpost.gauge.serialport import QUANTUM, open_serial
from ncpost.numbers import dec
from ncpost.profile import Gauge, Profile
from ncpost.sim.series import Series

LogFn = Callable[[dict[str, Any]], None]


@dataclass(frozen=True)
class Part:
    """One part on the gauge: what the counter reads first, and what it reads on a re-measure.

    A chip or coolant on the part spoils only the first reading (docs/interface.md 4: a re-measure
    reads the true dimension), so a source can say "first X, then Y". A plain value is a part
    that reads the same both times.
    """

    first: Decimal
    again: Decimal

    @classmethod
    def of(cls, dimension: float | Decimal, gauge_error: float | Decimal = 0) -> Part:
        """The part of true size `dimension` whose first reading is off by `gauge_error`."""
        size = dec(dimension)
        return cls(size + dec(gauge_error), size)


Value = float | Decimal | Part
Source = Callable[[], Value | None] | Iterable[Value] | queue.Queue
READER_GRACE = 0.5  # a reader that never flushes (cat, minicom) gets its first line after this
DRAIN_LIMIT = 5.0  # a reader that takes nothing for this long is not waited for any more


class Fault(enum.Enum):
    """What the emulator can do wrong, to the line of one part."""

    GARBLED = "garbled"  # one value digit corrupted (a line hit by noise)
    FAULT = "fault"  # a `?` fault record instead of the value
    LOST = "lost"  # nothing sent at all
    DISCONNECT = "disconnect"  # the port goes away for `outage` seconds (USB adapter unplugged)
    XOFF = "xoff"  # output paused as if an XOFF had come, until the reader sends DC1


def parse_fault(spec: str) -> tuple[int, Fault]:
    """`N=kind` (e.g. `5=garbled`): the fault for the N-th value of the series."""
    number, sep, kind = spec.partition("=")
    names = ", ".join(f.value for f in Fault)
    if not sep or not number.strip().isdigit() or int(number) < 1:
        raise BadInput(f"'{spec}' is not N=KIND with N a positive whole number", key="--fault")
    try:
        return int(number), Fault(kind.strip().lower())
    except ValueError:
        raise BadInput(f"'{kind}' is not a fault ({names})", key="--fault") from None


def series_readings(series: Series) -> list[Part]:
    """The parts of a series on the gauge: read first as dimension plus its gauge error, read
    again (a re-measure) as the dimension."""
    parts = [Part.of(d, e) for d, e in zip(series.dimension, series.gauge_error, strict=True)]
    for number, part in zip(series.parts, parts, strict=True):
        for value, key in ((part.again, "dimension"), (part.first, "gauge_error")):
            try:
                format_line(value)
            except ValueError:
                raise BadInput(f"part {number}: {value} does not fit the counter's "
                               f"{VALUE_WIDTH}-character value field", source=series.source,
                               key=key) from None
    return parts


class ReaderGone(Exception):
    """Nobody has the port open any more."""


def _configure_slave(fd: int, gauge: Gauge) -> None:
    """Raw, at the counter's speed. A pty has no data bits or parity (it keeps CS8, no parity),
    so those are left to the reader's own settings."""
    tty.setraw(fd)
    speed = getattr(termios, f"B{gauge.baudrate}", None)
    if speed is not None:
        attrs = termios.tcgetattr(fd)
        attrs[4] = attrs[5] = speed
        with contextlib.suppress(termios.error):  # EINVAL when the speed is already that
            termios.tcsetattr(fd, termios.TCSANOW, attrs)


class _Pty:
    """Our own pseudo-terminal pair, seen from the master side only (see the module docstring)."""

    def __init__(self, gauge: Gauge, link: Path | None) -> None:
        self._gauge = gauge
        self._link = link
        self._master = -1
        self._poll = select.poll()
        self._early = bytearray()  # data that came while we waited for the reader
        self.device = ""
        self._open()

    @property
    def path(self) -> str:
        return str(self._link) if self._link is not None else self.device

    def _open(self) -> None:
        master, slave = os.openpty()
        try:
            self.device = os.ttyname(slave)
            _configure_slave(slave, self._gauge)
        finally:
            os.close(slave)
        os.set_blocking(master, False)
        fcntl.ioctl(master, termios.TIOCPKT, struct.pack("i", 1))
        self._master = master
        self._poll = select.poll()
        self._poll.register(master, select.POLLIN)
        if self._link is not None:  # a stable name that follows us, like /dev/serial/by-id
            tmp = self._link.with_name(f".{self._link.name}.{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.device, tmp)
            os.replace(tmp, self._link)

    def _events(self, timeout: float) -> int:
        ready = self._poll.poll(max(0, int(timeout * 1000)))
        return ready[0][1] if ready else 0

    def _packet(self) -> tuple[int, bytes] | None:
        """(status, data) from the master; None when the reader is gone (EIO)."""
        try:
            packet = os.read(self._master, 4096)
        except BlockingIOError:
            return 0, b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return None
            raise
        if not packet:
            return None
        if packet[0] == termios.TIOCPKT_DATA:
            return 0, packet[1:]
        return packet[0], b""

    def wait_reader(self, stop: threading.Event) -> bool:
        """Block until a reader has the slave open and has flushed its input; False on stop."""
        while not stop.is_set():
            if self._events(0) & select.POLLHUP:
                stop.wait(0.01)
                continue
            deadline = time.monotonic() + READER_GRACE
            while time.monotonic() < deadline and not stop.is_set():
                events = self._events(0.01)
                if events & select.POLLIN:
                    got = self._packet()
                    if got is None:
                        break
                    status, data = got
                    if data:  # it writes, so it is ready
                        self._early += data
                        return True
                    if status & termios.TIOCPKT_FLUSHREAD:
                        return True
                elif events & select.POLLHUP:
                    break  # it closed again before it was ready
            else:
                return not stop.is_set()
        return False

    def read(self, timeout: float) -> bytes:
        if self._early:
            data = bytes(self._early)
            self._early.clear()
            return data
        events = self._events(timeout)
        if events & select.POLLIN:
            got = self._packet()
            if got is None:
                raise ReaderGone
            return got[1]
        if events & select.POLLHUP:
            raise ReaderGone
        return b""

    def write(self, data: bytes) -> int:
        if self._events(0) & select.POLLHUP:
            raise ReaderGone  # written now, it would be flushed by the next reader's open()
        try:
            return os.write(self._master, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno == errno.EIO:
                raise ReaderGone from None
            raise

    def drain(self, stop: threading.Event) -> None:
        """Wait until the reader has taken what we wrote: closing the master discards it.

        The slave's input count (FIONREAD) is asked on a descriptor of our own, opened just for
        this; it must read 0 several times in a row, because bytes still on their way from the
        master to the slave's queue are not counted yet.
        """
        if self._events(0) & select.POLLHUP:
            return
        try:
            fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return
        try:  # EIO: the master was closed under us, nothing left to wait for
            quiet, last, moved = 0, -1, time.monotonic()
            while quiet < 10 and not stop.is_set():
                count = struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0" * 4))[0]
                quiet = quiet + 1 if count == 0 else 0
                if count != last:
                    last, moved = count, time.monotonic()
                elif time.monotonic() - moved > DRAIN_LIMIT:
                    return  # the reader stopped reading
                time.sleep(0.01)
        except OSError:
            return
        finally:
            os.close(fd)

    def reconnect(self, stop: threading.Event, outage: float) -> None:
        self.drain(stop)
        self.close()
        stop.wait(outage)
        self._open()

    def close(self) -> None:
        if self._master >= 0:
            os.close(self._master)
            self._master = -1
        if self._link is not None:
            with contextlib.suppress(OSError):
                if os.readlink(self._link) == self.device:
                    self._link.unlink()


class _Port:
    """A serial device or pyserial URL given by --port (a real port, or one end of a pair made
    elsewhere).

    A real port cannot tell whether anybody listens, so there is nothing to wait for.
    """

    def __init__(self, path: str, gauge: Gauge) -> None:
        self.path = path
        self._gauge = gauge
        try:
            self._serial = open_serial(path, gauge)
        except (serial.SerialException, OSError) as exc:  # the port the user named
            raise BadInput(f"cannot open {path}: {exc}", key="--port") from None

    def wait_reader(self, stop: threading.Event) -> bool:
        return not stop.is_set()

    def read(self, timeout: float) -> bytes:
        # waits up to the port's own timeout (QUANTUM), whatever the transport
        return self._serial.read(self._serial.in_waiting or 1)

    def write(self, data: bytes) -> int:
        return self._serial.write(data) or 0

    def drain(self, stop: threading.Event) -> None:
        self._serial.flush()

    def reconnect(self, stop: threading.Event, outage: float) -> None:
        self.close()
        stop.wait(outage)
        self._serial = open_serial(self.path, self._gauge)

    def close(self) -> None:
        self._serial.close()


def _as_callable(source: Source) -> Callable[[], Part | None]:
    """One call, one part: a value, None for "not ready yet", StopIteration for "no more"."""
    if isinstance(source, queue.Queue):
        box = source

        def take() -> Any:
            try:
                return box.get_nowait()
            except queue.Empty:
                return None
    elif callable(source):
        take = source
    else:
        items = iter(source)

        def take() -> Any:
            return next(items)

    def value() -> Part | None:
        item = take()
        if item is None or isinstance(item, Part):
            return item
        return Part(dec(item), dec(item))

    return value


def _garble(line: bytes) -> bytes:
    """The last digit of the value with bit 6 flipped, as noise on the line might leave it."""
    at = max(i for i in range(1, 1 + VALUE_WIDTH) if chr(line[i]).isdigit())
    return line[:at] + bytes([line[at] ^ 0x40]) + line[at + 1:]


class Emulator:
    """The counter: values from `source`, one line each, on its own pty or on `port`.

    `source` is an iterable (a series), a queue, or a callable that returns the next value, None
    when no part is ready yet, or raises StopIteration when there are no more (the simulated
    grinder feeds it each part it grinds). A value is a number, or a `Part` that reads
    differently the second time. Free-running it sends one line every `interval` seconds and
    answers an STX with the part it sent last (what the display still shows: a re-measure of the
    part on the gauge, so `Part.again`), taking nothing from the source;
    an STX before the first part, or while a line still waits to go out (paused by XOFF, say), is
    ignored, so a listener's DC1+STX retry does not get two lines. Once the source is done and
    its lines are read it stops, so the last part cannot be re-measured. `on_request` it answers
    each STX with the next value, and an STX that finds no value ready is answered as soon as one
    is (STX that pile up meanwhile count once); every answer is a new part's first reading,
    since the counter cannot tell a re-measure's STX from the next part's. `every_stx` (with
    `on_request`) is a real counter: every STX is answered with the part on display (the first
    STX after a new part with its first reading, later ones with `Part.again`), and a new part
    replaces it at most every `interval` seconds; an STX before the first part is ignored.

    `trigger_file`: touched whenever a new part is ready (on request), as a machine does to
    tell a listener with `trigger = "file"` to ask for it.

    `faults` maps the number of a value (1 for the first) to one fault or a list of them; in
    request mode a garbled, fault or lost answer leaves the part in the gauge, so the listener's
    retry reads it, while free-running the part's line is simply spoiled (a re-measure's answer
    is never spoiled: faults belong to values of the source). `link` is a symlink that
    always points at the current pty, as /dev/serial/by-id does for a USB adapter.
    """

    def __init__(self, source: Source, port: str | None = None, *,
                 profile: Profile | None = None, on_request: bool = False,
                 interval: float = 1.0, link: Path | None = None,
                 faults: Mapping[int, Fault | Sequence[Fault]] | None = None,
                 outage: float = 1.0, decimals: int = 4, log: LogFn | None = None,
                 every_stx: bool = False, trigger_file: Path | None = None) -> None:
        if interval < 0:
            raise ValueError("interval must be >= 0")
        if every_stx and not on_request:
            raise ValueError("every_stx answers STX: it needs on_request")
        profile = profile or Profile()
        self._gauge = profile.gauge
        self._protocol = find_protocol(self._gauge.protocol)
        self._unit = profile.process.unit
        desired, tolerance = dec(profile.process.desired), dec(profile.process.tolerance)
        self._limits = (desired - tolerance, desired + tolerance)
        self._source = _as_callable(source)
        self._port = port
        self._link_path = Path(link) if link is not None else None
        self.on_request = on_request
        self.every_stx = every_stx
        self.trigger_file = None if trigger_file is None else Path(trigger_file)
        self._fresh = False  # every_stx: the part on display has not been answered yet
        self.interval = interval
        self.outage = outage
        self.decimals = decimals
        self._log = log
        self._lock = threading.Lock()
        self._faults: dict[int, deque[Fault]] = {}
        for number, wanted in (faults or {}).items():
            if number < 1:
                raise ValueError(f"fault for value {number}: values count from 1")
            self._faults[number] = deque([wanted] if isinstance(wanted, Fault) else wanted)
        self._injected: deque[Fault] = deque()
        self._link: _Pty | _Port | None = None
        self._out = bytearray()
        self._paused = False
        self._held = False  # a line waits in the output because a pause held it
        self._item: Part | None = None  # taken from the source, not yet sent right
        self._number = 0  # how many values were taken from the source
        self._shown: Decimal | None = None  # free-running: what the part last sent reads again
        self._done = False
        self._asked = False  # an STX came while no part was ready
        self.sent: list[bytes] = []  # every line put on the wire, in order, bad ones included
        self._stop: threading.Event | None = None
        self._idle = threading.Event()  # clear while run() works on the descriptors
        self._idle.set()

    def __enter__(self) -> Emulator:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> str:
        """Create the pty (or open `port`); the path a reader connects to."""
        if self._link is None:
            self._link = (_Port(self._port, self._gauge) if self._port is not None
                          else _Pty(self._gauge, self._link_path))
        return self._link.path

    @property
    def path(self) -> str:
        return self.open()

    @property
    def device(self) -> str:
        """The pty slave itself (behind `link`), or the port."""
        link = self._link
        return link.device if isinstance(link, _Pty) else self.path

    def close(self) -> None:
        """Stop a run() still going (it must not touch a closed descriptor), then close."""
        if not self._idle.is_set() and self._stop is not None:
            self._stop.set()
            self._idle.wait(5)
        if self._link is not None:
            self._link.close()
            self._link = None

    def inject(self, fault: Fault) -> None:
        """Spoil the next value's line (after any fault already planned for it)."""
        with self._lock:
            self._injected.append(fault)

    def _emit(self, event: str, **fields: Any) -> None:
        if self._log is not None:
            self._log({"event": f"gauge_emulator.{event}", **fields})

    def run(self, stop: threading.Event | None = None) -> None:
        """Serve until the source has no more values and the reader has taken them, or stop."""
        self._stop = stop = stop or threading.Event()
        self._idle.clear()
        try:
            self._serve(stop)
        finally:
            self._idle.set()

    def _serve(self, stop: threading.Event) -> None:
        self.open()
        link = self._link
        assert link is not None
        if not link.wait_reader(stop):
            return
        self._emit("reader", path=link.path)
        due = time.monotonic()
        while not stop.is_set() and not self._finished():
            try:
                self._flush(link)
                if self.every_stx:
                    if not self._done and time.monotonic() >= due and self._take():
                        self._show_next()
                        due = time.monotonic() + self.interval
                elif self.on_request and self.trigger_file is not None and self._item is None:
                    self._take()  # a part ready is announced before it is asked for
                if self.on_request:
                    wait = 0.005 if self._asked else QUANTUM
                else:
                    free = not self._paused and not self._out
                    wait = max(0.0, min(QUANTUM, due - time.monotonic())) if free else QUANTUM
                for byte in link.read(wait):
                    self._on_byte(byte, link, stop)
                if self.every_stx:
                    pass
                elif self.on_request:
                    if self._asked and not self._done and self._next_value(link, stop):
                        self._asked = False
                elif (not self._paused and not self._out and not self._done
                      and time.monotonic() >= due):
                    sent = self._next_value(link, stop)
                    due = time.monotonic() + (self.interval if sent else 0.005)
            except ReaderGone:
                self._emit("reader_gone", path=link.path)
                if self._finished():
                    return  # it took everything there was
                if not link.wait_reader(stop):
                    return
                self._emit("reader", path=link.path)
        if not stop.is_set():
            link.drain(stop)

    def _finished(self) -> bool:
        """The source is done and its last part has gone out (every_stx: was read once)."""
        return self._done and not self._out and not (self.every_stx and self._fresh)

    def _announce(self) -> None:
        if self.trigger_file is not None and self.on_request:
            self.trigger_file.touch()
            self._emit("triggered", number=self._number, path=str(self.trigger_file))

    def _show_next(self) -> None:
        """every_stx: the part just taken is now on display."""
        assert self._item is not None
        self._shown, self._fresh = self._item.first, True
        self._emit("ready", number=self._number, value=str(self._item.first))
        self._announce()

    def _answer_display(self, link: _Pty | _Port, stop: threading.Event) -> None:
        """every_stx: what the display shows, as a real counter answers any STX."""
        if self._item is None or self._held:
            return  # nothing measured yet, or a line held by a pause (a DC1 + STX retry)
        if not self._fresh:
            line = self._display(self._item.again)
            self._queue(self._protocol.fault() if line is None else line)
            self._emit("sent", number=self._number, value=str(self._item.again), fault=None,
                       again=True)
            return
        fault = self._pop_fault()
        if fault is Fault.DISCONNECT:
            self._disconnect(link, stop)
            return  # the STX went down with the line; the retry will get it
        if fault is Fault.XOFF:
            self._paused, fault = True, None
        if self._send(self._item.first, fault) is None:
            self._fresh = False

    def _send(self, value: Decimal, fault: Fault | None) -> Fault | None:
        """Queue `value`'s line as `fault` spoils it (LOST: nothing); the fault that stood (a
        value the display cannot show is a fault record, whatever was planned)."""
        line = self._display(value)
        if line is None:
            line, fault = self._protocol.fault(), None
        if fault is None:
            self._queue(line)
        elif fault is Fault.GARBLED:
            self._queue(_garble(line))
        elif fault is Fault.FAULT:
            self._queue(self._protocol.fault(value, decimals=self.decimals))
        self._emit("sent", number=self._number, value=str(value),
                   fault=None if fault is None else fault.value)
        return fault

    def _flush(self, link: _Pty | _Port) -> None:
        while self._out and not self._paused:
            written = link.write(bytes(self._out))
            if not written:
                return
            del self._out[:written]
        self._held = self._held and bool(self._out)

    def _queue(self, line: bytes) -> None:
        self._held = self._held or self._paused
        self._out += line
        self.sent.append(line)

    def _on_byte(self, byte: int, link: _Pty | _Port, stop: threading.Event) -> None:
        protocol = self._protocol
        if byte == protocol.request[0]:
            if self.every_stx:
                self._answer_display(link, stop)
            elif self.on_request and not self._held:
                # unanswered, it is answered as soon as a part is ready; answered, it also
                # answers any STX still waiting. While a line is held by a pause, that line is
                # the answer: a DC1 + STX retry gets one line, not two.
                self._asked = not self._next_value(link, stop)
            elif self._shown is not None and not self._out:
                line = self._display(self._shown)
                self._queue(protocol.fault() if line is None else line)
                self._emit("remeasured", value=str(self._shown))
        elif byte == protocol.pause[0]:
            self._paused = True
            self._held = bool(self._out)
        elif byte == protocol.resume[0]:
            self._paused = False

    def _line(self, value: Decimal) -> bytes:
        low, high = self._limits
        status = "<" if value < low else ">" if value > high else "="
        return self._protocol.frame(value, unit=self._unit, status=status,
                                    decimals=self.decimals)

    def _display(self, value: Decimal) -> bytes | None:
        """The line for `value`; None if the display cannot show it (the counter sends a fault)."""
        try:
            return self._line(value)
        except ValueError as exc:
            self._emit("overflow", number=self._number, error=str(exc))
            return None

    def _pop_fault(self) -> Fault | None:
        with self._lock:
            planned = self._faults.get(self._number)
            if planned:
                return planned.popleft()
            return self._injected.popleft() if self._injected else None

    def _next_value(self, link: _Pty | _Port, stop: threading.Event) -> bool:
        """Send the line of the next value; False if none was ready (or none is left)."""
        if self._item is None and not self._take():
            return False
        assert self._item is not None
        value = self._item.first
        fault = self._pop_fault()
        if fault is Fault.DISCONNECT:
            self._disconnect(link, stop)
            if self.on_request:  # the STX went down with the line; the retry will get it
                return True
            fault = None
        if fault is Fault.XOFF:
            self._paused = True  # the line waits in the output until a DC1
            fault = None
        self._shown = self._item.again  # on the gauge, whatever became of its line
        fault = self._send(value, fault)
        if fault is None or not self.on_request:
            self._item = None
            self._take()  # so the end of the source is known now, not at the next STX
        return True

    def _take(self) -> bool:
        """Take the next value from the source into `_item`; False if none is ready or left."""
        try:
            value = self._source()
        except StopIteration:
            self._done = True
            return False
        if value is None:
            return False
        self._item = value
        self._number += 1
        if not self.every_stx:
            self._announce()
        return True

    def _disconnect(self, link: _Pty | _Port, stop: threading.Event) -> None:
        self._flush(link)
        self._emit("disconnect", path=link.path, outage=self.outage)
        link.reconnect(stop, self.outage)
        self._emit("reconnect", path=link.path)
        if not link.wait_reader(stop):
            return
        self._emit("reader", path=link.path)


__all__ = ["Emulator", "Fault", "Part", "ReaderGone", "parse_fault", "series_readings"]

"""The gauge listener: counter lines from a serial port into inbox record files.

It runs for months beside a grinder, so whatever it meets (a garbled line, a fault record, an
unplugged USB adapter, a counter paused by a stray XOFF) is logged, counted and outlived. A reading
it received is written exactly once; a reading it rejects is kept aside and never reaches the law.

Part numbers count physical parts, because the service pairs each reading with the program the
part was ground with by its number (with parts queued between grinder and gauge, a number one
off pairs a part with another part's compensation). See `rejection_uses_part`.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sys
import termios
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path
from typing import Any

import serial

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_text
from ncpost.gauge.records import (
    DC1,
    RECORD_NAME,
    REJECTED_DIR,
    REJECTED_NAME,
    STX,
    TERMINATOR,
    LineBuffer,
    MeasurementRecord,
    RecordError,
    parse_line,
)
from ncpost.gauge.serialport import QUANTUM, open_serial
from ncpost.laws.base import dec
from ncpost.profile import Profile

LogFn = Callable[[dict[str, Any]], None]
# what a port that went away can raise (tcsetattr on a pty being torn down: termios.error)
PORT_ERRORS = (serial.SerialException, OSError, termios.error)
LINE_KEEP = 80  # bytes of a run without CR LF kept for the rejected record
STATE_FILE = "gauge-state.json"
SIGNS = (b"+", b"-")  # a whole line starts with its sign; the rest of a cut one cannot


def write_record(inbox: Path, record: MeasurementRecord, seq: int) -> Path:
    """Write one record atomically: into `inbox`, or `inbox/rejected/` if it is rejected."""
    folder = inbox / REJECTED_DIR if record.rejected is not None else inbox
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / record.file_name(seq)
    atomic_write_text(path, record.to_json())
    return path


def rejection_uses_part(mode: str, kind: str) -> bool:
    """Whether a rejected line of a new part (not a re-measure's answer) uses up its number.

    Free mode: always. The machine's contact sends one line per part, so a line, whatever became
    of it, is a part; had it no number, every later part would be numbered one too low. (Noise
    that is not a part, a burst while a cable is plugged in, say, then counts as one: the
    listener cannot tell it from a part's spoiled line.)

    Request mode: only an implausible value. A request is one part, retries included: a real
    ND 28x answers every STX with what it shows, and the emulator keeps a part whose answer it
    spoiled, so after a garbled line, a `?` fault record or no answer the retry reads the same
    part, and the number goes to the answer that is read. An implausible value is a well-formed
    line: the part as the counter measured it. Asked again, a real counter would send the same
    value and the emulator (`--on-request`) the next part, which would then get this part's
    number; so the implausible line ends the request and keeps its number.
    """
    return mode == "free" or kind == "implausible"


def state_path(inbox: Path, state_dir: Path | None = None) -> Path:
    """`state_dir/gauge-state.json`, or beside the inbox: `<parent>/<inbox>.gauge-state.json`."""
    if state_dir is not None:
        return Path(state_dir) / STATE_FILE
    return inbox.parent / f"{inbox.name}.{STATE_FILE}"


class PartCounter:
    """The next part and sequence numbers, persisted before each record is written.

    Reserving first means a crash between the two writes leaves a gap, never a number used twice
    (a part number used twice would be taken for a re-measure). A lock file keeps a second
    listener off the same count.
    """

    def __init__(self, inbox: Path, state_dir: Path | None = None, *,
                 mode: str = "request") -> None:
        self.inbox = Path(inbox)
        self.mode = mode  # which rejected records used up their part (rejection_uses_part)
        self.path = state_path(self.inbox, state_dir)
        self.next_part = 1
        self.next_seq = 1
        # numbers below this are taken (the service's store may know parts this file lost)
        self.floor = 1
        self._lock_fd: int | None = None

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        lock_path = self.path.with_suffix(".lock")
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise BadInput("in use by another gauge listener", source=lock_path) from None
        self._lock_fd = fd
        try:
            self._load()
            self._reconcile()
            self.next_part = max(self.next_part, self.floor)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def _load(self) -> None:
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return
        try:
            data = json.loads(text)
            part, seq = data["next_part"], data["next_seq"]
        except (json.JSONDecodeError, TypeError, KeyError):
            raise BadInput("not a gauge state file (want {\"next_part\": n, \"next_seq\": n})",
                           source=self.path) from None
        for key, value in (("next_part", part), ("next_seq", seq)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise BadInput(f"{value!r} is not a positive whole number", source=self.path,
                               key=key)
        self.next_part, self.next_seq = part, seq

    def _reconcile(self) -> None:
        """Records still in the inbox outrank an older state file (restored from a backup, say)."""
        for path in self.inbox.glob("*.json"):
            if match := RECORD_NAME.fullmatch(path.name):
                self.next_seq = max(self.next_seq, int(match["seq"]) + 1)
                self.next_part = max(self.next_part, int(match["part"]) + 1)
        for path in (self.inbox / REJECTED_DIR).glob("*.json"):
            if match := REJECTED_NAME.fullmatch(path.name):
                self.next_seq = max(self.next_seq, int(match["seq"]) + 1)
                if rejection_uses_part(self.mode, match["kind"]):
                    self.next_part = max(self.next_part, _record_part(path) + 1)

    def reserve(self, *, new_part: bool) -> tuple[int, int]:
        """(part, seq): a new part number if `new_part`, else the next one, left unused."""
        part, seq = self.next_part, self.next_seq
        after = {"next_part": part + new_part, "next_seq": seq + 1}
        atomic_write_text(self.path, json.dumps(after) + "\n")
        self.next_part, self.next_seq = after["next_part"], after["next_seq"]
        return part, seq


def _record_part(path: Path) -> int:
    """The part number in a record file (its name does not say it for a rejected one); 0 if
    the file cannot tell."""
    try:
        part = json.loads(path.read_text(encoding="utf-8")).get("part")
    except (OSError, ValueError, AttributeError):
        return 0
    return part if isinstance(part, int) and not isinstance(part, bool) else 0


@dataclass(frozen=True)
class _Answer:
    """What one request (an STX and its retries) got."""

    path: Path | None = None  # the accepted record
    settled: bool = False  # a line came that ends the request: accepted, or implausible
    answered: bool = False  # any line came
    yielded: bool = False  # it gave way to a re-measure


class _Remeasure:
    def __init__(self, part: int) -> None:
        self.part = part
        self.done = threading.Event()
        self.result: Path | None = None
        self.cancelled = False
        self.started = False  # the loop has sent its STX

    def finish(self, result: Path | None) -> None:
        self.result = result
        self.done.set()


class Listener:
    """Reads the counter on `port` into `inbox` until told to stop; the service runs it in a thread.

    Request mode sends STX and waits `timeout` for a line, `retries` more times (each retry sends
    DC1 first, which frees a counter a stray XOFF has paused). Free mode takes lines as they come,
    each a new part, bad ones too, except while a re-measure is out (see `request_remeasure`).
    """

    def __init__(self, profile: Profile, port: str, inbox: Path, *,
                 state_dir: Path | None = None, log: LogFn | None = None) -> None:
        self._gauge = profile.gauge
        self._unit = profile.process.unit
        self._desired = dec(profile.process.desired)
        self.port = str(port)
        self.inbox = Path(inbox)
        self._counter = PartCounter(self.inbox, state_dir, mode=self._gauge.mode)
        self._log = log
        self._lock = threading.Lock()
        self._requests: deque[_Remeasure] = deque()
        self._running = False
        self._stats: Counter[str] = Counter()
        self.connected = threading.Event()  # set while the port is open
        self._buffer = LineBuffer(LINE_KEEP)
        self._frames: deque[bytes] = deque()
        self._last_byte = 0.0
        self._delay = self._gauge.backoff_initial  # before reopening a lost port
        self._bad_delay = self._gauge.backoff_initial  # before asking a counter that sent junk
        self._answering = True
        self._stop = threading.Event()
        self._on_display: int | None = None  # free mode: the part the counter still shows
        self._cut: int | None = None  # the part whose line went stale unfinished just before

    @property
    def stats(self) -> dict[str, int]:
        """accepted, remeasured, rejected, rejected.<kind>, port_lost, no_reading, lost,
        remeasure_stale."""
        with self._lock:
            return dict(self._stats)

    @property
    def state_file(self) -> Path:
        return self._counter.path

    def _count(self, *keys: str) -> None:
        with self._lock:
            self._stats.update(keys)

    def _emit(self, event: str, **fields: Any) -> None:
        if self._log is None:
            return
        try:
            self._log({"event": event, **fields})
        except Exception as exc:  # a broken log must not cost a reading
            print(f"ncpost: gauge log failed: {exc}", file=sys.stderr)

    # --- the service's side ----------------------------------------------------------------

    def count_from(self, part: int) -> None:
        """Number new parts from `part` on at least, before `run`: the service passes the part
        after the last one its store holds, so a lost or older gauge-state.json cannot make the
        count go back (the service would refuse every such part as already seen)."""
        self._counter.floor = part

    def request_remeasure(self, part: int, timeout: float) -> Path | None:
        """Ask the counter for another reading of `part` now, by STX (retried as a reading is).

        Returns the new record (same part number) or None: not running, an implausible answer,
        no usable reading within `timeout`. If the STX is out when the time is up, it waits for
        the loop to let go of it (a read quantum, or the rest of a line that began), so a reading
        is never written for a re-measure after None was returned.

        Free mode works too, because the counter answers STX in any mode, but a line cannot say
        why it was sent: lines already read or on their way when the STX goes out are taken as
        new parts, and the first line after it as the re-measure, even if the machine's contact
        sent it for the next part at that very moment. The service asks right after the reading,
        long before the next part can be finished, so that race needs a part cycle shorter than
        the counter's answer (50 ms on an ND 28x). The counter shows the last part it read, so a
        re-measure of any other part (a later line came, good or bad, or none on this connection)
        is refused with None rather than filed with another part's value.
        """
        if part < 1:
            raise ValueError(f"part must be positive, not {part}")
        request = _Remeasure(part)
        with self._lock:
            if not self._running:
                return None
            self._requests.append(request)
        if request.done.wait(timeout):
            return request.result
        with self._lock:
            request.cancelled = True
            if not request.started:
                with contextlib.suppress(ValueError):
                    self._requests.remove(request)
                return None
        request.done.wait(2 * self._gauge.timeout + 1)
        return request.result

    def _next_request(self) -> _Remeasure | None:
        with self._lock:
            while self._requests:
                request = self._requests.popleft()
                if not request.cancelled:
                    request.started = True
                    return request
        return None

    def _has_request(self) -> bool:
        with self._lock:
            return any(not request.cancelled for request in self._requests)

    # --- the loop ----------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        """Blocking: read until `stop` is set; a lost port is retried with backoff, forever."""
        self._stop = stop
        self._counter.open()
        self.inbox.mkdir(parents=True, exist_ok=True)
        with self._lock:
            self._running = True
        try:
            while not stop.is_set():
                port = self._connect(stop)
                if port is None:
                    break
                try:
                    self._serve(port, stop)
                except PORT_ERRORS as exc:
                    self._count("port_lost")
                    self._emit("gauge.port_lost", port=self.port, error=str(exc),
                               retry_in=self._delay)
                finally:
                    self.connected.clear()
                    with contextlib.suppress(Exception):
                        port.close()
                    while self._frames:  # read before the port went: still readings
                        self._handle(self._frames.popleft(), None)
                    self._end_of_line(None)
                if not stop.is_set():
                    self._sleep(stop, self._delay)
                    self._backoff()
        finally:
            with self._lock:
                self._running = False
                pending = list(self._requests)
                self._requests.clear()
            for request in pending:
                request.finish(None)
            self._counter.close()
            self._emit("gauge.stopped", stats=self.stats)

    def _backoff(self) -> None:
        self._delay = min(self._delay * 2, self._gauge.backoff_max)

    def _sleep(self, stop: threading.Event, seconds: float, *, wake: bool = False) -> None:
        """Sleep, waking early on stop (and on a re-measure request if `wake`)."""
        end = time.monotonic() + seconds
        while not stop.is_set() and not (wake and self._has_request()):
            left = end - time.monotonic()
            if left <= 0:
                return
            stop.wait(min(left, 0.05))

    def _connect(self, stop: threading.Event) -> serial.Serial | None:
        told = False
        while not stop.is_set():
            try:
                port = open_serial(self.port, self._gauge)
            except PORT_ERRORS as exc:
                if not told:
                    self._emit("gauge.port_unavailable", port=self.port, error=str(exc),
                               retry_in=self._delay)
                    told = True
                self._sleep(stop, self._delay)
                self._backoff()
                continue
            self._buffer = LineBuffer(LINE_KEEP)
            self._frames.clear()
            self._last_byte = time.monotonic()
            self._on_display = None  # lines may have gone unread while the port was away
            self._cut = None
            self.connected.set()
            self._emit("gauge.connected", port=self.port, mode=self._gauge.mode)
            return port
        return None

    def _serve(self, port: serial.Serial, stop: threading.Event) -> None:
        if self._gauge.mode == "free":
            self._serve_free(port, stop)
        else:
            self._serve_request(port, stop)

    def _pump(self, port: serial.Serial) -> bool:
        """Read up to one CR LF (or QUANTUM); the terminator is checked by the LineBuffer."""
        chunk = port.read_until(TERMINATOR, LINE_KEEP)
        if not chunk:
            return False
        self._last_byte = time.monotonic()
        self._frames.extend(self._buffer.feed(chunk))
        return True

    def _stale(self) -> bool:
        return self._buffer.pending and time.monotonic() - self._last_byte >= self._gauge.timeout

    def _end_of_line(self, part: int | None) -> None:
        """An unfinished line that will not be finished is a rejected reading, not a lost one."""
        partial = self._buffer.take_partial()
        if partial is not None:
            self._handle(partial, part)

    def _serve_free(self, port: serial.Serial, stop: threading.Event) -> None:
        timeout = self._gauge.timeout
        last_xon = time.monotonic()
        stopping_at: float | None = None
        while True:
            got = self._pump(port)
            while self._frames:
                self._handle(self._frames.popleft(), None)
            if not stop.is_set() and not self._buffer.pending and not port.in_waiting:
                # what came before the STX is a new part; what comes after it is the re-measure
                request = self._next_request()
                if request is not None:
                    self._remeasure_shown(port, stop, request)
                    continue
            now = time.monotonic()
            if stop.is_set():
                # finish what is on the line, but not forever
                stopping_at = stopping_at or now
                if (not got and not self._buffer.pending) or now - stopping_at > timeout:
                    return
            if not got:
                if self._stale():
                    self._end_of_line(None)
                if now - self._last_byte >= timeout and now - last_xon >= timeout:
                    port.write(DC1)  # frees a counter paused by XOFF; harmless otherwise
                    last_xon = now

    def _serve_request(self, port: serial.Serial, stop: threading.Event) -> None:
        # the next part is asked for `request_interval` after the last one, re-measures or not
        next_poll = time.monotonic()
        while not stop.is_set():
            request = self._next_request()
            if request is not None:
                self._remeasure(port, stop, request)
                continue
            if time.monotonic() < next_poll:
                self._sleep(stop, next_poll - time.monotonic(), wake=True)
                continue
            answer = self._read_one(port, stop, None)
            if answer.settled:  # a part was read, usable or not
                next_poll = time.monotonic() + self._gauge.request_interval
            elif answer.answered and not answer.yielded:
                # the counter answers, but only with bad lines: do not flood rejected/ with them
                next_poll = time.monotonic() + self._bad_delay
                self._bad_delay = min(self._bad_delay * 2, self._gauge.backoff_max)

    def _remeasure_shown(self, port: serial.Serial, stop: threading.Event,
                         request: _Remeasure) -> None:
        """Free mode: the counter shows the last part it read, so only that part is read again."""
        if request.part == self._on_display:
            self._remeasure(port, stop, request)
            return
        self._count("remeasure_stale")
        self._emit("gauge.remeasure_stale", part=request.part, on_display=self._on_display)
        request.finish(None)

    def _remeasure(self, port: serial.Serial, stop: threading.Event, request: _Remeasure) -> None:
        try:
            answer = self._read_one(port, stop, request)
        except BaseException:  # try it again on the next connection
            with self._lock:
                request.started = False
                self._requests.appendleft(request)
            raise
        request.finish(answer.path)

    def _read_one(self, port: serial.Serial, stop: threading.Event,
                  request: _Remeasure | None) -> _Answer:
        """One reading by STX: of the next part, or of `request`'s part again.

        The retries ask for the same part (see `rejection_uses_part`); an implausible answer is
        not asked again: it is the part's reading, only not a usable one.
        """
        part = None if request is None else request.part
        answered = False
        for attempt in range(self._gauge.retries + 1):
            if stop.is_set():
                return _Answer(answered=answered)
            if request is None and self._has_request():
                return _Answer(answered=answered, yielded=True)
            if request is not None and request.cancelled:
                return _Answer(answered=answered)
            if not self._frames and not self._buffer.pending and not port.in_waiting:
                # a line already on its way (late, or from the PRINT key) is taken as the answer
                port.write(DC1 + STX if attempt else STX)
            frame = self._await_frame(port, time.monotonic() + self._gauge.timeout, request)
            if frame is None:
                continue
            answered = True
            path, settled = self._handle(frame, part)
            if settled:
                self._bad_delay = self._gauge.backoff_initial
                if not self._answering:
                    self._answering = True
                    self._emit("gauge.answering", port=self.port)
                return _Answer(path, settled=True, answered=True)
        self._count("no_reading")
        if self._answering:
            self._answering = False
            self._emit("gauge.no_reading", port=self.port, requests=self._gauge.retries + 1,
                       answered=answered)
        return _Answer(answered=answered)

    def _await_frame(self, port: serial.Serial, deadline: float,
                     request: _Remeasure | None = None) -> bytes | None:
        """The next frame; None if none began before `deadline` (or the re-measure was given
        up). A line that began is waited for until it goes stale (a timeout without a byte),
        then rejected as unterminated. A line that comes later is taken by the next request."""
        while not self._frames:
            if self._stale():
                return self._buffer.take_partial()
            if not self._buffer.pending and (
                    time.monotonic() >= deadline or (request is not None and request.cancelled)):
                return None
            self._pump(port)
        return self._frames.popleft()

    # --- readings into files -----------------------------------------------------------------

    def _handle(self, frame: bytes, part: int | None) -> tuple[Path | None, bool]:
        """Turn one frame into a record file of `part`, or of a new part if None.

        Returns the path if it was accepted (else None) and whether the line is the part's
        reading, usable or not (accepted or implausible), rather than one to ask again.
        """
        self._delay = self._gauge.backoff_initial  # the port works: back off from scratch
        if part is None:  # a new part's line, even a bad one, takes the display
            self._on_display = None
        when = datetime.now(UTC)
        cut, self._cut = self._cut, None
        try:
            reading = parse_line(frame)
        except RecordError as exc:
            if part is None and cut is not None and not frame.startswith(SIGNS):
                # the rest of the line cut off just before (a counter paused mid-line by a stray
                # XOFF goes on after our DC1): that line's part, not a new one
                part = cut
            numbered = self._reject(part, None, exc.raw, str(exc), when)
            if exc.kind == "unterminated":
                self._cut = numbered
            return None, False
        if reading.fault:
            self._reject(part, None, reading.raw, "fault: the counter sent a '?' fault record",
                         when)
            return None, False
        value = reading.value_in(self._unit)
        problem = self._implausible(value)
        if problem:
            self._reject(part, value, reading.raw, f"implausible: {problem}", when)
            return None, True
        kept = self._keep(lambda number: MeasurementRecord(
            number if part is None else part, value, self._unit, self._gauge.name, when,
            reading.raw), new_part=part is None)
        if kept is None:
            return None, True
        record, seq, path = kept
        if part is None:
            self._on_display = record.part
        self._bad_delay = self._gauge.backoff_initial
        self._count("accepted", *(["remeasured"] if part is not None else []))
        self._emit("gauge.reading", part=record.part, seq=seq, dimension=str(value),
                   raw=reading.raw, remeasure=part is not None, path=str(path))
        return path, True

    def _reject(self, part: int | None, value: Decimal | None, raw: str, why: str,
                when: datetime) -> int | None:
        """Keep a rejected line aside, numbered as `rejection_uses_part` says: a re-measure's
        answer has its part's number, a new part's line its own or the one the retry will use.
        Returns that number (None if the record could not be written before a stop)."""
        kind = why.split(":", 1)[0]
        uses_part = part is None and rejection_uses_part(self._gauge.mode, kind)
        kept = self._keep(lambda candidate: MeasurementRecord(
            candidate if part is None else part, value, self._unit, self._gauge.name, when, raw,
            rejected=why), new_part=uses_part)
        if kept is None:
            return None
        record, seq, path = kept
        self._count("rejected", f"rejected.{kind}")
        self._emit("gauge.rejected", part=record.part, seq=seq, reason=kind, why=why, raw=raw,
                   part_used=uses_part or part is not None, path=str(path))
        return record.part

    def _keep(self, build: Callable[[int], MeasurementRecord], *,
              new_part: bool) -> tuple[MeasurementRecord, int, Path] | None:
        """Number and write a record. A full or read-only disk is waited out with backoff, so
        the reading is not lost; only a stop request while the disk still fails gives it up."""
        delay = self._gauge.backoff_initial
        reserved: tuple[int, int] | None = None
        while True:
            try:
                if reserved is None:
                    reserved = self._counter.reserve(new_part=new_part)
                record = build(reserved[0])
                return record, reserved[1], write_record(self.inbox, record, reserved[1])
            except OSError as exc:
                self._emit("gauge.write_failed", error=str(exc), retry_in=delay)
                if self._stop.is_set():
                    self._count("lost")
                    self._emit("gauge.lost", error=str(exc))
                    return None
                self._stop.wait(delay)
                delay = min(delay * 2, self._gauge.backoff_max)

    def _implausible(self, value: Decimal) -> str | None:
        gauge, unit = self._gauge, self._unit
        if not dec(gauge.range_min) <= value <= dec(gauge.range_max):
            return (f"{value} {unit} is outside the gauge range "
                    f"{gauge.range_min}..{gauge.range_max} {unit}")
        if abs(value - self._desired) > dec(gauge.plausible_band):
            return (f"{value} {unit} is more than {gauge.plausible_band} {unit} from the "
                    f"desired {self._desired} {unit}")
        return None


__all__ = ["Listener", "PartCounter", "QUANTUM", "STX", "rejection_uses_part", "state_path",
           "write_record"]

"""The gauge listener: counter lines from a serial port into inbox record files.

It runs for months beside a grinder, so whatever it meets (a garbled line, a fault record, an
unplugged USB adapter, a counter paused by a stray XOFF) is logged, counted and outlived. A reading
it received is written exactly once; a reading it rejects is kept aside and never reaches the law.

The counter's framing is its protocol object (`ncpost.gauge.protocols`), the port any pyserial
URL (`serialport`), the numbering `counter`, and in request mode a `trigger` says when a part is
ready to be asked for.
"""

from __future__ import annotations

import contextlib
import sys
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

from ncpost.gauge.counter import PartCounter, rejection_uses_part, state_path, write_record
from ncpost.gauge.protocols import find_protocol
from ncpost.gauge.records import STX, MeasurementRecord, raw_text
from ncpost.gauge.serialport import PORT_ERRORS, QUANTUM, check_port, open_serial
from ncpost.gauge.trigger import POLL, Trigger, make_trigger
from ncpost.gauge.verdict import Verdict, judge
from ncpost.profile import Profile, profile_relative

LogFn = Callable[[dict[str, Any]], None]
Opener = Callable[[], serial.SerialBase]
TRIGGER_FILE = "part-ready"


def trigger_path(profile: Profile, inbox: Path, state_dir: Path | None = None) -> Path:
    """Where a file trigger looks: the profile's `trigger_file`, else beside the part count
    (`state_dir/part-ready`, or `<parent>/<inbox>.part-ready`)."""
    configured = profile_relative(profile, profile.gauge.trigger_file)
    if configured is not None:
        return configured
    return state_path(inbox, state_dir).with_name(
        TRIGGER_FILE if state_dir is not None else f"{Path(inbox).name}.{TRIGGER_FILE}")


@dataclass(frozen=True)
class _Answer:
    """What one request (an STX and its retries) got."""

    path: Path | None = None  # the accepted record
    settled: bool = False  # a line came that ends the request: accepted, or implausible
    answered: bool = False  # any line came
    yielded: bool = False  # it gave way to a re-measure


class _Remeasure:
    def __init__(self, part: int, feature: str | None = None) -> None:
        self.part = part
        self.feature = feature
        self.done = threading.Event()
        self.result: Path | None = None
        self.cancelled = False
        self.started = False  # the loop has sent its STX

    def finish(self, result: Path | None) -> None:
        self.result = result
        self.done.set()


class Listener:
    """Reads the counter on `port` into `inbox` until told to stop; the service runs it in a thread.

    Request mode waits for the profile's trigger (a part is ready), then sends STX and waits
    `timeout` for a line, `retries` more times (each retry sends DC1 first, which frees a
    counter a stray XOFF has paused). Free mode takes lines as they come, each a new part, bad
    ones too, except while a re-measure is out (see `request_remeasure`).

    `port` is a device path or a pyserial URL; `open_port`, if given, opens it instead (a test's
    own `loop://` instance, whose modem lines it drives).
    """

    def __init__(self, profile: Profile, port: str, inbox: Path, *,
                 state_dir: Path | None = None, log: LogFn | None = None,
                 open_port: Opener | None = None) -> None:
        self._profile = profile
        self._gauge = profile.gauge
        self._unit = profile.process.unit
        self._protocol = find_protocol(self._gauge.protocol)
        self.port = str(port)
        if open_port is None:
            check_port(self.port)
        self._open_port = open_port or (lambda: open_serial(self.port, self._gauge))
        self.inbox = Path(inbox)
        self.trigger_file = trigger_path(profile, self.inbox, state_dir)
        self._trigger: Trigger | None = (
            None if self._gauge.mode == "free"
            else make_trigger(self._gauge, self.trigger_file, self._emit))
        self._pending = False  # request mode: a triggered part not read yet
        # Several features: the feature of each line of a part, and how many lines one trigger
        # (an STX) brings; without features one line, no feature named in the records.
        self._order: tuple[str, ...] | None = profile.gauge_order if profile.has_features \
            else None
        self._answer_lines = len(self._order) if self._order is not None \
            and self._gauge.per_trigger == "every-feature" else 1
        self._views = {name: profile.for_feature(name) for name in self._order or ()}
        self._counter = PartCounter(self.inbox, state_dir, mode=self._gauge.mode,
                                    lines=len(self._order or ((),)))
        self._log = log
        self._lock = threading.Lock()
        self._requests: deque[_Remeasure] = deque()
        self._running = False
        self._stats: Counter[str] = Counter()
        self.connected = threading.Event()  # set while the port is open
        self._trouble: str | None = None  # why the port is away now (None: open, or not tried)
        self._buffer = self._protocol.splitter()
        self._frames: deque[bytes] = deque()
        self._last_byte = 0.0
        self._delay = self._gauge.backoff_initial  # before reopening a lost port
        self._bad_delay = self._gauge.backoff_initial  # before asking a counter that sent junk
        self._answering = True
        self._stop = threading.Event()
        self._on_display: int | None = None  # free mode: the part the counter still shows
        self._shown_feature: str | None = None  # one line per trigger: that line's feature
        self._cut: int | None = None  # the part whose line went stale unfinished just before

    @property
    def stats(self) -> dict[str, int]:
        """accepted, remeasured, rejected, rejected.<kind>, port_lost, no_reading, lost,
        remeasure_stale, unasked."""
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

    def link_trouble(self) -> str | None:
        """Why the port is away now (cannot be opened, or lost), None while it is open: for
        the service's `gauge_link` alarm. Read from another thread: one attribute, swapped
        whole."""
        return self._trouble

    def request_remeasure(self, part: int, timeout: float,
                          feature: str | None = None) -> Path | None:
        """Ask the counter for another reading of `part` now, by STX (retried as a reading is).

        With features, `feature` is the one to read again (default: the first of
        `gauge_order`): a multi-channel counter answers the STX with every channel, and only
        that feature's line is filed; with one feature per trigger the counter shows the last
        line only, so only that line's feature can be read again.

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
        if self._order is not None:
            feature = feature or self._order[0]
            if feature not in self._order:
                raise ValueError(f"feature {feature!r} is not gauged here ({self._order})")
        else:
            feature = None
        request = _Remeasure(part, feature)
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
                    self._trouble = f"{self.port} was lost: {exc}"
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

    def _connect(self, stop: threading.Event) -> serial.SerialBase | None:
        told = False
        while not stop.is_set():
            try:
                port = self._open_port()
            except PORT_ERRORS as exc:
                self._trouble = f"{self.port} cannot be opened: {exc}"
                if not told:
                    self._emit("gauge.port_unavailable", port=self.port, error=str(exc),
                               retry_in=self._delay)
                    told = True
                self._sleep(stop, self._delay)
                self._backoff()
                continue
            self._buffer = self._protocol.splitter()
            self._frames.clear()
            self._last_byte = time.monotonic()
            self._on_display = None  # lines may have gone unread while the port was away
            self._cut = None
            if self._trigger is not None:
                self._trigger.connected()
            self.connected.set()
            self._trouble = None
            self._emit("gauge.connected", port=self.port, mode=self._gauge.mode,
                       **({} if self._trigger is None else {"trigger": self._gauge.trigger}))
            return port
        return None

    def _serve(self, port: serial.SerialBase, stop: threading.Event) -> None:
        if self._gauge.mode == "free":
            self._serve_free(port, stop)
        else:
            self._serve_request(port, stop)

    def _pump(self, port: serial.SerialBase) -> bool:
        """Read up to one CR LF (or QUANTUM); the terminator is checked by the LineBuffer."""
        chunk = port.read_until(self._protocol.terminator, self._protocol.keep)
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

    def _serve_free(self, port: serial.SerialBase, stop: threading.Event) -> None:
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
                    port.write(self._protocol.resume)  # frees a paused counter; else harmless
                    last_xon = now

    def _serve_request(self, port: serial.SerialBase, stop: threading.Event) -> None:
        """A part is asked for when its trigger fires, and asked again (after the re-measures
        that came between, or a backoff if the counter sent junk) until it has its reading."""
        trigger = self._trigger
        assert trigger is not None
        retry_at = 0.0
        while not stop.is_set():
            request = self._next_request()
            if request is not None:
                if self._answer_lines == 1 and self._order is not None:
                    self._remeasure_shown(port, stop, request)  # one feature on display
                else:
                    self._remeasure(port, stop, request)
                continue
            now = time.monotonic()
            if not self._pending:
                self._pending = trigger.ready(port, now)
                if self._pending:
                    self._emit("gauge.triggered", trigger=self._gauge.trigger)
                    self._drop_unasked(port)
            if not self._pending or now < retry_at:
                self._sleep(stop, POLL if not self._pending else min(POLL, retry_at - now),
                            wake=True)
                continue
            answer = self._read_one(port, stop, None)
            if answer.settled:  # a part was read, usable or not
                self._pending = False
                trigger.read(time.monotonic())
            elif answer.answered and not answer.yielded:
                # the counter answers, but only with bad lines: do not flood rejected/ with them
                retry_at = time.monotonic() + self._bad_delay
                self._bad_delay = min(self._bad_delay * 2, self._gauge.backoff_max)

    def _drop_unasked(self, port: serial.SerialBase) -> None:
        """Request mode, a new part: lines that came unasked since the last reading (a PRINT
        key, a second answer to a retry) show the counter before this part was measured, so
        they are not its reading. Logged and counted, never filed as a part."""
        while port.in_waiting:
            self._pump(port)
        if self._buffer.pending:  # the rest of a line may still be on its way
            self._pump(port)
        frames = [*self._frames, *filter(None, [self._buffer.take_partial()])]
        self._frames.clear()
        for frame in frames:
            self._count("unasked")
            self._emit("gauge.unasked", raw=raw_text(frame))

    def _remeasure_shown(self, port: serial.SerialBase, stop: threading.Event,
                         request: _Remeasure) -> None:
        """Free mode: the counter shows the last part it read, so only that part is read again
        (with one feature per trigger, only the feature of its last line)."""
        if request.part == self._on_display and (
                self._answer_lines > 1 or request.feature == self._shown_feature):
            self._remeasure(port, stop, request)
            return
        self._count("remeasure_stale")
        self._emit("gauge.remeasure_stale", part=request.part, on_display=self._on_display)
        request.finish(None)

    def _remeasure(self, port: serial.SerialBase, stop: threading.Event,
                   request: _Remeasure) -> None:
        try:
            answer = self._read_one(port, stop, request)
        except BaseException:  # try it again on the next connection
            with self._lock:
                request.started = False
                self._requests.appendleft(request)
            raise
        request.finish(answer.path)

    def _read_one(self, port: serial.SerialBase, stop: threading.Event,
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
                ask = self._protocol.request
                port.write(self._protocol.resume + ask if attempt else ask)
            frame = self._await_frame(port, time.monotonic() + self._gauge.timeout, request)
            if frame is None:
                continue
            answered = True
            if self._answer_lines > 1:
                path, settled = self._handle_answer(port, frame, request)
            else:
                path, settled = self._handle(frame, part,
                                             None if request is None else request.feature)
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

    def _await_frame(self, port: serial.SerialBase, deadline: float,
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

    def _handle_answer(self, port: serial.SerialBase, first: bytes,
                       request: _Remeasure | None) -> tuple[Path | None, bool]:
        """A multi-channel counter's answer to one STX: one line per feature, in
        `gauge_order`. A new part's lines are filed as its features, each settled, or all
        rejected for the retry if one is spoiled (the retry brings every channel again); a
        re-measure files its feature's line only."""
        frames = [first]
        while len(frames) < self._answer_lines:
            frame = self._await_frame(port, time.monotonic() + self._gauge.timeout)
            if frame is None:
                break
            frames.append(frame)
        assert self._order is not None
        if request is not None:
            wanted = self._order.index(request.feature)
            for index, frame in enumerate(frames):
                if index != wanted:
                    self._count("unasked")
                    self._emit("gauge.unasked", raw=raw_text(frame), part=request.part,
                               feature=self._order[index])
            if wanted >= len(frames):
                return None, False
            return self._handle(frames[wanted], request.part, request.feature)
        verdicts = [judge(frame, self._protocol, self._views[self._order[index]])
                    for index, frame in enumerate(frames)]
        if len(frames) < self._answer_lines or not all(v.final for v in verdicts):
            for index, frame in enumerate(frames):  # kept aside; asked again, every channel
                self._handle(frame, None, self._order[index], spoiled=True)
            return None, False
        if self._counter.line:  # an answer is a whole part
            self._counter.end_part()
        paths = [self._handle(frame, None)[0] for frame in frames]
        return next((path for path in paths if path is not None), None), True

    def _handle(self, frame: bytes, part: int | None, feature: str | None = None, *,
                spoiled: bool = False) -> tuple[Path | None, bool]:
        """Turn one frame into a record file of `part` (and `feature`), or of a new part's next
        line if None (its feature the one `gauge_order` says is next).

        Returns the path if it was accepted (else None) and whether the line is the part's
        reading, usable or not (accepted or implausible), rather than one to ask again.
        `spoiled`: a line of a multi-channel answer that has a spoiled line, rejected.
        """
        self._delay = self._gauge.backoff_initial  # the port works: back off from scratch
        if part is None:  # a new part's line, even a bad one, takes the display
            self._on_display = None
            if self._order is not None and feature is None:
                feature = self._order[self._counter.line]
        when = datetime.now(UTC)
        cut, self._cut = self._cut, None
        profile = self._profile if feature is None else self._views[feature]
        verdict = judge(frame, self._protocol, profile)
        if spoiled and verdict.why is None:
            verdict = Verdict(verdict.raw, verdict.value, "spoiled: another channel of the "
                              "same answer was spoiled; asked again", final=False)
        if verdict.why is not None:
            if part is None and cut is not None and verdict.cut_rest:
                # the rest of the line cut off just before (a counter paused mid-line by a stray
                # XOFF goes on after our DC1): that line's part, not a new one
                part = cut
            numbered = self._reject(part, verdict.value, verdict.raw, verdict.why, when,
                                    feature, use=not spoiled)
            if verdict.kind == "unterminated":
                self._cut = numbered
            return None, verdict.final
        value, raw = verdict.value, verdict.raw
        assert value is not None
        kept = self._keep(lambda number: MeasurementRecord(
            number if part is None else part, value, self._unit, self._gauge.name, when, raw,
            feature=feature), new_part=part is None)
        if kept is None:
            return None, True
        record, seq, path = kept
        if part is None:
            self._on_display, self._shown_feature = record.part, feature
        self._bad_delay = self._gauge.backoff_initial
        self._count("accepted", *(["remeasured"] if part is not None else []))
        self._emit("gauge.reading", part=record.part, seq=seq, dimension=str(value),
                   raw=raw, remeasure=part is not None, path=str(path),
                   **({} if feature is None else {"feature": feature}))
        return path, True

    def _reject(self, part: int | None, value: Decimal | None, raw: str, why: str,
                when: datetime, feature: str | None = None, *, use: bool = True) -> int | None:
        """Keep a rejected line aside, numbered as `rejection_uses_part` says: a re-measure's
        answer has its part's number, a new part's line its own or the one the retry will use.
        Returns that number (None if the record could not be written before a stop).
        `use`: False for a line that must not use up its part's slot whatever its kind."""
        kind = why.split(":", 1)[0]
        uses_part = use and part is None and rejection_uses_part(self._gauge.mode, kind)
        kept = self._keep(lambda candidate: MeasurementRecord(
            candidate if part is None else part, value, self._unit, self._gauge.name, when, raw,
            rejected=why, feature=feature), new_part=uses_part)
        if kept is None:
            return None
        record, seq, path = kept
        self._count("rejected", f"rejected.{kind}")
        self._emit("gauge.rejected", part=record.part, seq=seq, reason=kind, why=why, raw=raw,
                   part_used=uses_part or part is not None, path=str(path),
                   **({} if feature is None else {"feature": feature}))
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


__all__ = ["Listener", "PartCounter", "QUANTUM", "STX", "rejection_uses_part", "state_path",
           "trigger_path", "write_record"]

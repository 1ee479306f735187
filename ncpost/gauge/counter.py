"""The listener's part count and its record files: numbered once, written atomically.

Part numbers count physical parts, because the service pairs each reading with the program the
part was ground with by its number (with parts queued between grinder and gauge, a number one
off pairs a part with another part's compensation). See `rejection_uses_part`.
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path
from typing import NamedTuple

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_text
from ncpost.gauge.records import RECORD_NAME, REJECTED_DIR, REJECTED_NAME, MeasurementRecord

STATE_FILE = "gauge-state.json"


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


class Slot(NamedTuple):
    """Where a record goes: its part, its sequence number and its line of the part (the index
    of its feature in `gauge.feature_order`; 0 without features)."""

    part: int
    seq: int
    line: int = 0


class PartCounter:
    """The next part and sequence numbers, persisted before each record is written.

    Reserving first means a crash between the two writes leaves a gap, never a number used twice
    (a part number used twice would be taken for a re-measure). A lock file keeps a second
    listener off the same count.

    With `lines` > 1 (a part has that many features, gauged one line each in a fixed order) the
    count also keeps which line of the part comes next, so after a restart the next line is
    still the right feature's.
    """

    def __init__(self, inbox: Path, state_dir: Path | None = None, *,
                 mode: str = "request", lines: int = 1) -> None:
        if lines < 1:
            raise ValueError("a part has at least one line")
        self.inbox = Path(inbox)
        self.mode = mode  # which rejected records used up their part (rejection_uses_part)
        self.path = state_path(self.inbox, state_dir)
        self.lines = lines
        self.next_part = 1
        self.next_seq = 1
        self.line = 0  # the next slot's line; > 0: it belongs to part next_part - 1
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
            loaded = self.next_part
            self._reconcile()
            # records or the store know later parts than the state file: start a new part
            if self.floor > self.next_part or self.next_part > loaded:
                self.line = 0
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
        line = data.get("line", 0) if self.lines > 1 else 0
        if not isinstance(line, int) or isinstance(line, bool) or not 0 <= line < self.lines \
                or (line and part < 2):
            raise BadInput(f"{line!r} is not a line of a part of {self.lines} features",
                           source=self.path, key="line")
        self.line = line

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

    def reserve(self, *, new_part: bool) -> Slot:
        """The next slot: used up if `new_part` (the line stood for its part's feature), else
        left for the retry (a sequence number only)."""
        line = self.line
        part = self.next_part if line == 0 else self.next_part - 1
        seq = self.next_seq
        next_line = (line + 1) % self.lines if new_part else line
        after = {"next_part": self.next_part + (new_part and line == 0), "next_seq": seq + 1}
        if self.lines > 1:
            after["line"] = next_line
        atomic_write_text(self.path, json.dumps(after) + "\n")
        self.next_part, self.next_seq, self.line = after["next_part"], after["next_seq"], next_line
        return Slot(part, seq, line)

    def end_part(self) -> None:
        """The part's remaining lines will not come (a multi-channel answer cut short): the
        next line starts a new part. Persisted with the next reservation."""
        self.line = 0


def _record_part(path: Path) -> int:
    """The part number in a record file (its name does not say it for a rejected one); 0 if
    the file cannot tell."""
    try:
        part = json.loads(path.read_text(encoding="utf-8")).get("part")
    except (OSError, ValueError, AttributeError):
        return 0
    return part if isinstance(part, int) and not isinstance(part, bool) else 0


__all__ = ["PartCounter", "Slot", "rejection_uses_part", "state_path", "write_record"]

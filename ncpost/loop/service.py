"""`ncpost serve`: inbox record -> law -> program from the master -> job folder, exactly once.

Exactly once, whatever crashes, because of three rules:
1. a reading, the decision(s) it caused, the law's state after them and any alarm are committed
   in one SQLite transaction, and a reading is known by the sha256 of its record file;
2. the program is a pure function of the committed decision and the master, so dropping it
   again after a crash writes the same bytes (temp file in the job folder, fsync, os.replace);
3. a record leaves the inbox (into `<state>/archive/`) only after its decision is committed, so
   a record still in the inbox at start is either unknown (and simply applied) or known (and
   only archived).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import itertools
import json
import math
import os
import signal
import sqlite3
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from decimal import Decimal
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_writer, fsync_dir
from ncpost.laws import Decision, Law, dec, law_from_state, make_law
from ncpost.loop.alarms import AlarmKind, sync_alarm_files
from ncpost.loop.event_intake import EventFile, apply_event, load_event
from ncpost.loop.inbox import (
    RefusedEntry,
    archive_name,
    read_record_file,
    refused,
    same_bytes,
    shown,
    state_trouble,
)
from ncpost.loop.master import (
    MasterCopy,
    MasterRefused,
    MasterUnsettled,
    MasterWatch,
    complete_copy,
    read_master,
    refusal,
)
from ncpost.loop.statecheck import (
    baseline,
    disagreement,
    fresh_state,
    job_program,
    record_mismatch,
    set_reset_program,
)
from ncpost.loop.store import (
    Alarm,
    DecisionRow,
    DropStatus,
    NewAlarm,
    NewDecision,
    Reading,
    ReadingStatus,
    Store,
    now,
)
from ncpost.loop.watcher import InboxWatcher
from ncpost.process_events import is_event_record
from ncpost.profile import Profile, profile_relative

if TYPE_CHECKING:
    from ncpost.gcode.plan import Plan, PlanCache

ARCHIVE = "archive"
QUARANTINE = ".bad"  # in the inbox: entries moved aside where archive/bad/ is another disk
REJECTED_DIR = "rejected"
UNCONFIRMED_DIR = "unconfirmed"  # in the archive: readings held back as part number jumps
CONFIRMED_PART = "confirmed_part"  # meta key set by `ncpost state confirm-part`
LOCK_NAME = "serve.lock"


# --- configuration and log ----------------------------------------------------------------------
@dataclass(frozen=True)
class ServiceConfig:
    """Where everything is; command-line flags override the profile's paths."""

    profile: Profile
    inbox: Path
    jobs: Path
    state: Path
    master: Path
    port: str | None = None
    log_file: Path | None = None


def resolve_config(
    profile: Profile,
    *,
    port: str | None = None,
    inbox: Path | None = None,
    jobs: Path | None = None,
    state: Path | None = None,
    master: Path | None = None,
    log_file: Path | None = None,
) -> ServiceConfig:
    """Flags first, then the profile (paths relative to the profile file); all four required."""
    svc = profile.service
    chosen = {
        "inbox": inbox or profile_relative(profile, svc.inbox),
        "jobs": jobs or profile_relative(profile, svc.jobs),
        "state": state or profile_relative(profile, svc.state),
        "master": master or profile_relative(profile, profile.nc.master),
    }
    for name, value in chosen.items():
        if value is None:
            key = "nc.master" if name == "master" else f"service.{name}"
            raise BadInput(f"no {name} given: pass --{name} or set it in the profile",
                           source=profile.source or "<profile>", key=key)
    if not chosen["master"].is_file():
        raise BadInput("master program not found", source=chosen["master"])
    if not chosen["jobs"].is_dir():
        raise BadInput("job folder does not exist (is the machine's share mounted?)",
                       source=chosen["jobs"])
    log = log_file or profile_relative(profile, svc.log_file)
    absolute = {k: v.resolve() for k, v in chosen.items()}
    return ServiceConfig(profile, absolute["inbox"], absolute["jobs"], absolute["state"],
                         absolute["master"], port or profile.gauge.port, log)


class EventLog:
    """One JSON object per line and event, on stderr and in the log file.

    A log file that cannot be written (its disk full) never stops the service: the line still
    goes to stderr, and the file gets the lines again once it can take them.
    """

    def __init__(self, log_file: Path | None = None, stream: IO[str] | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        # Unbuffered: a line the disk refused is not kept back to come out half, later.
        self.file = open(log_file, "ab", buffering=0) if log_file else None  # noqa: SIM115
        self.log_file = log_file
        self._file_failed = False  # the last write to the file failed or came out short
        self._lock = threading.Lock()

    def __call__(self, event: str, **fields: Any) -> None:
        line = json.dumps({"ts": now(), "event": event, **fields}, default=str) + "\n"
        with self._lock:
            self.stream.write(line)
            self.stream.flush()
            if self.file is not None:
                self._to_file(line)

    def _to_file(self, line: str) -> None:
        assert self.file is not None
        data = ("\n" + line if self._file_failed else line).encode("utf-8")
        try:
            written = self.file.write(data)
        except OSError as exc:
            if not self._file_failed:
                self.stream.write(json.dumps({"ts": now(), "event": "log_file_unwritable",
                                              "path": str(self.log_file),
                                              "detail": exc.strerror or str(exc)}) + "\n")
                self.stream.flush()
            self._file_failed = True
            return
        self._file_failed = written != len(data)

    def close(self) -> None:
        if self.file is not None:
            self.file.close()


# --- records --------------------------------------------------------------------------------
class BadRecord(Exception):
    """An inbox file that is not a measurement record (yet: it may still be being written)."""

    def __init__(self, why: str, part: int | None = None) -> None:
        super().__init__(why)
        self.part = part


@dataclass(frozen=True)
class BadFile:
    """An inbox entry that stayed unreadable as a record: stored and alarmed, never applied.

    `whole`: its bytes were read (archived like any record); otherwise (a FIFO, a directory, a
    link, an oversized or unreadable file) it is moved aside as it is, never opened again.
    """

    path: Path
    sha256: str
    why: str
    part: int | None = None  # its part number, where that much was readable
    whole: bool = True


@dataclass(frozen=True)
class Record:
    """One inbox file, read once: its bytes' hash is its identity."""

    path: Path
    sha256: str
    part: int | None
    dimension: Decimal | None
    unit: str | None
    gauge: str | None
    measured_at: str | None
    raw: str | None
    rejected: str | None  # why the listener rejected it; None for an accepted reading

    def reading(self, status: ReadingStatus, reason: str | None = None) -> Reading:
        return Reading(shown(self.path.name), self.sha256, self.part, self.dimension, status,
                       reason, self.unit, self.gauge, self.measured_at, self.raw)


def parse_record(data: bytes, path: Path, *, rejected_folder: bool = False) -> Record:
    """A record (docs/interface.md 3.1), read strictly by the gauge's parser; exact decimals."""
    from ncpost.gauge.records import RecordFileError, format_timestamp
    from ncpost.gauge.records import parse_record as parse_gauge_record

    try:
        found = parse_gauge_record(data.decode("utf-8"), shown(path))
    except UnicodeDecodeError as exc:
        raise BadRecord(f"not UTF-8 text: {exc}") from None
    except RecordFileError as exc:
        raise BadRecord(exc.one_line(), exc.part) from None
    rejected = found.rejected
    if rejected_folder and rejected is None:
        rejected = "rejected: kept in rejected/ by the listener"
    return Record(path, hashlib.sha256(data).hexdigest(), found.part, found.dimension,
                  found.unit, found.gauge, format_timestamp(found.measured_at), found.raw,
                  rejected)


def plausibility(record: Record, profile: Profile) -> str | None:
    """Why an accepted record must not reach the law anyway (defence in depth), or None."""
    from ncpost.gauge.plausibility import implausible

    assert record.dimension is not None and record.unit is not None
    return implausible(record.dimension, record.unit, profile)


def rejected_kind(why: str) -> AlarmKind:
    """The listener's reasons start with their kind ("implausible: ...", "fault: ...")."""
    return AlarmKind.IMPLAUSIBLE if why.startswith("implausible") else AlarmKind.FAULT


# --- the program ----------------------------------------------------------------------------
def program_for(profile: Profile, master: Path | MasterCopy, decision: DecisionRow,
                law_name: str, plan: Plan | None = None) -> Iterator[bytes]:
    """The next program's bytes, in chunks of about 64 KB: the master with X shifted, the
    header after its start. From the master's `plan` where there is one (the same bytes); a
    MasterCopy is rendered from its bytes, never from the file again."""
    from ncpost.gcode import ENCODING, ERRORS, header_comment
    from ncpost.gcode.engine import rewrite_pieces  # what rewrite_file streams: multi-line runs

    next_part = decision.part + 1 + profile.process.queue
    header = header_comment(profile.nc.dialect, next_part, dec(decision.compensation_next),
                            decision.offset_next, law_name)
    if plan is not None and plan.renders(decision.offset_next):
        yield plan.render(decision.offset_next, header)
        return
    with contextlib.ExitStack() as stack:
        if isinstance(master, MasterCopy):
            handle, source = master.text(), str(master.path)
        else:
            handle = stack.enter_context(open(master, encoding=ENCODING, errors=ERRORS,
                                              newline=""))
            source = str(master)
        pending: list[str] = []
        size = 0
        for piece in rewrite_pieces(handle, decision.offset_next, profile, source=source,
                                    header=header):
            pending.append(piece)
            size += len(piece)
            if size >= 65536:
                yield "".join(pending).encode(ENCODING, ERRORS)
                pending, size = [], 0
        yield "".join(pending).encode(ENCODING, ERRORS)


def drop_program(profile: Profile, master: Path | MasterCopy, jobs: Path,
                 decision: DecisionRow, law_name: str, plans: PlanCache | None = None
                 ) -> tuple[str, str]:
    """Write the program atomically into the job folder; returns (name, sha256).

    Only from a complete master, and only if the master file still holds the bytes it was
    rendered from when the program is about to be published. MasterRefused when the master is
    the problem, MasterUnsettled when it changed meanwhile (the job folder is then untouched);
    OSError when the job folder is. `master`: a MasterCopy (the service's, checked and
    settled) or the file (`plans`: its plan is kept there between drops).
    """
    from ncpost.gcode import program_filename

    if isinstance(master, MasterCopy):
        copy = master
    else:
        data, _ = read_master(master)
        try:
            plan = plans.plan(profile, master) if plans is not None else None
        except OSError as exc:
            raise MasterRefused(f"{master}: cannot read master: {exc.strerror or exc}") from None
        copy = complete_copy(profile, master, data, plan)
    name = program_filename(profile)
    digest = hashlib.sha256()
    chunks = program_for(profile, copy, decision, law_name, copy.plan)
    try:
        with atomic_writer(jobs / name) as out:
            for chunk in chunks:
                digest.update(chunk)
                out.write(chunk)
            if not copy.unchanged():
                raise MasterUnsettled(f"{copy.path}: the master changed while the program was "
                                      "rendered: not published", profile.service.master_settle)
    except BadInput as exc:
        raise MasterRefused(exc.one_line()) from None
    return name, digest.hexdigest()


@dataclass(frozen=True)
class Blocked:
    """The state folder took no write: since when, why, and when to try again."""

    why: str
    since: str
    retry_at: float  # on the service's clock
    backoff: float


# --- the service ----------------------------------------------------------------------------
Remeasurer = Callable[[int, float], "Path | None"]
Events = list[tuple[str, dict[str, Any]]]
NO_READING = "no reading came"
# cleared once a good master is in
MASTER_ALARMS = (AlarmKind.MASTER_REFUSED, AlarmKind.MASTER_CHANGING)
GAP_LISTED = 5  # parts of a gap named one by one in the reason


@dataclass(frozen=True)
class Gap:
    """Parts with no decision before `part`: their readings were rejected or never came."""

    part: int
    after: int  # the last part decided before
    missing: int
    detail: str  # one line for the reason, the log and the operator
    unread: tuple[int, ...]  # of them, the first parts no reading at all was stored for


class Service:
    """Single-threaded decisions; the watcher and the gauge listener run in their own threads."""

    def __init__(self, config: ServiceConfig, log: EventLog,
                 remeasure: Remeasurer | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self.clock = clock  # for the state folder's retries
        self.profile = config.profile
        self.log = log
        self.remeasure = remeasure
        self.fresh = fresh_state(config.state)  # before anything creates it
        for folder in (config.inbox, config.inbox / "rejected", config.state / ARCHIVE):
            folder.mkdir(parents=True, exist_ok=True)
        self._lock_file = _lock(config.state)
        try:
            self.store = Store(config.state, check=True)  # a damaged file is named at start
            self.law_state = self._restore_law()
        except BaseException:  # let go, for run_service to try again (a full disk at start)
            with contextlib.suppress(AttributeError, sqlite3.Error):
                self.store.close()
            self._lock_file.close()
            raise
        self._retry_at: float | None = None
        self._backoff = self.profile.service.drop_retry_min
        self._deferred: set[Path] = set()
        self._blocked: Blocked | None = None  # the state folder takes no writes
        self._stuck: set[Path] = set()  # inbox entries not even quarantinable: left alone
        # the master as it may be used; its rewrite worked out once per content
        self.master = MasterWatch(config.master, self.profile.service.master_settle)
        self.stop_signal: str | None = None  # set by a signal handler, logged by the loop
        svc = self.profile.service
        self.watcher = InboxWatcher([config.inbox, config.inbox / "rejected"],
                                    polling=svc.observer == "polling",
                                    poll_interval=svc.poll_interval)

    # --- state ------------------------------------------------------------------------------
    def _restore_law(self) -> dict[str, Any]:
        configured = make_law(self.profile).state()
        latest = self.store.latest_decision()
        wanted = {"law": configured, "queue": self.profile.process.queue}
        with self.store.transaction():
            first = self.store.meta("config")
            if first is None:  # the profile's path too, for `ncpost report`
                self.store.set_meta("config", {**wanted, "profile": self.profile.source})
        if latest is None:
            return self._newer_event_state(None) or configured
        if first is not None and {k: first.get(k) for k in wanted} != wanted:
            self.log("config_changed", detail="the profile's law or queue differs from the one "
                     "this state started with; continuing with the stored law state (use a new "
                     "--state folder to start a new law)")
        return self._newer_event_state(latest) or latest.law_state

    def _newer_event_state(self, latest: DecisionRow | None) -> dict[str, Any] | None:
        """The law state after the newest event, if it came after the newest decision."""
        event = self.store.latest_event()
        if event is None or (latest is not None and (event["after_decision"] or 0) < latest.id):
            return None
        return event["law_state"]

    def law(self) -> Law:
        """A fresh copy from the committed state, so a failed transaction changes nothing."""
        return law_from_state(self._committed_law())

    def _in_force(self, last: DecisionRow | None) -> float:
        """The compensation of the program in the job folder after decision `last`."""
        base = baseline(self.store)
        if base is not None and base.covers(None if last is None else last.id):
            return base.com
        return 0.0 if last is None else last.in_force

    def applied_for(self, part: int) -> float:
        """The compensation `part` was ground with: the program in the job folder after the
        newest decision on a part at least 1 + Q parts before it (Q parts wait between grinder
        and gauge, so the program dropped after part k grinds part k+1+Q on).

        By part number, not by the count of decisions: a part with no decision (its reading
        rejected or never come) dropped no program, so the one before it stayed in force. With
        no such gaps this is exactly what ncpost.sim.replay does.
        """
        earlier = self.store.final_decision_up_to(part - 1 - self.profile.process.queue)
        since = self.store.dropped_event_since(None if earlier is None else earlier.id, part)
        if since is not None:  # an event's program replaced that decision's before `part`
            return since
        return self._in_force(earlier)

    # --- the loop ---------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        c = self.config
        self._remove_temporaries()
        self._guarded(self._check_state)
        self._guarded(sync_alarm_files, self.store)
        self._guarded(self._retry_drop, force=True)
        # before the first reading: the plan, and a refusal's alarm
        self._guarded(self._check_master)
        self.watcher.start()
        self.log("start", pid=os.getpid(), inbox=str(c.inbox), jobs=str(c.jobs),
                 state=str(c.state), master=str(c.master), port=c.port,
                 law=self.law_state["law"], observer=self.profile.service.observer)
        try:
            first = True
            while not stop.is_set():
                self._guarded(self.process_ready, stop)
                if first and self._blocked is None:
                    first = not self._guarded(self._resolve_pending, ask=True)
                if self._blocked is None:
                    self._guarded(self._retry_drop)
                    self._guarded(self._drop_reset)
                    self._guarded(self._apply_confirmed)
                self.watcher.wait(self._tick())
        finally:
            if self.stop_signal:
                self.log("signal", signal=self.stop_signal)
            self.watcher.stop()
            self.log("stop", pid=os.getpid())
            self.close()

    def _check_master(self) -> None:
        """A master that cannot be used alarms at start, not only at the first part; a good one
        clears the master alarms even when no program waits for it."""
        try:
            copy = self.master.copy(self.profile)
        except MasterUnsettled as exc:
            self.log("master_settling", detail=str(exc))
            self._retry_in(exc.wait)
            return
        except MasterRefused as exc:
            why: str | None = str(exc)
        else:
            why = refusal(self.profile, copy)
        if why is None:
            self._backoff = self.profile.service.drop_retry_min
            self._write(lambda ev: self._clear(MASTER_ALARMS, ev))
            return
        alarm = self._alarm(AlarmKind.MASTER_REFUSED, why, None)

        def body(events: Events) -> None:
            self._clear((AlarmKind.MASTER_CHANGING,), events)  # settled, but refused
            self._raise(alarm, events)

        self._write(body)
        self._retry_in(self._backoff)
        self._backoff = min(2 * self._backoff, self.profile.service.drop_retry_max)

    def _check_state(self) -> None:
        """A program of ours in the job folder that this state does not explain: hold."""
        from ncpost.gcode import program_filename

        path = self.config.jobs / program_filename(self.profile)
        program = job_program(path)
        if program is None:
            return
        why = disagreement(self.store, program, self.profile.process.queue)
        if why is None:
            return
        state = self.config.state
        origin = f" ({self.fresh})" if self.fresh else ""
        message = (f"{path} has the header PART={program.part} COM={program.com}, but {why}"
                   f"{origin}: holding. `ncpost state adopt --state {state}` takes "
                   f"COM={program.com} as the compensation in force; `ncpost state reset "
                   f"--state {state}` starts from 0")
        alarm = NewAlarm(AlarmKind.STATE_MISMATCH, message, None, stops=True)

        def body(events: Events) -> None:
            record_mismatch(self.store, program, make_law(self.profile).state())
            self._raise(alarm, events)

        self._write(body)

    def _drop_reset(self) -> None:
        """After `ncpost state reset`: the master without shift into the job folder, once."""
        base = baseline(self.store)
        if base is None or base.source != "reset" or base.program_sha256 is not None:
            return
        dropped = self.store.latest_dropped()
        if dropped is not None and not base.covers(dropped.id):
            return  # a decision after the reset dropped its own program
        queue = self.profile.process.queue
        row = DecisionRow(part=base.part - 1 - queue, final=True, measured=0.0, error=0.0,
                          applied=0.0, compensation_next=0.0, offset_next=Decimal(0),
                          action="reset", reason="ncpost state reset", law_state=base.law_state,
                          in_force=0.0, oot_run=0, drop_status=DropStatus.PENDING)
        try:
            copy = self.master.copy(self.profile)
            name, sha = drop_program(self.profile, copy, self.config.jobs, row,
                                     base.law_state["law"])
        except (MasterUnsettled, MasterRefused, OSError) as exc:
            self.log("reset_drop_failed", detail=str(exc))  # again at the next tick
            return
        self._write(lambda ev: set_reset_program(self.store, sha))
        self.log("drop", part=row.part, program=name, sha256=sha, offset="0", reset=True)

    def _remove_temporaries(self) -> None:
        """Temp files our atomic writes leave when killed mid-write (never a finished file)."""
        from ncpost.gcode import program_filename

        program = program_filename(self.profile)
        state = self.config.state
        patterns = [(self.config.jobs, f".{program}.*.tmp"), (state / "alarms", ".alarm-*.tmp"),
                    *((folder, ".*.tmp") for folder in (
                        state / ARCHIVE, state / ARCHIVE / "bad", state / ARCHIVE / "rejected",
                        state / ARCHIVE / UNCONFIRMED_DIR))]
        for folder, pattern in patterns:
            for path in folder.glob(pattern):
                self.log("temporary_removed", path=str(path))
                path.unlink(missing_ok=True)

    def close(self) -> None:
        self.store.close()
        self._lock_file.close()

    def _tick(self) -> float:
        tick = 0.5
        if self._retry_at is not None:
            tick = max(0.01, min(tick, self._retry_at - time.monotonic()))
        if self._blocked is not None:
            tick = max(0.01, min(tick, self._blocked.retry_at - self.clock()))
        return tick

    def process_ready(self, stop: threading.Event | None = None) -> None:
        """Every ready record, in part order. No input stops the loop: an entry that fails is
        quarantined with a `bad_record` alarm; a state folder that cannot be written keeps
        every record in the inbox until it can (`state_unwritable`, retried with backoff)."""
        paths = set(self.watcher.take()) | self._deferred
        self._deferred = set()
        if self._blocked is not None and (self.clock() < self._blocked.retry_at or not
                                          self._guarded(self._retry_drop, force=True)):
            self._deferred |= paths
            return
        loaded = [item for item in (self._load_safely(p) for p in paths) if item is not None]
        queue = self.profile.process.queue
        loaded.sort(key=lambda r: (_batch_order(r, queue), r.path.name))
        for index, item in enumerate(loaded):
            if stop is not None and stop.is_set():
                return  # the next start's scan finds the rest
            if not self._guarded(self._handle_safely, item):
                self._deferred |= {later.path for later in loaded[index:]}
                return
        if self._blocked is not None:
            self._guarded(self._state_recovered)

    def _load_safely(self, path: Path) -> Record | EventFile | BadFile | None:
        if path in self._stuck:
            return None
        try:
            return self._load(path)
        except Exception as exc:
            if state_trouble(exc) is not None:
                raise
            why = f"cannot be read: {type(exc).__name__}: {exc}"
            try:
                return BadFile(path, refused(path, os.lstat(path), why).identity, why,
                               whole=False)
            except FileNotFoundError:
                return None

    def _load(self, path: Path) -> Record | EventFile | BadFile | None:
        try:
            data = read_record_file(path)
        except FileNotFoundError:
            return None  # already archived
        except RefusedEntry as exc:  # never opened again: moved aside as it is
            return BadFile(path, exc.identity, exc.why, whole=False)
        except OSError as exc:  # not readable (perhaps not yet: its writer may still chmod it)
            why = f"cannot be read: {exc.strerror or exc}"
            bad = BadFile(path, refused(path, os.lstat(path), why).identity, why, whole=False)
            return self._when_settled(path, bad)
        try:
            if is_event_record(data):
                try:
                    return load_event(data, path)
                except BadInput as exc:
                    raise BadRecord(exc.one_line()) from None
            return parse_record(data, path, rejected_folder=path.parent.name == "rejected")
        except BadRecord as exc:
            bad = BadFile(path, hashlib.sha256(data).hexdigest(), str(exc), exc.part)
            return self._when_settled(path, bad)

    def _when_settled(self, path: Path, bad: BadFile) -> BadFile | None:
        """`bad` once the file has been left alone for `service.settle` s; until then it may
        still be being written, and is looked at again later."""
        settle = self.profile.service.settle
        if self.profile.service.observer == "polling":
            settle += 2 * self.profile.service.poll_interval
        try:
            young = time.time() - os.lstat(path).st_mtime < settle
        except FileNotFoundError:
            return None
        if young:
            self._deferred.add(path)
            return None
        return bad

    def _handle_safely(self, item: Record | EventFile | BadFile) -> None:
        """`_handle`, but an input that makes it fail is quarantined, never retried forever;
        state trouble is raised on, for the loop to wait and retry."""
        try:
            self._handle(item)
        except Exception as exc:
            if state_trouble(exc) is not None:
                raise
            why = f"could not be applied: {type(exc).__name__}: {exc}"
            self.log("record_failed", record=shown(item.path.name), detail=why)
            try:
                part = None if isinstance(item, EventFile) else item.part
                self._bad(BadFile(item.path, item.sha256, why, part, whole=False))
            except Exception as again:
                if state_trouble(again) is not None:
                    raise
                # Not even that: leave it where it is, not looked at again by this run.
                self._stuck.add(item.path)
                self.log("record_stuck", record=shown(item.path.name),
                         detail=f"{type(again).__name__}: {again}")

    # --- a state folder that cannot be written ----------------------------------------------
    def _guarded(self, step: Callable[..., None], *args: Any, **kwargs: Any) -> bool:
        """Run one step; if the state folder cannot be written (disk full, read-only, I/O
        error, database locked), alarm and wait instead of ending: False."""
        try:
            step(*args, **kwargs)
        except Exception as exc:
            why = state_trouble(exc)
            if why is None:
                raise
            self._state_failed(why)
            return False
        return True

    def _state_failed(self, why: str) -> None:
        svc = self.profile.service
        blocked = self._blocked
        backoff = svc.drop_retry_min if blocked is None else min(2 * blocked.backoff,
                                                                 svc.drop_retry_max)
        since = now() if blocked is None else blocked.since
        self._blocked = Blocked(why, since, self.clock() + backoff, backoff)
        self.log("state_unwritable", state=str(self.config.state), detail=why, since=since,
                 retry_in=backoff)
        if blocked is None:  # into the store too, if there happens to be room for that much
            with contextlib.suppress(Exception):
                self._write(lambda ev: self._raise(self._state_alarm(), ev))

    def _state_alarm(self) -> NewAlarm:
        assert self._blocked is not None
        return self._alarm("state_unwritable", f"{self.config.state}: {self._blocked.why}; "
                           f"records wait in the inbox (since {self._blocked.since})", None)

    def _state_recovered(self) -> None:
        """A write after the trouble went through: raise (if it could not be stored then) and
        clear the alarm, in one more write that must go through too."""
        def body(events: Events) -> None:
            self._raise(self._state_alarm(), events)
            events.extend(("alarm_cleared", {"id": i, "kind": "state_unwritable"})
                          for i in self.store.clear("state_unwritable"))

        self._write(body)
        assert self._blocked is not None
        self.log("state_writable", state=str(self.config.state), since=self._blocked.since)
        self._blocked = None

    # --- one record -------------------------------------------------------------------------
    def _handle(self, record: Record | EventFile | BadFile) -> None:
        path = record.path
        if isinstance(record, BadFile):
            self._bad(record)
            return
        if isinstance(record, EventFile):
            apply_event(self, record)
            return
        known = self.store.reading_status(record.sha256)
        if known is not None:
            self.log("record_known", record=path.name, part=record.part, status=known,
                     detail="already stored: not applied again")
            self._archive(path, known)
            return
        self.log("record", record=path.name, part=record.part,
                 dimension=None if record.dimension is None else str(record.dimension))
        why = record.rejected or plausibility(record, self.profile)
        if why is not None:
            self._reject(record, why)
            return
        pending = self.store.latest_decision()
        if pending is not None and not pending.final:
            if pending.part == record.part:
                self._decide_remeasured(record, pending)
                return
            self._resolve_pending(ask=False)
        self._decide(record)

    def _bad(self, bad: BadFile) -> None:
        known = self.store.reading_status(bad.sha256)
        name = shown(bad.path.name)
        if known is None:
            self.log("record_bad", record=name, part=bad.part, detail=bad.why)
            reading = Reading(name, bad.sha256, bad.part, None, ReadingStatus.BAD, bad.why)
            alarm = self._alarm(AlarmKind.BAD_RECORD, f"{name}: {bad.why}", bad.part)
            self._commit(reading, [], [alarm])
        if bad.whole:
            self._archive(bad.path, ReadingStatus.BAD)
        else:
            self._quarantine(bad.path)

    def _reject(self, record: Record, why: str) -> None:
        kind = rejected_kind(why)
        alarm = self._alarm(kind, f"part {record.part}: {why}", record.part)
        self._commit(record.reading(ReadingStatus.REJECTED, why), [], [alarm])
        self._archive(record.path, ReadingStatus.REJECTED)

    def _decide(self, record: Record) -> None:
        assert record.part is not None and record.dimension is not None
        last = self.store.latest_decision(final=True)
        if last is not None and record.part <= last.part:
            late = not self.store.decided(record.part)
            if late:
                detail = f"part {record.part} arrived after part {last.part}: stored, not applied"
            elif record.part < last.part:
                detail = (f"a second record for part {record.part}, after part {last.part} was "
                          "decided: stored, not applied")
            else:
                detail = ("a second record for a decided part (a re-measure after the "
                          "decision): stored, not applied")
            self.log("record_not_applied", record=record.path.name, part=record.part,
                     detail=detail)
            # Only the newest part is ever re-measured. Anything older is late, or the gauge's
            # part count went back, and then the loop would learn nothing any more: say so.
            alarms = [self._alarm(AlarmKind.PART_ORDER, f"{detail}; a late record, or the "
                                  "gauge's "
                                  "part count went back (its gauge-state.json behind this "
                                  "state)", record.part)] if record.part < last.part else []
            self._commit(record.reading(ReadingStatus.NOT_APPLIED, detail), [], alarms)
            self._archive(record.path, ReadingStatus.NOT_APPLIED)
            return
        jump = self.profile.service.max_part_jump
        if (last is not None and record.part - last.part > jump
                and record.part != self.store.meta(CONFIRMED_PART)):
            self._hold_jump(record, last)
            return
        applied = self.applied_for(record.part)
        holding = self.store.holding()
        law = self.law()
        measured = float(record.dimension)
        if holding:
            self._commit_decisions(record, [self._hold(law, record, applied, last, holding)])
            return
        first = law.update(measured, applied, part=record.part)
        if first.action != "remeasure":
            self._commit_decisions(record, [self._row(law, first, last, final=True)])
            return
        ask = self.remeasure is not None
        first_row = self._row(law, first, last, final=False)
        if ask:
            self._commit_decisions(record, [first_row])
            self._ask_remeasure(record.part)
            return
        second = law.update(measured, applied, part=record.part, remeasured=True)
        second = _with_reason(second, "no gauge port to ask for a re-measure: decided on the "
                              f"first reading; {second.reason}")
        self._commit_decisions(record, [first_row, self._row(law, second, last, final=True)])

    def _hold_jump(self, record: Record, last: DecisionRow) -> None:
        """Far beyond the last decided part: kept, alarmed, not learned until confirmed."""
        assert record.part is not None
        detail = (f"part {record.part} is {record.part - last.part} after the last decided part "
                  f"{last.part} (service.max_part_jump = {self.profile.service.max_part_jump}):"
                  f" stored, not learned until `ncpost state confirm-part {record.part} --state "
                  f"{self.config.state}`")
        self.log("record_not_applied", record=record.path.name, part=record.part,
                 detail=detail)
        alarm = self._alarm(AlarmKind.PART_JUMP, detail, record.part)
        self._commit(record.reading(ReadingStatus.UNCONFIRMED, detail), [], [alarm])
        self._archive(record.path, ReadingStatus.UNCONFIRMED)

    def _apply_confirmed(self) -> None:
        """After `ncpost state confirm-part N`: decide the held readings from part N on."""
        part = self.store.meta(CONFIRMED_PART)
        if part is None:
            return
        for reading in self.store.unconfirmed(part):
            path = self.config.state / ARCHIVE / UNCONFIRMED_DIR / reading.record
            record = Record(path, reading.sha256, reading.part, reading.dimension, reading.unit,
                            reading.gauge, reading.measured_at, reading.raw, None)
            self.log("record_confirmed", record=reading.record, part=reading.part)
            self._decide(record)
        with self.store.transaction():
            self.store.delete_meta(CONFIRMED_PART)

    def _ask_remeasure(self, part: int) -> None:
        assert self.remeasure is not None
        timeout = self.profile.service.remeasure_timeout
        self.log("remeasure_request", part=part, timeout=timeout)
        path = self.remeasure(part, timeout)
        if path is not None and path.exists():
            item = self._load(path)
            if item is not None:
                self._handle(item)
                return
        self._resolve_pending(ask=False)

    def _decide_remeasured(self, record: Record, pending: DecisionRow) -> None:
        assert record.dimension is not None
        last = self.store.latest_decision(final=True)
        law = self.law()
        decision = law.update(float(record.dimension), pending.applied, part=pending.part,
                              remeasured=True)
        self._commit_decisions(record, [self._row(law, decision, last, final=True)],
                               status=ReadingStatus.REMEASURE)

    def _resolve_pending(self, *, ask: bool) -> None:
        """A re-measure that never came: ask again (at start), or decide on the first reading."""
        pending = self.store.latest_decision()
        if pending is None or pending.final:
            return
        if ask and self.remeasure is not None:
            self._ask_remeasure(pending.part)
            return
        last = self.store.latest_decision(final=True)
        law = self.law()
        first = float(self.store.first_reading(pending))
        decision = law.update(first, pending.applied, part=pending.part, remeasured=True)
        why = "re-measure asked for but none came: decided on the first reading"
        decision = _with_reason(decision, f"{why}; {decision.reason}")
        alarm = self._alarm(AlarmKind.REMEASURE_FAILED, f"part {pending.part}: {why}",
                            pending.part)
        row = self._row(law, decision, last, final=True)
        self._write(lambda ev: self._insert(pending.reading_id, [row], [alarm], ev))
        self._drop_latest()

    # --- decisions into rows ------------------------------------------------------------------
    def _row(self, law: Law, d: Decision, last: DecisionRow | None, *, final: bool
             ) -> NewDecision:
        s = law.settings
        in_force = self._in_force(last)
        oot = 0
        if final:
            out = abs(dec(s.desired) - dec(d.measured)) >= dec(s.tolerance)
            oot = (last.oot_run + 1 if last else 1) if out else 0
        return NewDecision(
            part=d.part or 0, final=final, measured=d.measured, error=d.error,
            applied=d.applied, compensation_next=d.compensation_next,
            offset_next=s.offset_of(s.counts(d.compensation_next)), action=d.action,
            reason=d.reason, law_state=law.state(), in_force=in_force, oot_run=oot,
            drop_status=DropStatus.PENDING if final else DropStatus.NONE)

    def _hold(self, law: Law, record: Record, applied: float, last: DecisionRow | None,
              holding: list[Alarm]) -> NewDecision:
        s = law.settings
        measured = float(record.dimension)  # type: ignore[arg-type]
        in_force = self._in_force(last)
        ids = ", ".join(f"#{a.id} {a.kind}" for a in holding)
        d = Decision(measured, float(dec(s.desired) - dec(measured)), applied, in_force, "hold",
                     f"holding since alarm {ids}: not compensating until {_release(holding)}",
                     record.part)
        return replace(self._row(law, d, last, final=True), drop_status=DropStatus.HELD)

    def _alarm(self, kind: AlarmKind, message: str, part: int | None) -> NewAlarm:
        return NewAlarm(kind, message, part, kind in self.profile.service.hold_on)

    def _gap(self, part: int) -> Gap | None:
        """Parts between the last decided one and `part` that have no decision, and why.

        Inside the transaction, before `part`'s final decision is stored. Parts before the
        first decision are not a gap: the state may start at any part.
        """
        last = self.store.latest_decision(final=True)
        if last is None or part <= last.part + 1:
            return None
        first, end = last.part + 1, part - 1
        why = self.store.reading_reasons(first, end)
        missing = range(first, end + 1)
        nothing = self._no_reading(last)
        listed = "; ".join(f"{p}: {why.get(p, nothing)}" for p in missing[:GAP_LISTED])
        more = f"; {len(missing) - GAP_LISTED} more" if len(missing) > GAP_LISTED else ""
        detail = (f"no decision for part {first} ({why.get(first, nothing)})" if first == end
                  else f"no decision for parts {first}-{end} ({listed}{more})")
        return Gap(part, last.part, len(missing), detail,
                   # bounded: a gap (a confirmed part number jump) may be 10**12 parts long
                   tuple(itertools.islice((p for p in missing if p not in why), GAP_LISTED)))

    def _no_reading(self, last: DecisionRow) -> str:
        """What to say of a part in a gap with no reading stored: a record too broken to say
        its part may have been its reading. Bad records are taken before good ones of the
        same batch, so the window starts at the part decided before `last`."""
        before = self.store.final_decision_up_to(last.part - 1)
        unreadable = self.store.unnumbered_bad_since(0 if before is None else before.reading_id)
        if not unreadable:
            return NO_READING
        since = "the start" if before is None else f"part {before.part}"
        return (f"no readable reading: {unreadable} unreadable record"
                f"{'s' if unreadable > 1 else ''} came since {since}")

    def _decision_alarms(self, rows: list[NewDecision], gap: Gap | None,
                         ) -> tuple[list[NewAlarm], list[str]]:
        """Alarms raised and conditions cleared by the final decision."""
        final = rows[-1]
        raised = []
        cleared = [AlarmKind.IMPLAUSIBLE, AlarmKind.FAULT, AlarmKind.BAD_RECORD,
                   AlarmKind.PART_MISSING, AlarmKind.PART_ORDER]
        if gap is not None and gap.unread:
            # a rejected reading raised its own alarm; a part with no reading at all has none
            raised.append(self._alarm(AlarmKind.PART_MISSING,
                                      f"{gap.detail}, seen at part {gap.part}",
                                      gap.unread[0]))
        if final.action == "alarm":
            limit = AlarmKind.COM_LIMIT in final.reason
            kind = AlarmKind.COM_LIMIT if limit else AlarmKind.LAW_ALARM
            raised.append(self._alarm(kind, f"part {final.part}: {final.reason}", final.part))
        else:
            cleared += [AlarmKind.COM_LIMIT, AlarmKind.LAW_ALARM]
        n = self.profile.service.max_out_of_tolerance_in_row
        if final.oot_run and final.oot_run % n == 0:
            raised.append(self._alarm(
                AlarmKind.OUT_OF_TOLERANCE, f"{final.oot_run} parts in a row out of tolerance, the "
                f"last one part {final.part}", final.part))
        elif final.oot_run == 0:
            cleared.append(AlarmKind.OUT_OF_TOLERANCE)
        return raised, cleared

    # --- commits ----------------------------------------------------------------------------
    def _write(self, body: Callable[[Events], None]) -> None:
        """Run `body` in one transaction; log its events and rewrite alarm files once committed."""
        events: Events = []
        try:
            with self.store.transaction():
                body(events)
        except BaseException:
            self.law_state = self._committed_law()
            raise
        for event, fields in events:
            self.log(event, **fields)
        sync_alarm_files(self.store)

    def _commit(self, reading: Reading, rows: list[NewDecision], alarms: list[NewAlarm]) -> None:
        """The reading, its decisions, the law state and the alarms: all or nothing."""
        self._write(lambda ev: self._insert(self.store.add_reading(reading), rows, alarms, ev))

    def _insert(self, reading_id: int, rows: list[NewDecision], alarms: list[NewAlarm],
                events: Events) -> None:
        """Inside a transaction; `events` collects what to log once it is committed."""
        cleared: list[str] = []
        if rows and rows[-1].final:
            gap = self._gap(rows[-1].part)
            if gap is not None:  # the history says why the parts before have no decision
                rows = [*rows[:-1], replace(rows[-1], reason=f"{rows[-1].reason}; {gap.detail}")]
                events.append(("part_gap", {"part": gap.part, "after": gap.after,
                                            "missing": gap.missing, "detail": gap.detail}))
            extra, cleared = self._decision_alarms(rows, gap)
            alarms = alarms + extra
        for kind in cleared:
            for alarm_id in self.store.clear(kind):
                events.append(("alarm_cleared", {"id": alarm_id, "kind": kind}))
        for row in rows:
            self.store.add_decision(reading_id, row)
            self.law_state = row.law_state
            events.append(("decision", {
                "part": row.part, "measured": row.measured, "action": row.action,
                "applied": row.applied, "compensation_next": row.compensation_next,
                "offset_next": str(row.offset_next), "reason": row.reason}))
        for alarm in alarms:
            self._raise(alarm, events)

    def _raise(self, alarm: NewAlarm, events: Events) -> None:
        """Inside a transaction: one alarm per standing condition, not one per reading."""
        if self.store.uncleared(alarm.kind) is None:
            alarm_id = self.store.add_alarm(alarm)
            events.append(("alarm", {"id": alarm_id, "kind": alarm.kind, "part": alarm.part,
                                     "stops_compensation": alarm.stops,
                                     "message": alarm.message}))

    def _committed_law(self) -> dict[str, Any]:
        latest = self.store.latest_decision()
        newer = self._newer_event_state(latest)
        if newer is not None:
            return newer
        base = baseline(self.store)
        if base is not None and base.covers(None if latest is None else latest.id):
            return base.law_state
        return latest.law_state if latest is not None else make_law(self.profile).state()

    def _commit_decisions(self, record: Record, rows: list[NewDecision],
                          status: ReadingStatus = ReadingStatus.APPLIED) -> None:
        self._commit(record.reading(status), rows, [])
        self._drop_latest()
        self._archive(record.path, status)

    def _drop_latest(self) -> None:
        latest = self.store.latest_decision()
        if latest is not None and latest.drop_status == DropStatus.PENDING:
            self._drop(latest)

    # --- the drop ---------------------------------------------------------------------------
    def _drop(self, decision: DecisionRow) -> None:
        if any(a.kind == AlarmKind.STATE_MISMATCH for a in self.store.holding()):
            return  # a decision of a state that does not match the job folder: never dropped
        started = time.monotonic()
        try:
            copy = self.master.copy(self.profile)
            name, sha = drop_program(self.profile, copy, self.config.jobs, decision,
                                     decision.law_state["law"])
        except MasterUnsettled as exc:
            self._drop_failed(decision, DropStatus.PENDING, AlarmKind.MASTER_CHANGING, str(exc),
                              exc.wait)
            return
        except MasterRefused as exc:
            self._drop_failed(decision, DropStatus.REFUSED, AlarmKind.MASTER_REFUSED, str(exc))
            return
        except OSError as exc:
            why = f"{self.config.jobs}: cannot write the program: {exc.strerror or exc}"
            self._drop_failed(decision, DropStatus.PENDING, AlarmKind.JOBS_UNWRITABLE, why)
            return
        def body(events: Events) -> None:
            self.store.set_drop(decision.id, DropStatus.DROPPED, program=name, sha256=sha,
                                in_force=decision.compensation_next)
            self.store.supersede_pending(decision.id)
            self._clear((*MASTER_ALARMS, AlarmKind.JOBS_UNWRITABLE), events)

        self._write(body)
        self._retry_at = None
        self._backoff = self.profile.service.drop_retry_min
        self.log("drop", part=decision.part, program=name, sha256=sha,
                 offset=str(decision.offset_next), ms=round(1000 * (time.monotonic() - started), 2))

    def _clear(self, kinds: tuple[AlarmKind, ...], events: Events) -> None:
        """Inside a transaction: these conditions went away."""
        for kind in kinds:
            events.extend(("alarm_cleared", {"id": i, "kind": kind})
                          for i in self.store.clear(kind))

    def _retry_in(self, seconds: float) -> None:
        self._retry_at = time.monotonic() + seconds

    def _drop_failed(self, decision: DecisionRow, status: DropStatus, kind: AlarmKind, why: str,
                     retry_in: float | None = None) -> None:
        def body(events: Events) -> None:
            if kind == AlarmKind.MASTER_REFUSED:
                self._clear((AlarmKind.MASTER_CHANGING,), events)  # settled, but refused
            self.store.set_drop(decision.id, status)
            self.store.supersede_pending(decision.id)
            self._insert(decision.reading_id, [], [self._alarm(kind, why, decision.part)], events)

        self._write(body)
        if retry_in is not None:  # a master being copied: look again once it could be settled
            self._retry_in(retry_in)
            self.log("drop_failed", part=decision.part, kind=kind, detail=why,
                     retry_in=round(retry_in, 3))
            return
        self._retry_in(self._backoff)
        self.log("drop_failed", part=decision.part, kind=kind, detail=why,
                 retry_in=self._backoff)
        self._backoff = min(2 * self._backoff, self.profile.service.drop_retry_max)

    def _retry_drop(self, *, force: bool = False) -> None:
        """The newest decision's program, if it is not in the job folder yet."""
        if not force and (self._retry_at is None or time.monotonic() < self._retry_at):
            return
        self._retry_at = None
        latest = self.store.latest_decision(final=True)
        if latest is not None and latest.drop_status in (DropStatus.PENDING,
                                                         DropStatus.REFUSED):
            self._drop(latest)
        elif any(self.store.uncleared(kind) for kind in MASTER_ALARMS):
            self._check_master()  # no program waits, but the alarm clears once the master is good

    # --- archive ----------------------------------------------------------------------------
    def _archive(self, path: Path, status: ReadingStatus) -> None:
        """Take a record out of the inbox, after its reading is committed; never lose it.

        Link + unlink, not rename: a rename out of a watched folder is an unpaired move that
        watchdog's inotify emitter holds for 0.5 s, delaying every event queued after it.
        """
        sub = {ReadingStatus.REJECTED: REJECTED_DIR, ReadingStatus.BAD: "bad",
               ReadingStatus.UNCONFIRMED: UNCONFIRMED_DIR}.get(status)
        folder = self.config.state / ARCHIVE / sub if sub else self.config.state / ARCHIVE
        folder.mkdir(parents=True, exist_ok=True)
        try:
            data = read_record_file(path)
        except FileNotFoundError:
            return
        except RefusedEntry:  # swapped for something else since it was read
            self._quarantine(path)
            return
        n = 0
        while True:
            target = archive_name(folder, path.name, n)
            try:
                os.link(path, target, follow_symlinks=False)
                break
            except FileExistsError:
                if same_bytes(target, data):
                    break  # archived before a crash: only the inbox copy is left to remove
                n += 1
            except FileNotFoundError:
                return
            except OSError as exc:
                if exc.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK):
                    raise
                # inbox and state on different file systems (or no hard links there): copy
                if os.path.lexists(target):
                    n += 1
                    continue
                with atomic_writer(target) as out:
                    out.write(data)
                break
        fsync_dir(folder)
        path.unlink(missing_ok=True)
        fsync_dir(path.parent)

    def _quarantine(self, path: Path) -> None:
        """Move an inbox entry that is no record file aside as it is, never opened: a rename
        into archive/bad/, or, with the state on another file system (a FIFO or a directory
        cannot be copied), into the inbox's hidden `.bad/` folder, which is never read."""
        for folder in (self.config.state / ARCHIVE / "bad", self.config.inbox / QUARANTINE):
            folder.mkdir(parents=True, exist_ok=True)
            n = 0
            while os.path.lexists(target := archive_name(folder, path.name, n)):
                n += 1
            try:
                os.rename(path, target)
            except FileNotFoundError:
                return
            except OSError as exc:
                if exc.errno == errno.EXDEV:
                    continue
                raise
            fsync_dir(folder)
            fsync_dir(path.parent)
            self.log("quarantined", record=shown(path.name), to=shown(target))
            return


def _batch_order(item: Record | EventFile | BadFile, queue: int) -> float:
    """Part order; an event after the reading whose decision set its part's program; a bad
    file whose part is unknown first, so that a gap it leaves is told (see `_no_reading`)."""
    if isinstance(item, EventFile):
        return item.order(queue)
    return -math.inf if item.part is None else item.part


def _release(holding: list[Alarm]) -> str:
    """The command that releases these holding alarms."""
    if any(a.kind == AlarmKind.STATE_MISMATCH for a in holding):
        return "`ncpost state adopt` or `ncpost state reset`"
    return "`ncpost resume`"


def _with_reason(decision: Decision, reason: str) -> Decision:
    return replace(decision, reason=reason)


def _lock(state: Path) -> IO[str]:
    """One service per state folder; the kernel releases the lock when the process dies."""
    state.mkdir(parents=True, exist_ok=True)
    handle = open(state / LOCK_NAME, "a+", encoding="utf-8")  # noqa: SIM115
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise RuntimeError(f"another `ncpost serve` is running on {state}") from None
    with contextlib.suppress(OSError):  # the pid is for people: a full disk must not stop us
        os.ftruncate(handle.fileno(), 0)
        os.pwrite(handle.fileno(), f"{os.getpid()}\n".encode(), 0)
    return handle



def _open_service(config: ServiceConfig, log: EventLog, remeasure: Remeasurer | None,
                  stop: threading.Event) -> Service | None:
    """The service on its state folder; one that takes no write yet (its disk full at start)
    is waited for with backoff and a `state_unwritable` line, not an exit 1 that a supervisor
    restarts into the same full disk. None if stopped meanwhile."""
    svc = config.profile.service
    backoff, since = svc.drop_retry_min, now()
    while True:
        try:
            return Service(config, log, remeasure)
        except Exception as exc:
            why = state_trouble(exc)
            if why is None:
                raise
        log("state_unwritable", state=str(config.state), detail=why, since=since,
            retry_in=backoff)
        if stop.wait(backoff):
            return None
        backoff = min(2 * backoff, svc.drop_retry_max)


def run_service(config: ServiceConfig, log: EventLog | None = None) -> None:
    """`ncpost serve`: gauge listener (if a port is given) + watcher + decisions, until a signal."""
    log = log or EventLog(config.log_file)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        # No logging here: the main thread may be inside the log's lock right now.
        if service_box:  # a signal while the service is still being made just stops it
            service_box[0].stop_signal = signal.Signals(signum).name
        stop.set()

    service_box: list[Service] = []

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    listener_stop = threading.Event()
    thread = None
    remeasure = None
    outputs = None
    try:
        if config.port:
            from ncpost.gauge.listener import Listener

            listener = Listener(config.profile, config.port, config.inbox,
                                state_dir=config.state / "gauge",
                                log=lambda fields: log(**fields))
            remeasure = listener.request_remeasure
            thread = threading.Thread(target=listener.run, args=(listener_stop,),
                                      name="gauge-listener", daemon=True)
        service = _open_service(config, log, remeasure, stop)
        if service is None:
            return  # stopped while waiting for the state folder
        service_box.append(service)
        if thread is not None:
            listener.count_from((service.store.last_part() or 0) + 1)
            thread.start()
        from ncpost.plant.outputs import PlantOutputs

        outputs = PlantOutputs(config.profile, config.state, log).start()
        service.run(stop)
    finally:
        if outputs is not None:
            outputs.stop()
        listener_stop.set()
        if thread is not None and thread.ident is not None:  # a start-up error came before it
            thread.join(timeout=5)
        log.close()

"""The service's memory: one SQLite file (stdlib, WAL) under the state folder.

Everything the service knows is here, so a restart after any crash continues exactly where the
last committed transaction left it: every reading (raw, accepted or rejected and why), every
decision with the law's state after it, every program dropped (name, sha256), every alarm.
A reading and the decisions and alarms it caused are committed in one transaction.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from decimal import Decimal
from enum import StrEnum
from pathlib import Path
from typing import Any

from ncpost.errors import BadInput

DB_NAME = "ncpost.db"
SCHEMA_VERSION = 6
MAIN = "main"  # the one feature of a profile without [[feature]] tables (and of older states)

# Each entry brings the schema from version i to i+1; never edit a released step, append one.
MIGRATIONS: tuple[str, ...] = (
    """
    CREATE TABLE readings (
        id INTEGER PRIMARY KEY,
        record TEXT NOT NULL,            -- file name the reading came in as
        sha256 TEXT NOT NULL UNIQUE,     -- of the record file's bytes: a record is applied once
        part INTEGER,                    -- NULL when the record could not be read
        dimension TEXT,                  -- exact decimal text; NULL for faults, bad records
        unit TEXT, gauge TEXT, measured_at TEXT, raw TEXT,
        status TEXT NOT NULL,            -- a ReadingStatus
        reason TEXT,
        received_at TEXT NOT NULL
    );
    CREATE TABLE decisions (
        id INTEGER PRIMARY KEY,
        part INTEGER NOT NULL,
        seq INTEGER UNIQUE,              -- 0-based index of final decisions, NULL if not final
        reading_id INTEGER NOT NULL REFERENCES readings(id),
        measured REAL NOT NULL, error REAL NOT NULL, applied REAL NOT NULL,
        compensation_next REAL NOT NULL,
        offset_next TEXT NOT NULL,       -- exact decimal X shift of compensation_next
        action TEXT NOT NULL, reason TEXT NOT NULL,
        law_state TEXT NOT NULL,         -- JSON: the law after this decision
        in_force REAL NOT NULL,          -- compensation of the program in the job folder after it
        oot_run INTEGER NOT NULL,        -- out-of-tolerance parts in a row, this one included
        drop_status TEXT NOT NULL,       -- a DropStatus
        program TEXT, program_sha256 TEXT,
        decided_at TEXT NOT NULL, dropped_at TEXT
    );
    CREATE TABLE alarms (
        id INTEGER PRIMARY KEY,
        kind TEXT NOT NULL,
        part INTEGER,
        message TEXT NOT NULL,
        stops INTEGER NOT NULL,          -- 1: compensation holds until `ncpost resume`
        raised_at TEXT NOT NULL,
        cleared_at TEXT,                 -- the condition went away (e.g. job folder writable again)
        acked_at TEXT, resumed_at TEXT, note TEXT
    );
    CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
    """,
    """
    CREATE TABLE events (
        id INTEGER PRIMARY KEY,
        record TEXT NOT NULL,            -- file name the event came in as
        sha256 TEXT NOT NULL UNIQUE,     -- of the record file's bytes: an event is applied once
        kind TEXT NOT NULL,              -- dress | wheel_change | restart | new_batch
        part INTEGER NOT NULL,           -- it happened before this part was ground
        feature TEXT, at TEXT NOT NULL,
        after_decision INTEGER,          -- the newest decision's id when it was applied
        compensation_next REAL NOT NULL, -- the law's next compensation after it
        law_state TEXT NOT NULL,         -- JSON: the law after the event
        program TEXT, program_sha256 TEXT, -- the program dropped for it, if it changed
        received_at TEXT NOT NULL
    );
    """,
    # 3: who acknowledged an alarm, the cause they found and the action they took; who resumed.
    # Rows by part, for the operator page's reads of the parts that changed (and `decided`).
    """
    ALTER TABLE alarms ADD COLUMN acked_by TEXT;
    ALTER TABLE alarms ADD COLUMN ack_cause TEXT;
    ALTER TABLE alarms ADD COLUMN ack_action TEXT;
    ALTER TABLE alarms ADD COLUMN resumed_by TEXT;
    CREATE INDEX readings_part ON readings(part);
    CREATE INDEX decisions_part ON decisions(part);
    """,
    # 4: several features per part. Every reading, decision and alarm says its feature (NULL:
    # a record that could not be read, an alarm of the machine, not of one feature); what an
    # older state holds was the one feature `main`. A part is decided once per feature.
    """
    ALTER TABLE readings ADD COLUMN feature TEXT;
    ALTER TABLE decisions ADD COLUMN feature TEXT NOT NULL DEFAULT 'main';
    ALTER TABLE alarms ADD COLUMN feature TEXT;
    UPDATE readings SET feature = 'main' WHERE status != 'bad';
    UPDATE alarms SET feature = 'main' WHERE part IS NOT NULL;
    CREATE UNIQUE INDEX decisions_final ON decisions(feature, part) WHERE seq IS NOT NULL;
    CREATE INDEX decisions_feature ON decisions(feature, seq);
    CREATE INDEX readings_feature ON readings(feature, part);
    """,
    # 5: a process event is told to each feature it concerns (without a feature: every one, it
    # happened to the machine), so its record is applied once per (file, feature), not once.
    # SQLite cannot drop a UNIQUE: the table is made anew. What an older state holds keeps the
    # feature it was told to (no feature: `main`, the one law of such a state).
    """
    CREATE TABLE events_by_feature (
        id INTEGER PRIMARY KEY,
        record TEXT NOT NULL,            -- file name the event came in as
        sha256 TEXT NOT NULL,            -- of the record file's bytes
        kind TEXT NOT NULL,              -- dress | wheel_change | restart | new_batch
        part INTEGER NOT NULL,           -- it happened before this part was ground
        feature TEXT NOT NULL,           -- the feature whose law was told
        at TEXT NOT NULL,
        after_decision INTEGER,          -- the newest decision's id when it was applied
        compensation_next REAL NOT NULL, -- the feature's law's next compensation after it
        law_state TEXT NOT NULL,         -- JSON: the feature's law after the event
        program TEXT, program_sha256 TEXT, -- the program dropped for it, if it changed
        received_at TEXT NOT NULL,
        UNIQUE (sha256, feature)         -- applied once per feature
    );
    INSERT INTO events_by_feature SELECT id, record, sha256, kind, part,
        COALESCE(feature, 'main'), at, after_decision, compensation_next, law_state, program,
        program_sha256, received_at FROM events ORDER BY id;
    DROP TABLE events;
    ALTER TABLE events_by_feature RENAME TO events;
    CREATE INDEX events_feature ON events(feature, id);
    -- an alarm about one input (a bad record, a rejected reading) counts the inputs of its run
    ALTER TABLE alarms ADD COLUMN times INTEGER NOT NULL DEFAULT 1;
    """,
    # 6: every input of an alarm is a row: its raising, and each further input of a counted
    # alarm's run (whose row keeps the latest text only), so that the plant hears of every one
    # (MQTT's alarm topic) and none is lost. An older state's alarms keep their ids here.
    """
    CREATE TABLE alarm_inputs (
        id INTEGER PRIMARY KEY,
        alarm_id INTEGER NOT NULL REFERENCES alarms(id),
        times INTEGER NOT NULL,          -- the run's count with this input (1: raised)
        part INTEGER,                    -- the part of this input, if it named one
        message TEXT NOT NULL,           -- the alarm's message as it stood after this input
        at TEXT NOT NULL
    );
    INSERT INTO alarm_inputs SELECT id, id, times, part, message, raised_at FROM alarms
        ORDER BY id;
    """,
)


def _corrupt(exc: sqlite3.DatabaseError) -> bool:
    """Damage to the file itself (not a full disk or a lock): the store cannot be used."""
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB)
    return type(exc) is sqlite3.DatabaseError  # quick_check's findings


class ReadingStatus(StrEnum):
    """What became of a stored reading (readings.status)."""

    APPLIED = "applied"  # decided on
    REMEASURE = "remeasure"  # the second reading of a part the law asked to measure again
    REJECTED = "rejected"  # the listener rejected it, or it is implausible: an alarm
    BAD = "bad"  # not a measurement record: an alarm
    NOT_APPLIED = "not_applied"  # late, or a second record for a decided part
    UNCONFIRMED = "unconfirmed"  # a part number jump: waits for `ncpost state confirm-part`


class DropStatus(StrEnum):
    """Where a decision's program is (decisions.drop_status)."""

    PENDING = "pending"  # to be dropped (again: the job folder or the master was not ready)
    DROPPED = "dropped"  # in the job folder
    REFUSED = "refused"  # the master was refused; retried with backoff
    SUPERSEDED = "superseded"  # a newer decision's program came first
    HELD = "held"  # compensation holds: no program
    NONE = "none"  # not a final decision (a re-measure request)


def now() -> str:
    """UTC time stamp with milliseconds, the way the record files write it."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


@dataclass(frozen=True)
class Reading:
    record: str
    sha256: str
    part: int | None
    dimension: Decimal | None
    status: ReadingStatus
    reason: str | None = None
    unit: str | None = None
    gauge: str | None = None
    measured_at: str | None = None
    raw: str | None = None
    feature: str | None = None  # None: a record that could not be read


@dataclass(frozen=True)
class NewDecision:
    """A decision about to be stored."""

    part: int
    final: bool  # False for a re-measure request: the part is decided by the next decision
    measured: float
    error: float
    applied: float
    compensation_next: float
    offset_next: Decimal
    action: str
    reason: str
    law_state: dict[str, Any]
    in_force: float
    oot_run: int
    drop_status: DropStatus
    feature: str = MAIN


@dataclass(frozen=True)
class DecisionRow(NewDecision):
    """A stored decision."""

    id: int = 0
    seq: int | None = None
    reading_id: int = 0
    program: str | None = None
    program_sha256: str | None = None


@dataclass(frozen=True)
class NewEvent:
    """A process event as applied: the law's state and next compensation after it."""

    record: str
    sha256: str
    kind: str
    part: int
    feature: str  # the feature whose law was told (`main` without [[feature]] tables)
    at: str
    compensation_next: float
    law_state: dict[str, Any]
    program: str | None = None
    program_sha256: str | None = None


@dataclass(frozen=True)
class NewAlarm:
    kind: str
    message: str
    part: int | None = None
    stops: bool = False
    feature: str | None = None  # None: the machine's alarm, not one feature's


@dataclass(frozen=True)
class Alarm:
    id: int
    kind: str
    part: int | None
    message: str
    stops: bool
    raised_at: str
    cleared_at: str | None
    acked_at: str | None
    resumed_at: str | None
    note: str | None
    acked_by: str | None = None
    ack_cause: str | None = None
    ack_action: str | None = None
    resumed_by: str | None = None
    feature: str | None = None
    count: int = 1  # the inputs of its run (an alarm about one input); 1 for the others

    @property
    def open(self) -> bool:
        """Still shown to the operator: not acknowledged, or stopping and not resumed."""
        return self.acked_at is None or (self.stops and self.resumed_at is None)

    @property
    def holding(self) -> bool:
        return self.stops and self.resumed_at is None

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "kind": self.kind, "part": self.part, "message": self.message,
            "stops_compensation": self.stops, "raised_at": self.raised_at,
            "cleared_at": self.cleared_at, "acked_at": self.acked_at,
            "resumed_at": self.resumed_at, "note": self.note, "acked_by": self.acked_by,
            "ack_cause": self.ack_cause, "ack_action": self.ack_action,
            "resumed_by": self.resumed_by, "feature": self.feature, "count": self.count,
        }

    def acknowledgement(self) -> str | None:
        """One line for the history and the report: who acknowledged, when, cause, action."""
        if self.acked_at is None:
            return None
        said = [f"cause: {self.ack_cause}" if self.ack_cause else None,
                f"action: {self.ack_action}" if self.ack_action else None,
                f"note: {self.note}" if self.note else None]
        text = (f"alarm {self.id} {self.kind}" + (f" (part {self.part})" if self.part else "")
                + (f" [{self.feature}]" if self.feature and self.feature != MAIN else "")
                + f": acknowledged {self.acked_at} by {self.acked_by or 'unknown'}")
        text += "".join(f"; {s}" for s in said if s)
        if self.resumed_at is not None:
            text += f"; resumed {self.resumed_at} by {self.resumed_by or 'unknown'}"
        return text


_DECISION_COLS = (
    "id, part, seq, reading_id, measured, error, applied, compensation_next, offset_next, action,"
    " reason, law_state, in_force, oot_run, drop_status, program, program_sha256, feature"
)
_ALARM_COLS = ("id, kind, part, message, stops, raised_at, cleared_at, acked_at, resumed_at, note,"
               " acked_by, ack_cause, ack_action, resumed_by, feature, times")


def _of(feature: str | None, column: str = "feature") -> tuple[str, tuple[str, ...]]:
    """An SQL condition (starting with AND) for rows of `feature`; None: of every feature."""
    return ("", ()) if feature is None else (f" AND {column} = ?", (feature,))


def _of_any(features: Sequence[str] | None) -> tuple[str, tuple[str, ...]]:
    """An SQL condition (starting with AND) for rows of one of `features`; None: of every
    feature."""
    if features is None:
        return "", ()
    return f" AND feature IN ({', '.join('?' * len(features))})", tuple(features)


def _decision(row: tuple[Any, ...]) -> DecisionRow:
    values = dict(zip(_DECISION_COLS.replace(" ", "").split(","), row, strict=True))
    values["offset_next"] = Decimal(values["offset_next"])
    values["law_state"] = json.loads(values["law_state"])
    values["drop_status"] = DropStatus(values["drop_status"])
    return DecisionRow(final=values["seq"] is not None, **values)


def _alarm(row: tuple[Any, ...]) -> Alarm:
    values = list(row)
    values[4] = bool(values[4])
    return Alarm(*values)


def _number(value: float | Decimal) -> float | int:
    """A JSON number as a person writes it: 0.00155, not 0.0015500000000000002."""
    number = float(value)
    return int(number) if number == 0 else number


def _file_identity(path: Path) -> tuple[int, int, int] | None:
    """Device, inode and size; None if there is no such file."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size


class Store:
    """The state folder's database. One connection, used by one thread at a time."""

    def __init__(self, state_dir: str | Path, *, create: bool = True,
                 check: bool = False) -> None:
        self.state_dir = Path(state_dir)
        self.path = self.state_dir / DB_NAME
        if not create and not self.path.exists():
            raise BadInput("no ncpost state here (no ncpost.db): is this the --state folder "
                           "of `ncpost serve`?", source=self.state_dir)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        # Autocommit mode: transactions are explicit (BEGIN IMMEDIATE), never implicit.
        self.db = sqlite3.connect(self.path, isolation_level=None, timeout=10.0,
                                  check_same_thread=False)
        try:
            self.db.execute("PRAGMA journal_mode=WAL")
            self._opened = _file_identity(self.path)  # the file this connection writes to
            # FULL: a commit is on disk before the record leaves the inbox, even on power loss.
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.execute("PRAGMA foreign_keys=ON")
            if check:
                self._check_intact()
            self._migrate()
        except sqlite3.DatabaseError as exc:
            self.db.close()
            if _corrupt(exc):  # never a silent new store in its place
                raise BadInput(f"not a readable ncpost state database ({exc}): restore it "
                               "from a backup, or move it away to start a new state",
                               source=self.path) from None
            raise

    def _check_intact(self) -> None:
        """SQLite reads a damaged file happily until it meets a damaged page; `serve` looks at
        every page at start, not in the middle of a part (quick_check: 0.9 s for 100 000
        parts, a 48 MB file, on the 2-core test machine)."""
        problems = [row[0] for row in self.db.execute("PRAGMA quick_check(3)")]
        if problems != ["ok"]:
            raise sqlite3.DatabaseError("; ".join(problems))

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- schema ---------------------------------------------------------------------------
    @property
    def version(self) -> int:
        return int(self.db.execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self) -> None:
        with self.transaction():
            version = self.version
            if version > SCHEMA_VERSION:
                raise BadInput(f"state schema version {version} is newer than this ncpost "
                               f"understands ({SCHEMA_VERSION}): upgrade ncpost", source=self.path)
            for step in MIGRATIONS[version:]:
                code = re.sub(r"--[^\n]*", "", step)  # comments may hold ';'
                for statement in code.split(";"):
                    if statement.strip():
                        self.db.execute(statement)
            if version != SCHEMA_VERSION:
                self.db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """All or nothing; IMMEDIATE so a concurrent `ncpost alarm ack` waits, never interleaves."""
        self.db.execute("BEGIN IMMEDIATE")
        try:
            self._check_same_file()
            yield self.db
            self.db.execute("COMMIT")  # may fail too (disk full): then it is rolled back
            self._check_same_file()  # and what a checkpoint at this commit wrote
        except BaseException:
            if self.db.in_transaction:  # SQLite may have rolled back itself (SQLITE_FULL)
                with contextlib.suppress(sqlite3.Error):
                    self.db.execute("ROLLBACK")
            raise

    def _check_same_file(self) -> None:
        """The connection writes to the file it opened: one replaced, moved away or emptied
        under it (a backup restored, `cp` over it, `> ncpost.db`) would take every later
        write into a file nobody reads. State trouble instead, until a restart opens the
        file that is there now."""
        found = _file_identity(self.path)
        if self._opened is None:  # opened where no file could be seen: nothing to compare
            return
        if found is None or found[:2] != self._opened[:2]:
            why = "was replaced or removed"
        elif found[2] == 0 < self._opened[2]:
            why = "was emptied"
        else:
            self._opened = found  # grown by a checkpoint: never back to nothing
            return
        raise sqlite3.OperationalError(
            f"{self.path} {why} while the service had it open: restart the service to use "
            "the file that is there now")

    # --- meta -----------------------------------------------------------------------------
    def meta(self, key: str) -> Any:
        row = self.db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return json.loads(row[0]) if row else None

    def delete_meta(self, key: str) -> None:
        self.db.execute("DELETE FROM meta WHERE key=?", (key,))

    def set_meta(self, key: str, value: Any) -> None:
        self.db.execute("INSERT INTO meta(key, value) VALUES(?, ?) ON CONFLICT(key) DO UPDATE "
                        "SET value=excluded.value", (key, json.dumps(value, sort_keys=True)))

    # --- readings and decisions -----------------------------------------------------------
    def reading_status(self, sha256: str) -> ReadingStatus | None:
        row = self.db.execute("SELECT status FROM readings WHERE sha256=?", (sha256,)).fetchone()
        return ReadingStatus(row[0]) if row else None

    def add_reading(self, reading: Reading) -> int:
        """Inside a transaction. A reading stored as unconfirmed (a part number jump) gets
        its new status once the jump is confirmed; any other known reading is an error."""
        dim = None if reading.dimension is None else str(reading.dimension)
        row = self.db.execute(
            "INSERT INTO readings(record, sha256, part, dimension, unit, gauge, measured_at, raw,"
            " status, reason, received_at, feature) VALUES(?,?,?,?,?,?,?,?,?,?,?,?)"
            " ON CONFLICT(sha256) DO UPDATE SET status=excluded.status, reason=excluded.reason"
            " WHERE readings.status=? RETURNING id",
            (reading.record, reading.sha256, reading.part, dim, reading.unit, reading.gauge,
             reading.measured_at, reading.raw, reading.status, reading.reason, now(),
             reading.feature, ReadingStatus.UNCONFIRMED),
        ).fetchone()
        if row is None:
            raise sqlite3.IntegrityError(f"reading {reading.sha256} is stored already")
        return int(row[0])

    def unconfirmed(self, from_part: int, *, feature: str | None = None) -> list[Reading]:
        """Readings held back as part number jumps, from this part on, in part order."""
        where, args = _of(feature)
        rows = self.db.execute(
            "SELECT record, sha256, part, dimension, status, reason, unit, gauge, measured_at,"
            f" raw, feature FROM readings WHERE status=? AND part>=?{where} ORDER BY part, id",
            (ReadingStatus.UNCONFIRMED, from_part, *args)).fetchall()
        return [Reading(r[0], r[1], r[2], Decimal(r[3]), ReadingStatus(r[4]), *r[5:])
                for r in rows]

    def add_decision(self, reading_id: int, decision: NewDecision) -> int:
        """Inside a transaction; final decisions get the next sequence number."""
        seq = None
        if decision.final:
            seq = self.db.execute("SELECT COUNT(*) FROM decisions WHERE seq IS NOT NULL"
                                  ).fetchone()[0]
        d = decision
        cur = self.db.execute(
            "INSERT INTO decisions(part, seq, reading_id, measured, error, applied,"
            " compensation_next, offset_next, action, reason, law_state, in_force, oot_run,"
            " drop_status, decided_at, feature) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (d.part, seq, reading_id, d.measured, d.error, d.applied, d.compensation_next,
             str(d.offset_next), d.action, d.reason, json.dumps(d.law_state, sort_keys=True),
             d.in_force, d.oot_run, d.drop_status, now(), d.feature),
        )
        return int(cur.lastrowid)

    def latest_decision(self, *, final: bool = False, feature: str | None = None,
                        features: Sequence[str] | None = None) -> DecisionRow | None:
        """The newest decision (`final`: final decision), of `feature` or of one of
        `features` (None: of any)."""
        where, args = _of(feature) if features is None else _of_any(features)
        final_only = " AND seq IS NOT NULL" if final else ""
        row = self.db.execute(f"SELECT {_DECISION_COLS} FROM decisions WHERE 1{final_only}"
                              f"{where} ORDER BY id DESC LIMIT 1", args).fetchone()
        return _decision(row) if row else None

    def final_decisions_from(self, decision_id: int, *,
                             feature: str | None = None) -> list[DecisionRow]:
        """The final decisions with this id or a newer one, oldest first."""
        where, args = _of(feature)
        rows = self.db.execute(f"SELECT {_DECISION_COLS} FROM decisions WHERE seq IS NOT NULL "
                               f"AND id >= ?{where} ORDER BY id",
                               (decision_id, *args)).fetchall()
        return [_decision(r) for r in rows]

    def latest_dropped(self, *, features: Sequence[str] | None = None) -> DecisionRow | None:
        """The newest decision whose program went into the job folder (of one of `features`:
        those the program carries, when other features have outputs of their own)."""
        where, args = _of_any(features)
        row = self.db.execute(f"SELECT {_DECISION_COLS} FROM decisions WHERE drop_status=?"
                              f"{where} ORDER BY id DESC LIMIT 1",
                              (DropStatus.DROPPED, *args)).fetchone()
        return _decision(row) if row else None

    def latest_decision_id(self) -> int:
        return int(self.db.execute("SELECT COALESCE(MAX(id), 0) FROM decisions").fetchone()[0])

    def final_decisions(self, *, feature: str | None = None) -> list[DecisionRow]:
        """One per decided part (and feature), in order: what the part measured and was ground
        with; of `feature` only, if given."""
        where, args = _of(feature)
        rows = self.db.execute(f"SELECT {_DECISION_COLS} FROM decisions WHERE seq IS NOT NULL"
                               f"{where} ORDER BY seq", args).fetchall()
        return [_decision(r) for r in rows]

    def decided_features(self) -> list[str]:
        """The features with a decision, in the order of their first one."""
        rows = self.db.execute("SELECT feature FROM decisions GROUP BY feature ORDER BY MIN(id)")
        return [row[0] for row in rows]

    def remeasured(self, *, feature: str | None = None) -> list[tuple[int, float]]:
        """(part, first reading) of every part the law asked to measure again, in order."""
        where, args = _of(feature)
        rows = self.db.execute("SELECT part, measured FROM decisions WHERE seq IS NULL AND "
                               f"action = 'remeasure'{where} ORDER BY id", args).fetchall()
        return [(int(part), float(measured)) for part, measured in rows]

    def final_decision_up_to(self, part: int, *,
                             feature: str | None = None) -> DecisionRow | None:
        """The newest final decision on a part no later than `part`.

        Final decisions come in part order, so walking the seq index backwards finds it within
        a few rows (the queue, and parts without a decision).
        """
        where, args = _of(feature)
        row = self.db.execute(f"SELECT {_DECISION_COLS} FROM decisions WHERE seq IS NOT NULL "
                              f"AND part <= ?{where} ORDER BY seq DESC LIMIT 1",
                              (part, *args)).fetchone()
        return _decision(row) if row else None

    def reading_reasons(self, first: int, last: int, *,
                        feature: str | None = None) -> dict[int, str]:
        """What became of the readings of parts `first`..`last`: "<status>: <reason>" of each
        part's newest stored reading; parts with none are left out. Of `feature`: its readings
        and those of no feature (a bad record may have been its reading)."""
        where = "" if feature is None else " AND (feature = ? OR feature IS NULL)"
        args = () if feature is None else (feature,)
        rows = self.db.execute("SELECT part, status, reason FROM readings WHERE part BETWEEN ? "
                               f"AND ?{where} ORDER BY id", (first, last, *args)).fetchall()
        return {part: f"{status}: {reason}" if reason else status for part, status, reason in rows}

    def last_part(self, *, feature: str | None = None) -> int | None:
        """The highest part any stored reading has, whatever became of it; neither a bad
        record's part (one that was not a record, dropped by hand) nor a jump not confirmed counts
        (else one bad part number would move the gauge's count)."""
        where, args = _of(feature)
        row = self.db.execute(f"SELECT MAX(part) FROM readings WHERE status NOT IN (?, ?){where}",
                              (ReadingStatus.BAD, ReadingStatus.UNCONFIRMED, *args)).fetchone()
        return row[0] if row else None

    def unnumbered_bad_since(self, reading_id: int) -> int:
        """Bad records stored after that reading whose part could not be read."""
        return int(self.db.execute("SELECT COUNT(*) FROM readings WHERE id > ? AND "
                                   "status = 'bad' AND part IS NULL", (reading_id,)).fetchone()[0])

    def decided(self, part: int, *, feature: str | None = None) -> bool:
        """A final decision exists for this part (of `feature`; None: of any feature)."""
        where, args = _of(feature)
        return self.db.execute(f"SELECT 1 FROM decisions WHERE part=? AND seq IS NOT NULL{where}",
                               (part, *args)).fetchone() is not None

    def first_reading(self, decision: DecisionRow) -> Decimal:
        row = self.db.execute("SELECT dimension FROM readings WHERE id=?",
                              (decision.reading_id,)).fetchone()
        return Decimal(row[0])

    def set_drop(self, decision_id: int, status: DropStatus, *, program: str | None = None,
                 sha256: str | None = None, in_force: float | None = None) -> None:
        """Inside a transaction: the outcome of dropping a decision's program."""
        self.db.execute(
            "UPDATE decisions SET drop_status=?, program=COALESCE(?, program),"
            " program_sha256=COALESCE(?, program_sha256), in_force=COALESCE(?, in_force),"
            " dropped_at=CASE WHEN ?='dropped' THEN ? ELSE dropped_at END WHERE id=?",
            (status, program, sha256, in_force, status, now(), decision_id),
        )

    def set_in_force(self, decision_id: int, in_force: float) -> None:
        """Inside a transaction: a program carrying this decision's compensation is in force
        (with features, another feature's program carries it too)."""
        self.db.execute("UPDATE decisions SET in_force=? WHERE id=?", (in_force, decision_id))

    def supersede_pending(self, before_id: int, *,
                          features: Sequence[str] | None = None) -> None:
        """Older programs never dropped are not dropped later: only the newest decision counts
        (of one of `features`, if given: an output of its own supersedes only its feature's)."""
        where, args = _of_any(features)
        self.db.execute("UPDATE decisions SET drop_status=? WHERE id<? AND drop_status IN (?, ?)"
                        f"{where}", (DropStatus.SUPERSEDED, before_id, DropStatus.PENDING,
                                     DropStatus.REFUSED, *args))

    def history(self) -> list[dict[str, Any]]:
        """docs/interface.md 3.7: one object per decision, oldest first."""
        return [obj for _, _, obj in self.history_after(0)]

    def history_after(self, after_id: int, limit: int = -1
                      ) -> list[tuple[int, str, dict[str, Any]]]:
        """(id, drop_status, history object) of the decisions after `after_id`, oldest first:
        what the plant outputs publish, from a cursor."""
        rows = self.db.execute(
            "SELECT id, drop_status, part, feature, measured, action, compensation_next,"
            " offset_next, program, program_sha256, reason FROM decisions WHERE id > ?"
            " ORDER BY id LIMIT ?", (after_id, limit)).fetchall()
        return [
            (row_id, drop,
             {"part": part, "feature": feature, "measured": measured, "action": action,
              "compensation_next": _number(com), "offset_next": _number(Decimal(offset)),
              "program": program, "program_sha256": sha, "reason": reason})
            for row_id, drop, part, feature, measured, action, com, offset, program, sha, reason
            in rows
        ]

    def readings(self) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT record, part, feature, dimension, status, reason FROM "
                              "readings ORDER BY id")
        names = [c[0] for c in cur.description]
        return [dict(zip(names, row, strict=True)) for row in cur.fetchall()]

    # --- process events -------------------------------------------------------------------
    def event_known(self, sha256: str, feature: str) -> bool:
        """This event record was told to this feature's law already."""
        found = self.db.execute("SELECT 1 FROM events WHERE sha256=? AND feature=?",
                                (sha256, feature)).fetchone()
        return found is not None

    def add_event(self, event: NewEvent) -> int:
        """Inside a transaction."""
        after = self.latest_decision()
        e = event
        cur = self.db.execute(
            "INSERT INTO events(record, sha256, kind, part, feature, at, after_decision,"
            " compensation_next, law_state, program, program_sha256, received_at)"
            " VALUES(?,?,?,?,?,?,?,?,?,?,?,?)",
            (e.record, e.sha256, e.kind, e.part, e.feature, e.at,
             None if after is None else after.id, e.compensation_next,
             json.dumps(e.law_state, sort_keys=True), e.program, e.program_sha256, now()))
        return int(cur.lastrowid)

    def events(self) -> list[dict[str, Any]]:
        """Every process event, in the order applied."""
        cur = self.db.execute("SELECT id, record, kind, part, feature, at, after_decision,"
                              " compensation_next, program, received_at FROM events ORDER BY id")
        names = [c[0] for c in cur.description]
        return [dict(zip(names, row, strict=True)) for row in cur.fetchall()]

    def latest_event(self, *, feature: str | None = None) -> dict[str, Any] | None:
        """The newest event with the law state after it (`law_state` parsed); of `feature`,
        if given."""
        where, args = _of(feature)
        row = self.db.execute("SELECT id, part, after_decision, compensation_next, law_state,"
                              f" program FROM events WHERE 1{where} ORDER BY id DESC LIMIT 1",
                              args).fetchone()
        if row is None:
            return None
        keys = ("id", "part", "after_decision", "compensation_next", "law_state", "program")
        found = dict(zip(keys, row, strict=True))
        found["law_state"] = json.loads(found["law_state"])
        return found

    def dropped_event_since(self, decision_id: int | None, part: int, *,
                            feature: str | None = None) -> float | None:
        """The compensation of the newest program dropped for an event after decision
        `decision_id` (None: before any) and before part `part` was ground, if any (of
        `feature`, if given)."""
        found = self.dropped_event_row(decision_id, part, feature=feature)
        return None if found is None else found[1]

    def dropped_event_row(self, decision_id: int | None, part: int, *,
                          feature: str | None = None) -> tuple[int, float] | None:
        """(part, compensation) of that newest program dropped for an event (see
        `dropped_event_since`)."""
        where, args = _of(feature)
        row = self.db.execute(
            "SELECT part, compensation_next FROM events WHERE program IS NOT NULL AND part<=? AND "
            f"COALESCE(after_decision, 0)>=?{where} ORDER BY id DESC LIMIT 1",
            (part, decision_id or 0, *args)).fetchone()
        return None if row is None else (int(row[0]), float(row[1]))

    # --- alarms ---------------------------------------------------------------------------
    def add_alarm(self, alarm: NewAlarm) -> int:
        """Inside a transaction."""
        cur = self.db.execute(
            "INSERT INTO alarms(kind, part, message, stops, raised_at, feature)"
            " VALUES(?,?,?,?,?,?)",
            (alarm.kind, alarm.part, alarm.message, int(alarm.stops), now(), alarm.feature))
        alarm_id = int(cur.lastrowid)
        self._alarm_input(alarm_id, 1, alarm.part, alarm.message)
        return alarm_id

    def _alarm_input(self, alarm_id: int, times: int, part: int | None, message: str) -> None:
        self.db.execute("INSERT INTO alarm_inputs(alarm_id, times, part, message, at)"
                        " VALUES(?,?,?,?,?)", (alarm_id, times, part, message, now()))

    def repeat_alarm(self, alarm_id: int, message: str, part: int | None = None) -> int:
        """Inside a transaction: one more input (of `part`) of an open alarm's run, `message`
        the latest's text; returns how many the run has now."""
        self.db.execute("UPDATE alarms SET times = times + 1, message = ? WHERE id = ?",
                        (message, alarm_id))
        times = int(self.db.execute("SELECT times FROM alarms WHERE id = ?",
                                    (alarm_id,)).fetchone()[0])
        self._alarm_input(alarm_id, times, part, message)
        return times

    def alarms(self, *, open_only: bool = False) -> list[Alarm]:
        rows = self.db.execute(f"SELECT {_ALARM_COLS} FROM alarms ORDER BY id").fetchall()
        found = [_alarm(r) for r in rows]
        return [a for a in found if a.open] if open_only else found

    def uncleared(self, kind: str, *, feature: str | None = None) -> Alarm | None:
        """The alarm of this kind (of `feature`, if given) whose condition still stands."""
        where, args = _of(feature)
        row = self.db.execute(f"SELECT {_ALARM_COLS} FROM alarms WHERE kind=? AND cleared_at "
                              f"IS NULL AND acked_at IS NULL{where} ORDER BY id DESC LIMIT 1",
                              (kind, *args)).fetchone()
        return _alarm(row) if row else None

    def clear(self, kind: str, *, feature: str | None = None) -> list[int]:
        """Inside a transaction: the condition behind alarms of this kind went away (given a
        feature: its alarms and the machine's, never another feature's)."""
        where = "" if feature is None else " AND (feature = ? OR feature IS NULL)"
        args = () if feature is None else (feature,)
        ids = [r[0] for r in self.db.execute(
            f"SELECT id FROM alarms WHERE kind=? AND cleared_at IS NULL{where}", (kind, *args))]
        self.db.executemany("UPDATE alarms SET cleared_at=? WHERE id=?",
                            [(now(), i) for i in ids])
        return ids

    def holding(self, *, feature: str | None = None) -> list[Alarm]:
        """The alarms that hold compensation; of `feature`: its own and the machine's (an
        alarm of no feature holds every feature), never another feature's."""
        return [a for a in self.alarms(open_only=True) if a.holding
                and (feature is None or a.feature in (None, feature))]

    def ack(self, ids: list[int] | None, note: str | None = None, *, by: str | None = None,
            cause: str | None = None, action: str | None = None) -> list[Alarm]:
        """Acknowledge the given alarms (None: all unacknowledged ones); returns those acked.

        `by`, `cause` and `action` are stored with it: who, what they found, what they did."""
        with self.transaction():
            pending = [a for a in self.alarms() if a.acked_at is None]
            if ids is not None:
                known = {a.id for a in self.alarms()}
                missing = sorted(set(ids) - known)
                if missing:
                    raise BadInput(f"no alarm with id {missing[0]}", source=self.path)
                pending = [a for a in pending if a.id in ids]
            stamp = now()
            for alarm in pending:
                self.db.execute("UPDATE alarms SET acked_at=?, note=COALESCE(?, note), acked_by=?,"
                                " ack_cause=?, ack_action=? WHERE id=?",
                                (stamp, note, by, cause, action, alarm.id))
        return pending

    def release(self, kind: str, note: str | None = None) -> list[Alarm]:
        """Inside a transaction: every open alarm of this kind is cleared, acknowledged and, if
        it holds, released (the operator's own command for it ran)."""
        found = [a for a in self.alarms(open_only=True) if a.kind == kind]
        stamp = now()
        for alarm in found:
            self.db.execute(
                "UPDATE alarms SET resumed_at=CASE WHEN stops THEN ? END, acked_at=COALESCE("
                "acked_at, ?), cleared_at=COALESCE(cleared_at, ?), note=COALESCE(?, note) "
                "WHERE id=?", (stamp, stamp, stamp, note, alarm.id))
        return found

    def resume(self, note: str | None = None, *, by: str | None = None,
               keep: tuple[str, ...] = ()) -> list[Alarm]:
        """Resume compensating: acknowledge and release every alarm that holds it, but those
        of the kinds in `keep` (they need their own command)."""
        with self.transaction():
            held = [a for a in self.holding() if a.kind not in keep]
            stamp = now()
            for alarm in held:
                self.db.execute(
                    "UPDATE alarms SET resumed_at=?, resumed_by=?, acked_at=COALESCE(acked_at, ?),"
                    " acked_by=CASE WHEN acked_at IS NULL THEN ? ELSE acked_by END,"
                    " note=COALESCE(?, note) WHERE id=?",
                    (stamp, by, stamp, by, note, alarm.id))
        return held

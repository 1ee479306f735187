"""The page's view of the store: its own connection, polled, never a writer.

The service commits to SQLite; this connection sees each commit as a new `PRAGMA data_version`
(a cheap read, every ~150 ms) and then reads what changed since a cursor: the highest reading
and decision ids the page already has. The cursor is the SSE event id, so a browser that
reconnects after a restart says where it stopped and gets exactly the parts it missed.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ncpost.laws import make_law
from ncpost.loop.store import Store
from ncpost.profile import Profile
from ncpost.web.projection import (
    MAIN,
    DecisionIn,
    FeatureSpec,
    HoldingAlarm,
    Point,
    ReadingIn,
    Status,
    points_of,
    status_of,
)


@dataclass(frozen=True, order=True)
class Cursor:
    reading: int = 0
    decision: int = 0

    def __str__(self) -> str:
        return f"{self.reading}.{self.decision}"

    @classmethod
    def parse(cls, text: str | None) -> Cursor | None:
        """The browser's Last-Event-ID; None when absent or not ours."""
        if not text:
            return None
        reading, sep, decision = text.strip().partition(".")
        if not sep or not reading.isdigit() or not decision.isdigit():
            return None
        return cls(int(reading), int(decision))

    def covers(self, other: Cursor) -> bool:
        return self.reading >= other.reading and self.decision >= other.decision


def feature_specs(profile: Profile) -> list[FeatureSpec]:
    """The features the page shows, first the profile's first. One place to teach [[feature]]."""
    features = getattr(profile, "features", None) or []
    # the band the law really holds in (robust's own dead_band, not the profile's e_lim)
    specs = [FeatureSpec(f.name, f.desired, f.tolerance,
                         make_law(profile.for_feature(f.name)).dead_band()) for f in features]
    return specs or [FeatureSpec(MAIN, profile.process.desired, profile.process.tolerance,
                                 make_law(profile).dead_band())]


class StoreFeed:
    """Thread-safe reads of one state folder for the page (a lock around one connection)."""

    def __init__(self, state_dir: Path, profile: Profile) -> None:
        self.state_dir = Path(state_dir)
        self.profile = profile
        self.features = feature_specs(profile)
        self.store = Store(self.state_dir)  # creates and migrates, as `serve` would
        self._lock = threading.Lock()
        self._feature_sql = {table: self._feature_column(table)
                             for table in ("readings", "decisions")}

    def close(self) -> None:
        with self._lock:
            self.store.close()

    @contextlib.contextmanager
    def _snapshot(self) -> Iterator[sqlite3.Connection]:
        """Under the lock, in one read transaction: every query sees the same commit."""
        with self._lock:
            self.store.db.execute("BEGIN DEFERRED")
            try:
                yield self.store.db
            finally:
                self.store.db.execute("COMMIT")

    def _feature_column(self, table: str) -> str:
        """Rows carry their feature once the store has a column for it; before, all are main."""
        columns = {row[1] for row in self.store.db.execute(f"PRAGMA table_info({table})")}
        return f"COALESCE({table}.feature, '{self.features[0].name}')" if "feature" in columns \
            else f"'{self.features[0].name}'"

    # --- change detection -------------------------------------------------------------------
    def version(self) -> int:
        """Changes whenever another connection commits (the service, an acknowledgement)."""
        with self._lock:
            return int(self.store.db.execute("PRAGMA data_version").fetchone()[0])

    def cursor(self) -> Cursor:
        with self._lock:
            return self._cursor()

    def _cursor(self) -> Cursor:
        db = self.store.db
        reading = db.execute("SELECT COALESCE(MAX(id), 0) FROM readings").fetchone()[0]
        decision = db.execute("SELECT COALESCE(MAX(id), 0) FROM decisions").fetchone()[0]
        return Cursor(int(reading), int(decision))

    # --- what the page shows ----------------------------------------------------------------
    def points_since(self, cursor: Cursor | None) -> tuple[list[Point], Cursor]:
        """The parts touched after `cursor` (None: the chart's window), and the new cursor."""
        with self._snapshot() as db:
            now = self._cursor()
            if cursor is None:
                first = db.execute("SELECT COALESCE(MAX(part), 0) FROM readings").fetchone()[0]
                parts = [p for (p,) in db.execute(
                    "SELECT DISTINCT part FROM readings WHERE part > ? ORDER BY part",
                    (int(first) - self.profile.web.chart_parts,))]
            else:
                parts = [p for (p,) in db.execute(
                    "SELECT part FROM readings WHERE id > ? AND id <= ? AND part IS NOT NULL "
                    "UNION SELECT part FROM decisions WHERE id > ? AND id <= ? ORDER BY part",
                    (cursor.reading, now.reading, cursor.decision, now.decision))]
            readings, decisions = self._rows(parts, now)
        points = [p for f in self.features for p in points_of(f, readings, decisions)]
        return points, now

    def _rows(self, parts: Sequence[int], upto: Cursor
              ) -> tuple[list[ReadingIn], list[DecisionIn]]:
        if not parts:
            return [], []
        db = self.store.db
        marks = ",".join("?" * len(parts))
        readings = [ReadingIn(*row) for row in db.execute(
            f"SELECT id, part, {self._feature_sql['readings']}, CAST(dimension AS REAL), status,"
            f" reason, gauge, measured_at FROM readings WHERE part IN ({marks}) AND id <= ?"
            " ORDER BY id", (*parts, upto.reading))]
        decisions = [DecisionIn(row[0], row[1], row[2], row[3] is not None, *row[4:])
                     for row in db.execute(
            f"SELECT id, part, {self._feature_sql['decisions']}, seq, measured, applied,"
            " compensation_next, offset_next, action, reason, drop_status, program, decided_at"
            f" FROM decisions WHERE part IN ({marks}) AND id <= ? ORDER BY id",
            (*parts, upto.decision))]
        return readings, decisions

    def statuses(self) -> list[Status]:
        with self._snapshot():
            found = []
            for feature in self.features:
                # its own alarms and the machine's hold it, never another feature's
                holding = [HoldingAlarm(a.id, a.kind, a.message)
                           for a in self.store.holding(feature=feature.name)]
                where = f"seq IS NOT NULL AND {self._feature_sql['decisions']} = ?"
                recent = [m for (m,) in self.store.db.execute(
                    f"SELECT measured FROM decisions WHERE {where} ORDER BY seq DESC LIMIT ?",
                    (feature.name, self.profile.web.last_parts))][::-1]
                latest = self._latest(where, feature.name)
                gauge = self.store.db.execute(
                    f"SELECT gauge FROM readings WHERE gauge IS NOT NULL AND "
                    f"{self._feature_sql['readings']} = ? ORDER BY id DESC LIMIT 1",
                    (feature.name,)).fetchone()
                found.append(status_of(feature, recent, latest, holding,
                                       law=self._law(feature.name),
                                       gauge=gauge[0] if gauge else None))
            return found

    def _latest(self, where: str, feature: str) -> DecisionIn | None:
        row = self.store.db.execute(
            f"SELECT id, part, {self._feature_sql['decisions']}, seq, measured, applied,"
            " compensation_next, offset_next, action, reason, drop_status, program, decided_at"
            f" FROM decisions WHERE {where} ORDER BY seq DESC LIMIT 1", (feature,)).fetchone()
        return None if row is None else DecisionIn(row[0], row[1], row[2], True, *row[4:])

    def _law(self, feature: str) -> str:
        """The law the service really runs for `feature`: its stored law state's, else the
        profile's for it (each feature has its own law)."""
        configured = self.profile.for_feature(feature).law.name
        row = self.store.db.execute(
            f"SELECT law_state FROM decisions WHERE {self._feature_sql['decisions']} = ? "
            "ORDER BY id DESC LIMIT 1", (feature,)).fetchone()
        if row is not None:
            return str(json.loads(row[0]).get("law", configured))
        return configured

    def process_events(self) -> list[dict[str, Any]]:
        """Dressings, wheel changes, restarts, new batches within the chart's window, marked on
        the chart before the part they came before."""
        with self._snapshot() as db:
            last = db.execute("SELECT COALESCE(MAX(part), 0) FROM readings").fetchone()[0]
            found = self.store.events()
        first = int(last) - self.profile.web.chart_parts
        return [{"feature": e["feature"] or self.features[0].name, "part": e["part"],
                 "kind": e["kind"], "at": e["at"]} for e in found if e["part"] > first]

    def alarms(self, *, closed_shown: int | None = None) -> list[dict[str, Any]]:
        """Exactly `ncpost alarm list --all --json`; with `closed_shown`, every open alarm but
        only that many of the newest closed ones."""
        with self._lock:
            found = self.store.alarms()
        if closed_shown is not None:
            closed = {a.id for a in found if not a.open}
            kept = set(sorted(closed)[-closed_shown:]) if closed_shown else set()
            found = [a for a in found if a.open or a.id in kept]
        return [a.to_dict() for a in found]

    def history(self) -> list[dict[str, Any]]:
        """Exactly `ncpost history --json`."""
        with self._lock:
            return self.store.history()

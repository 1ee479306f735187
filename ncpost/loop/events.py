"""What the service loop emits: one frozen type per thing that happened, published to the sinks
(`ncpost.loop.sinks`) only after the transaction that made it true has committed.

Each event is one JSON log line: `LOG` is its `"event"` name, `fields()` the rest, in the
order the log has always written them (docs/service.md shows some of these lines).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

from ncpost.loop.store import NewAlarm, NewDecision


@dataclass(frozen=True)
class Event:
    """Base of the loop's events; a sink reads the typed fields, the log `fields()`."""

    LOG: ClassVar[str]

    def fields(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class DecisionMade(Event):
    """A decision committed (a re-measure request too: `row.final` is then False)."""

    LOG: ClassVar[str] = "decision"
    decision_id: int
    reading_id: int
    row: NewDecision
    feature: str = "main"

    def fields(self) -> dict[str, Any]:
        r = self.row
        return {"part": r.part, "measured": r.measured, "action": r.action,
                "applied": r.applied, "compensation_next": r.compensation_next,
                "offset_next": str(r.offset_next), "reason": r.reason}


@dataclass(frozen=True)
class AlarmRaised(Event):
    LOG: ClassVar[str] = "alarm"
    id: int
    kind: str
    part: int | None
    stops_compensation: bool
    message: str

    @classmethod
    def of(cls, alarm_id: int, alarm: NewAlarm) -> AlarmRaised:
        return cls(alarm_id, alarm.kind, alarm.part, alarm.stops, alarm.message)


@dataclass(frozen=True)
class AlarmCleared(Event):
    """The condition behind an alarm went away (the alarm stays until acknowledged)."""

    LOG: ClassVar[str] = "alarm_cleared"
    id: int
    kind: str


@dataclass(frozen=True)
class AlarmRepeated(Event):
    """One more input of an open alarm's run (another bad record, another rejected reading):
    the alarm counts it and says the latest."""

    LOG: ClassVar[str] = "alarm_repeated"
    id: int
    kind: str
    part: int | None
    count: int
    message: str


@dataclass(frozen=True)
class PartGap(Event):
    """Parts before `part` have no decision; `detail` says why, part by part."""

    LOG: ClassVar[str] = "part_gap"
    part: int
    after: int
    missing: int
    detail: str


@dataclass(frozen=True)
class ReadingNotApplied(Event):
    """Stored but not learned from: late, a second record for a decided part, a part jump."""

    LOG: ClassVar[str] = "record_not_applied"
    record: str
    part: int | None
    detail: str


@dataclass(frozen=True)
class ReadingRejected(Event):
    """Stored as rejected (by the listener, or implausible here): not learned from."""

    LOG: ClassVar[str] = "reading_rejected"
    record: str
    part: int | None
    reason: str


@dataclass(frozen=True)
class ProgramDropped(Event):
    """A program is in the job folder and its decision says so (committed)."""

    LOG: ClassVar[str] = "drop"
    part: int
    program: str
    sha256: str
    offset: str
    ms: float | None = None
    reset: bool = False  # the master without shift, after `ncpost state reset`

    def fields(self) -> dict[str, Any]:
        found = {"part": self.part, "program": self.program, "sha256": self.sha256,
                 "offset": self.offset}
        if self.ms is not None:
            found["ms"] = self.ms
        if self.reset:
            found["reset"] = True
        return found


@dataclass(frozen=True)
class DropFailed(Event):
    """A program could not be dropped; the decision waits in the store (retried)."""

    LOG: ClassVar[str] = "drop_failed"
    part: int
    kind: str
    detail: str
    retry_in: float


@dataclass(frozen=True)
class EventApplied(Event):
    """A process event (dressing, new wheel, ...) told to the law and stored."""

    LOG: ClassVar[str] = "event"
    kind: str
    part: int
    record: str
    action: str
    compensation_next: float
    program: str | None
    reason: str
    feature: str | None = None  # the feature whose law was told; None: the one of no features

    def fields(self) -> dict[str, Any]:
        found = super().fields()
        if self.feature is None:
            del found["feature"]
        return found

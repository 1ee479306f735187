"""A read-only view of one feature's history, what the decision core (ncpost.loop.decide) reads.

`StoreHistory` reads the service's store; `MemoryHistory` is the same in plain lists, with a
`commit` that stores an outcome as the service's transaction does, for tests that run the
core in-process, without files or threads.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from decimal import Decimal
from typing import TYPE_CHECKING, Any, Protocol

from ncpost.loop.statecheck import Baseline, baseline
from ncpost.loop.store import Alarm, DecisionRow, DropStatus, ReadingStatus, Store

if TYPE_CHECKING:
    from ncpost.loop.decide import EventPlan, Outcome

CONFIRMED_PART = "confirmed_part"  # meta key set by `ncpost state confirm-part`


class History(Protocol):
    """What the core may know of the past of one feature."""

    def latest_decision(self, *, final: bool = False) -> DecisionRow | None: ...
    def final_decision_up_to(self, part: int) -> DecisionRow | None: ...
    def decided(self, part: int) -> bool: ...
    def first_reading(self, decision: DecisionRow) -> Decimal: ...
    def reading_reasons(self, first: int, last: int) -> dict[int, str]: ...
    def unnumbered_bad_since(self, reading_id: int) -> int: ...
    def dropped_event_since(self, decision_id: int | None, part: int) -> float | None: ...
    def latest_event(self) -> dict[str, Any] | None: ...
    def holding(self) -> list[Alarm]: ...
    def baseline(self) -> Baseline | None: ...
    def confirmed_part(self) -> int | None: ...


class StoreHistory:
    """The store's history of one feature: its decisions, readings, events, holds."""

    def __init__(self, store: Store, feature: str = "main") -> None:
        self.store = store
        self.feature = feature

    def latest_decision(self, *, final: bool = False) -> DecisionRow | None:
        return self.store.latest_decision(final=final, feature=self.feature)

    def final_decision_up_to(self, part: int) -> DecisionRow | None:
        return self.store.final_decision_up_to(part, feature=self.feature)

    def decided(self, part: int) -> bool:
        return self.store.decided(part, feature=self.feature)

    def first_reading(self, decision: DecisionRow) -> Decimal:
        return self.store.first_reading(decision)

    def reading_reasons(self, first: int, last: int) -> dict[int, str]:
        return self.store.reading_reasons(first, last, feature=self.feature)

    def unnumbered_bad_since(self, reading_id: int) -> int:
        return self.store.unnumbered_bad_since(reading_id)

    def dropped_event_since(self, decision_id: int | None, part: int) -> float | None:
        return self.store.dropped_event_since(decision_id, part, feature=self.feature)

    def latest_event(self) -> dict[str, Any] | None:
        return self.store.latest_event(feature=self.feature)

    def holding(self) -> list[Alarm]:
        return self.store.holding(feature=self.feature)

    def baseline(self) -> Baseline | None:
        return baseline(self.store)

    def confirmed_part(self) -> int | None:
        return self.store.meta(CONFIRMED_PART)


@dataclass
class _Reading:
    id: int
    part: int | None
    dimension: Decimal | None
    status: ReadingStatus
    reason: str | None


@dataclass
class MemoryHistory:
    """A History in lists. `commit` stores an outcome the way `Service.commit` does, and, as a
    job folder that always takes the program, drops each final decision that is to be dropped."""

    readings: list[_Reading] = field(default_factory=list)
    decisions: list[DecisionRow] = field(default_factory=list)
    alarms: list[Alarm] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    base: Baseline | None = None
    confirmed: int | None = None

    # --- the History protocol ----------------------------------------------------------------
    def latest_decision(self, *, final: bool = False) -> DecisionRow | None:
        found = [d for d in self.decisions if d.final or not final]
        return found[-1] if found else None

    def final_decision_up_to(self, part: int) -> DecisionRow | None:
        found = [d for d in self.decisions if d.final and d.part <= part]
        return found[-1] if found else None

    def decided(self, part: int) -> bool:
        return any(d.final and d.part == part for d in self.decisions)

    def first_reading(self, decision: DecisionRow) -> Decimal:
        (reading,) = [r for r in self.readings if r.id == decision.reading_id]
        assert reading.dimension is not None
        return reading.dimension

    def reading_reasons(self, first: int, last: int) -> dict[int, str]:
        return {r.part: f"{r.status}: {r.reason}" if r.reason else r.status
                for r in self.readings if r.part is not None and first <= r.part <= last}

    def unnumbered_bad_since(self, reading_id: int) -> int:
        return sum(r.id > reading_id and r.status == ReadingStatus.BAD and r.part is None
                   for r in self.readings)

    def dropped_event_since(self, decision_id: int | None, part: int) -> float | None:
        found = [e for e in self.events if e["program"] is not None and e["part"] <= part
                 and (e["after_decision"] or 0) >= (decision_id or 0)]
        return found[-1]["compensation_next"] if found else None

    def latest_event(self) -> dict[str, Any] | None:
        return self.events[-1] if self.events else None

    def holding(self) -> list[Alarm]:
        return [a for a in self.alarms if a.open and a.holding]

    def baseline(self) -> Baseline | None:
        return self.base

    def confirmed_part(self) -> int | None:
        return self.confirmed

    # --- writes, for tests -------------------------------------------------------------------
    def commit(self, outcome: Outcome, part: int | None = None,
               dimension: Decimal | None = None) -> list[DecisionRow]:
        """Store `outcome` (a new reading of `part` unless it attaches to one); returns the
        decisions stored."""
        reading_id = outcome.attach_to
        if reading_id is None:
            assert outcome.status is not None
            reading_id = len(self.readings) + 1
            self.readings.append(_Reading(reading_id, part, dimension, outcome.status,
                                          outcome.reason))
        for kind in outcome.cleared:
            self.alarms = [replace(a, cleared_at="now") if a.kind == kind and a.cleared_at
                           is None else a for a in self.alarms]
        stored = []
        for row in outcome.rows:
            seq = sum(d.final for d in self.decisions) if row.final else None
            stored.append(DecisionRow(**vars(row), id=len(self.decisions) + 1, seq=seq,
                                      reading_id=reading_id))
            self.decisions.append(stored[-1])
        for alarm in outcome.raised:
            if not any(a.kind == alarm.kind and a.cleared_at is None and a.acked_at is None
                       for a in self.alarms):
                self.alarms.append(Alarm(len(self.alarms) + 1, alarm.kind, alarm.part,
                                         alarm.message, alarm.stops, "now", None, None, None,
                                         None))
        final = outcome.final
        if final is not None and stored[-1].drop_status == DropStatus.PENDING:
            self.decisions[-1] = replace(stored[-1], drop_status=DropStatus.DROPPED,
                                         in_force=final.compensation_next)
        return stored

    def add_event(self, plan: EventPlan) -> None:
        """A process event as the service stores it; its program dropped if it has one."""
        latest = self.latest_decision()
        self.events.append({"part": plan.part, "after_decision": latest.id if latest else None,
                            "compensation_next": plan.compensation_next,
                            "law_state": plan.law_state,
                            "program": None if plan.program_row is None else "dropped"})

    def resume(self) -> None:
        """`ncpost resume`: every holding alarm released."""
        self.alarms = [replace(a, resumed_at="now", acked_at=a.acked_at or "now")
                       if a.holding else a for a in self.alarms]

"""The decision core: law state + reading + a read-only view of history -> the outcome to commit.

No I/O, no clock, no store writes: everything the loop writes in its one transaction (the
reading's status, decision rows, alarms raised and cleared, events) comes back as a frozen
`Outcome`, and the loop commits it (`ncpost.loop.service.Service.commit`).

One `Decider` per feature: it gets that feature's law state and that feature's `History`
(ncpost.loop.history), so one feature's hold, gap or pending re-measure never touches another's.
A profile without [[feature]] tables has one, `main`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, replace
from decimal import Decimal
from typing import Any

from ncpost.laws import Decision, Law, Settings, dec, law_from_state
from ncpost.loop.alarms import AlarmKind
from ncpost.loop.events import Event, PartGap, ReadingNotApplied, ReadingRejected
from ncpost.loop.history import History
from ncpost.loop.store import Alarm, DecisionRow, DropStatus, NewAlarm, NewDecision, ReadingStatus
from ncpost.process_events import EventKind
from ncpost.profile import Profile

NO_READING = "no reading came"
GAP_LISTED = 5  # parts of a gap named one by one in the reason
# conditions that a final decision on a good reading shows to be gone
CLEARED_BY_A_DECISION = (AlarmKind.IMPLAUSIBLE, AlarmKind.FAULT, AlarmKind.BAD_RECORD,
                         AlarmKind.PART_MISSING, AlarmKind.PART_ORDER)


@dataclass(frozen=True)
class Policy:
    """What the core needs of the profile (and where the state is, for the messages)."""

    queue: int
    max_part_jump: int
    max_out_of_tolerance_in_row: int
    hold_on: frozenset[str]
    can_remeasure: bool  # a gauge port to ask for a second reading
    state: str  # the --state folder, as the operator's commands name it

    @classmethod
    def of(cls, profile: Profile, state: object, *, can_remeasure: bool) -> Policy:
        svc = profile.service
        return cls(profile.process.queue, svc.max_part_jump, svc.max_out_of_tolerance_in_row,
                   frozenset(svc.hold_on), can_remeasure, str(state))

    def alarm(self, kind: AlarmKind, message: str, part: int | None,
              feature: str | None = None) -> NewAlarm:
        """An alarm holds compensation when the profile says so (`service.hold_on`); of one
        feature (it holds that feature only), or of the machine (None: every feature)."""
        return NewAlarm(kind, message, part, kind in self.hold_on, feature)


@dataclass(frozen=True)
class Outcome:
    """What one input changes, to be committed all at once, in this order: the reading (or,
    with `attach_to`, the stored reading the rows belong to), the conditions `cleared`, the
    `rows`, the alarms `raised` (each unless one of its kind stands already)."""

    status: ReadingStatus | None  # of the new reading; None: no new reading (`attach_to`)
    reason: str | None = None
    rows: tuple[NewDecision, ...] = ()
    raised: tuple[NewAlarm, ...] = ()
    cleared: tuple[AlarmKind, ...] = ()
    events: tuple[Event, ...] = ()  # besides decisions and alarms, in log order, first
    remeasure: int | None = None  # once committed, ask the gauge to measure this part again
    attach_to: int | None = None  # a pending re-measure's reading, decided on at last

    @property
    def final(self) -> NewDecision | None:
        return self.rows[-1] if self.rows and self.rows[-1].final else None


@dataclass(frozen=True)
class EventPlan:
    """A process event told to the law: the law after it and, if the next compensation changed
    and nothing holds, the decision-like row whose program is to be dropped before commit."""

    part: int
    law_state: dict[str, Any]
    action: str
    compensation_next: float
    reason: str
    program_row: DecisionRow | None


@dataclass(frozen=True)
class Gap:
    """Parts with no decision before `part`: their readings were rejected or never came."""

    part: int
    after: int  # the last part decided before
    missing: int
    detail: str  # one line for the reason, the log and the operator
    unread: tuple[int, ...]  # of them, the first parts no reading at all was stored for


def event_program_row(last: DecisionRow, part: int, compensation: float,
                      queue: int, s: Settings) -> DecisionRow:
    """The decision-like row of a program dropped for a process event before `part`: the
    feature's newest final decision with the event's compensation, for the part it grinds,
    in X steps of the machine's settings `s`."""
    return replace(last, part=part - 1 - queue, compensation_next=compensation,
                   offset_next=s.offset_of(s.counts(compensation)))


def committed_law_state(history: History, configured: dict[str, Any]) -> dict[str, Any]:
    """The law as the history leaves it: after the newest event if that came after the newest
    decision, else after the baseline an operator set if it is newer, else after the newest
    decision; `configured` (the profile's fresh law) before anything."""
    latest = history.latest_decision()
    event = history.latest_event()
    if event is not None and (latest is None or (event["after_decision"] or 0) >= latest.id):
        return event["law_state"]
    base = history.baseline()
    if base is not None and base.covers(None if latest is None else latest.id):
        return base.law_state
    return latest.law_state if latest is not None else configured


def in_force(history: History, last: DecisionRow | None) -> float:
    """The compensation of the program in the job folder after decision `last`."""
    base = history.baseline()
    if base is not None and base.covers(None if last is None else last.id):
        return base.com
    return 0.0 if last is None else last.in_force


def applied_for(history: History, part: int, queue: int) -> float:
    """The compensation `part` was ground with: the program in the job folder after the newest
    decision on a part at least 1 + Q parts before it (Q parts wait between grinder and gauge,
    so the program dropped after part k grinds part k+1+Q on).

    By part number, not by the count of decisions: a part with no decision (its reading
    rejected or never come) dropped no program, so the one before it stayed in force. With no
    such gaps this is exactly what ncpost.sim.replay does.
    """
    earlier = history.final_decision_up_to(part - 1 - queue)
    since = history.dropped_event_since(None if earlier is None else earlier.id, part)
    if since is not None:  # an event's program replaced that decision's before `part`
        return since
    return in_force(history, earlier)


def release_command(holding: Iterable[Alarm]) -> str:
    """The command that releases these holding alarms."""
    if any(a.kind == AlarmKind.STATE_MISMATCH for a in holding):
        return "`ncpost state adopt` or `ncpost state reset`"
    return "`ncpost resume`"


class Decider:
    """The decisions of one feature. Every method is pure: it reads `history` and returns."""

    def __init__(self, policy: Policy, feature: str = "main") -> None:
        self.policy = policy
        self.feature = feature

    def _alarm(self, kind: AlarmKind, message: str, part: int | None) -> NewAlarm:
        return self.policy.alarm(kind, message, part, self.feature)

    # --- inputs that are not learned from --------------------------------------------------
    def bad(self, name: str, why: str, part: int | None) -> Outcome:
        """An inbox entry that is no measurement record."""
        alarm = self.policy.alarm(AlarmKind.BAD_RECORD, f"{name}: {why}", part)
        return Outcome(ReadingStatus.BAD, why, raised=(alarm,))

    def rejected(self, name: str, part: int | None, why: str) -> Outcome:
        """Rejected by the listener ("fault: ...") or implausible here ("implausible: ...")."""
        kind = AlarmKind.IMPLAUSIBLE if why.startswith("implausible") else AlarmKind.FAULT
        alarm = self._alarm(kind, f"part {part}: {why}", part)
        return Outcome(ReadingStatus.REJECTED, why, raised=(alarm,),
                       events=(ReadingRejected(name, part, why),))

    # --- a reading ---------------------------------------------------------------------------
    def pending_other(self, history: History, part: int) -> bool:
        """A re-measure of another part is pending: it is to be settled first."""
        pending = history.latest_decision()
        return pending is not None and not pending.final and pending.part != part

    def reading(self, history: History, law_state: dict[str, Any], name: str, part: int,
                dimension: Decimal) -> Outcome:
        """An accepted, plausible reading of `part` (recorded in a file called `name`)."""
        pending = history.latest_decision()
        if pending is not None and not pending.final and pending.part == part:
            return self._remeasured(history, law_state, dimension, pending)
        last = history.latest_decision(final=True)
        if last is not None and part <= last.part:
            return self._not_applied(history, name, part, last)
        if (last is not None and part - last.part > self.policy.max_part_jump
                and part != history.confirmed_part()):
            return self._jump(name, part, last)
        applied = applied_for(history, part, self.policy.queue)
        holding = history.holding()
        law = law_from_state(law_state)
        measured = float(dimension)
        if holding:
            return self._final(history, [self._hold(history, law, measured, part, applied,
                                                    last, holding)])
        first = law.update(measured, applied, part=part)
        if first.action != "remeasure":
            return self._final(history, [self._row(history, law, first, last, final=True)])
        first_row = self._row(history, law, first, last, final=False)
        if self.policy.can_remeasure:
            return Outcome(ReadingStatus.APPLIED, rows=(first_row,), remeasure=part)
        second = law.update(measured, applied, part=part, remeasured=True)
        second = replace(second, reason="no gauge port to ask for a re-measure: decided on the "
                         f"first reading; {second.reason}")
        return self._final(history, [first_row, self._row(history, law, second, last,
                                                          final=True)])

    def no_remeasure(self, history: History, law_state: dict[str, Any]) -> Outcome | None:
        """The pending re-measure never came: decided on the first reading, alarmed."""
        pending = history.latest_decision()
        if pending is None or pending.final:
            return None
        last = history.latest_decision(final=True)
        law = law_from_state(law_state)
        first = float(history.first_reading(pending))
        decision = law.update(first, pending.applied, part=pending.part, remeasured=True)
        why = "re-measure asked for but none came: decided on the first reading"
        decision = replace(decision, reason=f"{why}; {decision.reason}")
        alarm = self._alarm(AlarmKind.REMEASURE_FAILED, f"part {pending.part}: {why}",
                                  pending.part)
        outcome = self._final(history, [self._row(history, law, decision, last, final=True)],
                              status=None)
        return replace(outcome, attach_to=pending.reading_id, raised=(alarm, *outcome.raised))

    def _remeasured(self, history: History, law_state: dict[str, Any], dimension: Decimal,
                    pending: DecisionRow) -> Outcome:
        last = history.latest_decision(final=True)
        law = law_from_state(law_state)
        decision = law.update(float(dimension), pending.applied, part=pending.part,
                              remeasured=True)
        return self._final(history, [self._row(history, law, decision, last, final=True)],
                           status=ReadingStatus.REMEASURE)

    def _not_applied(self, history: History, name: str, part: int,
                     last: DecisionRow) -> Outcome:
        if not history.decided(part):
            detail = f"part {part} arrived after part {last.part}: stored, not applied"
        elif part < last.part:
            detail = (f"a second record for part {part}, after part {last.part} was decided: "
                      "stored, not applied")
        else:
            detail = ("a second record for a decided part (a re-measure after the decision): "
                      "stored, not applied")
        # Only the newest part is ever re-measured. Anything older is late, or the gauge's part
        # count went back, and then the loop would learn nothing any more: say so.
        alarms = (self._alarm(
            AlarmKind.PART_ORDER, f"{detail}; a late record, or the gauge's part count went "
            "back (its gauge-state.json behind this state)", part),) if part < last.part else ()
        return Outcome(ReadingStatus.NOT_APPLIED, detail, raised=alarms,
                       events=(ReadingNotApplied(name, part, detail),))

    def _jump(self, name: str, part: int, last: DecisionRow) -> Outcome:
        """Far beyond the last decided part: kept, alarmed, not learned until confirmed."""
        p = self.policy
        detail = (f"part {part} is {part - last.part} after the last decided part {last.part} "
                  f"(service.max_part_jump = {p.max_part_jump}): stored, not learned until "
                  f"`ncpost state confirm-part {part} --state {p.state}`")
        return Outcome(ReadingStatus.UNCONFIRMED, detail,
                       raised=(self._alarm(AlarmKind.PART_JUMP, detail, part),),
                       events=(ReadingNotApplied(name, part, detail),))

    # --- process events ----------------------------------------------------------------------
    def event(self, history: History, law_state: dict[str, Any], kind: EventKind,
              part: int | None) -> EventPlan:
        """A dressing, a new wheel, ...: before part `part` (None: the next one ground)."""
        queue = self.policy.queue
        last = history.latest_decision(final=True)
        part = part if part is not None else (last.part if last else 0) + 1 + queue
        law = law_from_state(law_state)
        outcome = law.event(kind, part)
        s = law.settings
        running = applied_for(history, part, queue)
        row = None
        if (last is not None and not history.holding()
                and s.counts(outcome.compensation_next) != s.counts(running)):
            row = event_program_row(last, part, outcome.compensation_next, queue, s)
        return EventPlan(part, law.state(), outcome.action, outcome.compensation_next,
                         outcome.reason, row)

    # --- decisions into rows -----------------------------------------------------------------
    def _row(self, history: History, law: Law, d: Decision, last: DecisionRow | None, *,
             final: bool) -> NewDecision:
        s = law.settings
        oot = 0
        if final:
            out = abs(dec(s.desired) - dec(d.measured)) >= dec(s.tolerance)
            oot = (last.oot_run + 1 if last else 1) if out else 0
        return NewDecision(
            part=d.part or 0, final=final, measured=d.measured, error=d.error,
            applied=d.applied, compensation_next=d.compensation_next,
            offset_next=s.offset_of(s.counts(d.compensation_next)), action=d.action,
            reason=d.reason, law_state=law.state(), in_force=in_force(history, last),
            oot_run=oot, drop_status=DropStatus.PENDING if final else DropStatus.NONE,
            feature=self.feature)

    def _hold(self, history: History, law: Law, measured: float, part: int, applied: float,
              last: DecisionRow | None, holding: list[Alarm]) -> NewDecision:
        s = law.settings
        ids = ", ".join(f"#{a.id} {a.kind}" for a in holding)
        d = Decision(measured, float(dec(s.desired) - dec(measured)), applied,
                     in_force(history, last), "hold", f"holding since alarm {ids}: not "
                     f"compensating until {release_command(holding)}", part)
        return replace(self._row(history, law, d, last, final=True), drop_status=DropStatus.HELD)

    def _final(self, history: History, rows: list[NewDecision],
               status: ReadingStatus | None = ReadingStatus.APPLIED) -> Outcome:
        """Rows ending in a final decision: the gap before its part told in its reason, and the
        alarms that decision raises and the conditions it clears."""
        final = rows[-1]
        gap = self.gap(history, final.part)
        events: tuple[Event, ...] = ()
        if gap is not None:  # the history says why the parts before have no decision
            rows = [*rows[:-1], replace(final, reason=f"{final.reason}; {gap.detail}")]
            events = (PartGap(gap.part, gap.after, gap.missing, gap.detail),)
        raised, cleared = self._decision_alarms(rows[-1], gap)
        return Outcome(status, rows=tuple(rows), raised=raised, cleared=cleared, events=events)

    def gap(self, history: History, part: int) -> Gap | None:
        """Parts between the last decided one and `part` that have no decision, and why.

        Parts before the first decision are not a gap: the state may start at any part.
        """
        last = history.latest_decision(final=True)
        if last is None or part <= last.part + 1:
            return None
        first, end = last.part + 1, part - 1
        why = history.reading_reasons(first, end)
        missing = range(first, end + 1)
        nothing = self._no_reading(history, last)
        listed = "; ".join(f"{p}: {why.get(p, nothing)}" for p in missing[:GAP_LISTED])
        more = f"; {len(missing) - GAP_LISTED} more" if len(missing) > GAP_LISTED else ""
        detail = (f"no decision for part {first} ({why.get(first, nothing)})" if first == end
                  else f"no decision for parts {first}-{end} ({listed}{more})")
        return Gap(part, last.part, len(missing), detail,
                   # bounded: a gap (a confirmed part number jump) may be 10**12 parts long
                   tuple(itertools.islice((p for p in missing if p not in why), GAP_LISTED)))

    @staticmethod
    def _no_reading(history: History, last: DecisionRow) -> str:
        """What to say of a part in a gap with no reading stored: a record too broken to say
        its part may have been its reading. Bad records are taken before good ones of the
        same batch, so the window starts at the part decided before `last`."""
        before = history.final_decision_up_to(last.part - 1)
        unreadable = history.unnumbered_bad_since(0 if before is None else before.reading_id)
        if not unreadable:
            return NO_READING
        since = "the start" if before is None else f"part {before.part}"
        return (f"no readable reading: {unreadable} unreadable record"
                f"{'s' if unreadable > 1 else ''} came since {since}")

    def _decision_alarms(self, final: NewDecision, gap: Gap | None
                         ) -> tuple[tuple[NewAlarm, ...], tuple[AlarmKind, ...]]:
        """Alarms raised and conditions cleared by the final decision."""
        p = self.policy
        raised = []
        cleared = list(CLEARED_BY_A_DECISION)
        if gap is not None and gap.unread:
            # a rejected reading raised its own alarm; a part with no reading at all has none
            raised.append(self._alarm(AlarmKind.PART_MISSING, f"{gap.detail}, seen at part "
                                  f"{gap.part}", gap.unread[0]))
        if final.action == "alarm":
            kind = AlarmKind.COM_LIMIT if AlarmKind.COM_LIMIT in final.reason else \
                AlarmKind.LAW_ALARM
            raised.append(self._alarm(kind, f"part {final.part}: {final.reason}", final.part))
        else:
            cleared += [AlarmKind.COM_LIMIT, AlarmKind.LAW_ALARM]
        n = p.max_out_of_tolerance_in_row
        if final.oot_run and final.oot_run % n == 0:
            raised.append(self._alarm(AlarmKind.OUT_OF_TOLERANCE, f"{final.oot_run} parts in a row "
                                  f"out of tolerance, the last one part {final.part}",
                                  final.part))
        elif final.oot_run == 0:
            cleared.append(AlarmKind.OUT_OF_TOLERANCE)
        return tuple(raised), tuple(cleared)

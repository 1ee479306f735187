"""`ncpost serve`: inbox record -> law -> program from the master -> job folder, exactly once.

Exactly once, whatever crashes, because of three rules:
1. a reading, the decision(s) it caused, the law's state after them and any alarm are committed
   in one SQLite transaction (`Service.transaction`), and a reading is known by the sha256 of
   its record file;
2. the program is a pure function of the committed decision and the master, so dropping it
   again after a crash writes the same bytes (ncpost.loop.drop);
3. a record leaves the inbox (into `<state>/archive/`) only after its decision is committed, so
   a record still in the inbox at start is either unknown (and simply applied) or known (and
   only archived).

The stages: the inbox is read (ncpost.loop.intake), each input decided by the pure core
(ncpost.loop.decide), the outcome committed here, and the events it made published to the
sinks (ncpost.loop.sinks: the log, the alarm files, the job folder's program, ...).
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ncpost.laws import Law, law_from_state, make_law, under_settings
from ncpost.loop.alarms import AlarmKind, clear_alarms, raise_alarm, sync_alarm_files
from ncpost.loop.archive import ARCHIVE, Archive
from ncpost.loop.config import ServiceConfig
from ncpost.loop.decide import Decider, Outcome, Policy, applied_for, committed_law_state
from ncpost.loop.drop import Body, drop_program, feature_rows
from ncpost.loop.event_intake import EventFile
from ncpost.loop.events import DecisionMade, Event, EventApplied
from ncpost.loop.guard import StateGuard
from ncpost.loop.history import CONFIRMED_PART, StoreHistory
from ncpost.loop.inbox import state_trouble
from ncpost.loop.intake import Intake, Item
from ncpost.loop.lock import ServeLock
from ncpost.loop.log import EventLog
from ncpost.loop.master import MasterRefused, MasterUnsettled, MasterWatch
from ncpost.loop.records import BadFile, Record
from ncpost.loop.sinks import AlarmFileSink, LogSink, Publisher, Sink
from ncpost.loop.startup import note_config, remove_temporaries, unexplained_program
from ncpost.loop.statecheck import adopt_refusal, fresh_state, record_mismatch
from ncpost.loop.store import NewEvent, Reading, ReadingStatus, Store
from ncpost.outputs.sinks import job_dropper

Remeasurer = Callable[[int, float], "Path | None"]


def default_sinks(log: EventLog) -> list[Sink]:
    """The outputs every service has, in the order they are told; the job folder's comes last
    of all. The alarm files first: once an event's log line is out, the files show it."""
    return [AlarmFileSink(), LogSink(log)]


# seconds the gauge port may be away before it is a gauge_link alarm
GAUGE_LINK_GRACE = 2.0

class Service:
    """Single-threaded decisions; the watcher and the gauge listener run in their own threads."""

    def __init__(self, config: ServiceConfig, log: EventLog,
                 remeasure: Remeasurer | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 outputs: Sequence[Sink] = (),
                 gauge_link: Callable[[], str | None] | None = None) -> None:
        self.config = config
        # the listener's port trouble (serve --port): a gauge_link alarm while it lasts
        self.gauge_link = gauge_link
        self._gauge_down: bool | None = None  # as last seen; None: not looked yet
        self._gauge_trouble_since: float | None = None  # by `clock`
        self.clock = clock  # for every retry: the state folder's, the sinks', the drop's
        self.profile = config.profile
        self.log = log
        self.remeasure = remeasure
        self.fresh = fresh_state(config.state)  # before anything creates it
        for folder in (config.inbox, config.inbox / "rejected", config.state / ARCHIVE):
            folder.mkdir(parents=True, exist_ok=True)
        self._lock_file = ServeLock(config.state, config.inbox)
        try:
            self.store = Store(config.state, check=True)  # a damaged file is named at start
            note_config(self.store, config, log)
        except BaseException:  # let go, for run_service to try again (a full disk at start)
            with contextlib.suppress(AttributeError, sqlite3.Error):
                self.store.close()
            self._lock_file.close()
            raise
        # one decision core and one history per feature; the first's for what has no feature
        policy = Policy.of(self.profile, config.state, can_remeasure=remeasure is not None)
        self.features = self.profile.feature_names
        self.histories = {name: StoreHistory(self.store, name) for name in self.features}
        self.deciders = {name: Decider(policy, name) for name in self.features}
        self.history = self.histories[self.features[0]]
        self.decider = self.deciders[self.features[0]]
        # the master as it may be used; its rewrite worked out once per content
        self.master = MasterWatch(config.master, self.profile.service.master_settle)
        self.archive = Archive(config.state, config.inbox, log)
        self.intake = Intake(config, log, clock)
        self.watcher = self.intake.watcher
        # the job folder's output: the rewritten program, or a feature's (ncpost.outputs)
        self.dropper = job_dropper(self.profile, config.jobs, self.master, self.store,
                                   self.transaction, log, clock)
        # `outputs`: more sinks (an offset file, ...), told after the log, before the drop
        self.publisher = Publisher([*default_sinks(log), *outputs, self.dropper], self.store,
                                   log, clock)
        self.guard = StateGuard(config.state, self.profile.service, self.store,
                                self.transaction, self.decider.policy.alarm, log, clock)
        # several features: part -> when (by `clock`) its first feature's reading was taken
        self._incomplete: dict[int, float] = {}
        self.stop_signal: str | None = None  # set by a signal handler, logged by the loop
        self._inbox_lost = False  # the inbox_unavailable alarm stands

    # --- the loop ---------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        c = self.config
        guarded = self.guard.run
        remove_temporaries(c, self.archive.folders(), self.log)
        guarded(self._check_state)
        guarded(sync_alarm_files, self.store)
        guarded(self.dropper.retry_due, force=True)
        guarded(self.dropper.check_master)  # before the first reading: plan, refusal
        self.watcher.start()
        self.log("start", pid=os.getpid(), inbox=str(c.inbox), jobs=str(c.jobs),
                 state=str(c.state), master=str(c.master), port=c.port,
                 law=self.law_state()["law"], observer=self.profile.service.observer)
        try:
            first = True
            while not stop.is_set():
                guarded(self._watch_inbox)
                guarded(self.process_ready, stop)
                guarded(self._check_gauge_link)
                if first and self.guard.blocked is None:  # a re-measure pending at the start
                    first = not guarded(self._settle_pending, ask=True)
                if self.guard.blocked is None:
                    guarded(self.publisher.retry_due)
                    guarded(self.dropper.retry_due)
                    guarded(self.dropper.drop_reset)
                    guarded(self._apply_confirmed)
                self.watcher.wait(self._tick())
        finally:
            if self.stop_signal:
                self.log("signal", signal=self.stop_signal)
            self.watcher.stop()
            self.log("stop", pid=os.getpid())
            self.close()

    def process_ready(self, stop: threading.Event | None = None) -> None:
        """Every ready input, in part order. No input stops the loop: an entry that fails is
        quarantined with a `bad_record` alarm; a state folder that cannot be written keeps
        every record in the inbox until it can (`state_unwritable`, retried with backoff)."""
        paths = self.intake.take()
        if self.guard.blocked is not None and (self.guard.waiting() or not self.guard.run(
                self.dropper.retry_due, force=True)):
            self.intake.defer(paths)
            return
        loaded = self.intake.load_all(paths)
        for index, item in enumerate(loaded):
            if stop is not None and stop.is_set():
                return  # the next start's scan finds the rest
            if not self.guard.run(self._handle_safely, item):
                self.intake.defer(later.path for later in loaded[index:])
                return
        if self.guard.blocked is not None:
            self.guard.run(self.guard.recovered)
        if self.profile.has_features and self.guard.blocked is None:
            self.guard.run(self._check_complete)

    def _check_complete(self) -> None:
        """A part is complete when every gauged feature has its reading; one still missing
        `service.feature_timeout` s after the part's first is alarmed (`part_missing`, of that
        feature), never guessed: its offset stays what it is."""
        timeout = self.profile.service.feature_timeout
        for part, since in sorted(self._incomplete.items()):
            have = {r[0] for r in self.store.db.execute(
                "SELECT DISTINCT feature FROM readings WHERE part = ?", (part,))}
            missing = [f for f in self.profile.gauge_order if f not in have]
            if not missing:
                del self._incomplete[part]
            elif self.clock() - since >= timeout:
                del self._incomplete[part]
                alarms = [self.deciders[f].policy.alarm(
                    AlarmKind.PART_MISSING, f"part {part}: no reading of feature {f} within "
                    f"{timeout:g} s of the part's first (service.feature_timeout); its offset "
                    "stays", part, f) for f in missing]
                self.transaction(lambda alarms=alarms: [e for a in alarms
                                                         for e in raise_alarm(self.store, a)])

    def _handle(self, item: Item) -> None:
        """One input: decided by the core, committed, archived; a re-measure asked for."""
        if isinstance(item, BadFile):
            self._bad(item)
            return
        if isinstance(item, EventFile):
            self._apply_event(item)
            return
        record = item
        known = self.store.reading_status(record.sha256)
        if known is not None:
            self.log("record_known", record=record.path.name, part=record.part, status=known,
                     detail="already stored: not applied again")
            self.archive.keep(record.path, known)
            return
        self.log("record", record=record.path.name, part=record.part,
                 dimension=None if record.dimension is None else str(record.dimension))
        feature = record.feature
        decider = self.deciders[feature]
        why = record.refusal(self.profile)
        if why is not None:
            self.commit(decider.rejected(record.path.name, record.part, why), record)
            return
        assert record.part is not None and record.dimension is not None
        if decider.pending_other(self.histories[feature], record.part):
            self._settle_pending(ask=False, feature=feature)
        self._decide(record)

    def _decide(self, record: Record) -> None:
        assert record.part is not None and record.dimension is not None
        feature = record.feature
        if self.profile.has_features:
            self._incomplete.setdefault(record.part, self.clock())
        outcome = self.deciders[feature].reading(
            self.histories[feature], self.law_state(feature), record.path.name, record.part,
            record.dimension)
        self.commit(outcome, record)
        if outcome.remeasure is not None:
            self._ask_remeasure(outcome.remeasure, feature)

    # --- the one transaction ------------------------------------------------------------------
    def transaction(self, body: Body) -> None:
        """Run `body`'s writes in one SQLite transaction; once it is committed, publish the
        events it returns to the sinks. Every write of the service goes through here."""
        with self.store.transaction():
            events = body()
        self.publisher.publish(events)

    def commit(self, outcome: Outcome, record: Record | BadFile | None = None) -> None:
        """An outcome of the core, all or nothing: the reading (from `record`, or the stored
        one it attaches to), the conditions cleared, the decisions, the alarms raised; then
        the record leaves the inbox."""
        def body() -> list[Event]:
            if outcome.attach_to is not None:
                reading_id = outcome.attach_to
            else:
                assert record is not None and outcome.status is not None
                reading_id = self.store.add_reading(_reading(record, outcome))
            feature = outcome.rows[0].feature if outcome.rows else None
            events: list[Event] = [*outcome.events,
                                   *clear_alarms(self.store, outcome.cleared, feature)]
            for row in outcome.rows:
                events.append(DecisionMade(self.store.add_decision(reading_id, row),
                                           reading_id, row, row.feature))
            for alarm in outcome.raised:
                events += raise_alarm(self.store, alarm)
            return events

        self.transaction(body)
        if isinstance(record, BadFile) and not record.whole:
            self.archive.quarantine(record.path)
        elif record is not None:
            assert outcome.status is not None
            self.archive.keep(record.path, outcome.status)

    # --- law state and pairing ----------------------------------------------------------------
    def law_state(self, feature: str | None = None) -> dict[str, Any]:
        """The law of `feature` (default: the first) as committed (a failed transaction
        changes nothing)."""
        name = feature or self.features[0]
        configured = make_law(self.profile.for_feature(name))
        return under_settings(committed_law_state(self.histories[name], configured.state()),
                              configured.settings)

    def law(self, feature: str | None = None) -> Law:
        """A fresh copy from the committed state."""
        return law_from_state(self.law_state(feature))

    def applied_for(self, part: int, feature: str | None = None) -> float:
        """The compensation `part` was ground with (ncpost.loop.decide.applied_for)."""
        return applied_for(self.histories[feature or self.features[0]], part,
                           self.profile.process.queue)

    # --- inputs besides readings --------------------------------------------------------------
    def _bad(self, bad: BadFile) -> None:
        known = self.store.reading_status(bad.sha256)
        name = bad.name
        if known is None:
            self.log("record_bad", record=name, part=bad.part, detail=bad.why)
            self.commit(self.decider.bad(name, bad.why, bad.part), bad)
        elif bad.whole:
            self.archive.keep(bad.path, ReadingStatus.BAD)
        else:
            self.archive.quarantine(bad.path)

    def _apply_event(self, item: EventFile) -> None:
        """Tell the law of each feature it concerns (naming none: every feature's, it happened
        to the machine), drop the changed program once, keep the event per feature in one
        transaction; then out of the inbox."""
        event = item.event
        concerned = [event.feature] if event.feature is not None else list(self.features)
        todo = [name for name in concerned if not self.store.event_known(item.sha256, name)]
        if not todo:
            self.log("event_known", record=item.path.name, detail="already applied")
            self.archive.keep(item.path, "event")
            return
        part = event.part if event.part is not None else self._next_part()
        plans = {name: self.deciders[name].event(self.histories[name], self.law_state(name),
                                                 event.kind, part) for name in todo}
        changed = [plan.program_row for plan in plans.values() if plan.program_row is not None]
        program = sha = None
        if changed:
            try:
                rows = feature_rows(self.store, self.profile, *changed) \
                    if self.profile.has_features else None
                program, sha = drop_program(self.profile, self.master.copy(self.profile),
                                            self.config.jobs, changed[0],
                                            changed[0].law_state["law"], rows)
            except (MasterRefused, MasterUnsettled, OSError) as exc:
                # the next decision drops the law's program as usual; nothing is lost
                self.log("event_drop_failed", part=max(p.part for p in plans.values()),
                         detail=str(exc))
        shown_feature = self.profile.has_features

        def body() -> list[Event]:
            applied: list[Event] = []
            for name, plan in plans.items():
                dropped = plan.program_row is not None and program is not None
                self.store.add_event(NewEvent(
                    item.path.name, item.sha256, event.kind.value, plan.part, name,
                    event.to_dict()["at"], plan.compensation_next, plan.law_state,
                    program if dropped else None, sha if dropped else None))
                applied.append(EventApplied(event.kind.value, plan.part, item.path.name,
                                            plan.action, plan.compensation_next,
                                            program if dropped else None, plan.reason,
                                            name if shown_feature else None))
            return applied

        self.transaction(body)
        self.archive.keep(item.path, "event")

    def _next_part(self) -> int:
        """The next part ground: after the newest part any feature has decided (an event of
        the machine comes before the same part for every feature)."""
        decided = [row.part for row in (self.store.latest_decision(final=True, feature=name)
                                        for name in self.features) if row is not None]
        return max(decided, default=0) + 1 + self.profile.process.queue

    def _apply_confirmed(self) -> None:
        """After `ncpost state confirm-part N`: decide the held readings from part N on."""
        part = self.store.meta(CONFIRMED_PART)
        if part is None:
            return
        for reading in self.store.unconfirmed(part):
            path = self.archive.unconfirmed / reading.record
            record = Record(path, reading.sha256, reading.part, reading.dimension, reading.unit,
                            reading.gauge, reading.measured_at, reading.raw, None,
                            reading.feature or self.features[0])
            self.log("record_confirmed", record=reading.record, part=reading.part)
            self._decide(record)
        with self.store.transaction():
            self.store.delete_meta(CONFIRMED_PART)

    # --- re-measures --------------------------------------------------------------------------
    def _ask_remeasure(self, part: int, feature: str | None = None) -> None:
        assert self.remeasure is not None
        timeout = self.profile.service.remeasure_timeout
        name = feature or self.features[0]
        if self.profile.has_features:  # the gauge reads that feature again
            self.log("remeasure_request", part=part, timeout=timeout, feature=name)
            path = self.remeasure(part, timeout, name)  # type: ignore[call-arg]
        else:
            self.log("remeasure_request", part=part, timeout=timeout)
            path = self.remeasure(part, timeout)
        if path is not None and path.exists():
            item = self.intake.load(path)
            if item is not None:
                self._handle(item)
                return
        self._settle_pending(ask=False, feature=name)

    def _settle_pending(self, *, ask: bool, feature: str | None = None) -> None:
        """A re-measure that never came: ask again (at start), or decide on the first reading
        (of `feature`; None: of every feature)."""
        for name in [feature] if feature is not None else self.features:
            pending = self.store.latest_decision(feature=name)
            if pending is None or pending.final:
                continue
            if ask and self.remeasure is not None:
                self._ask_remeasure(pending.part, name)
                continue
            outcome = self.deciders[name].no_remeasure(self.histories[name],
                                                       self.law_state(name))
            if outcome is not None:
                self.commit(outcome)

    def _watch_inbox(self) -> None:
        """An inbox deleted, replaced or moved away while served: alarm, make it again as at
        start (unless a file is in the way), watch it again and take what came meanwhile."""
        why = self.watcher.lost()
        if why is None and not self._inbox_lost:
            return
        inbox = self.config.inbox
        if why is not None and not self._inbox_lost:
            alarm = self.decider.policy.alarm(
                AlarmKind.INBOX_UNAVAILABLE, f"{inbox}: {why}: records put there are not seen "
                "until it is a folder again", None)
            self.transaction(lambda: list(raise_alarm(self.store, alarm)))
            self._inbox_lost = True
        try:
            for folder in (inbox, inbox / "rejected"):
                folder.mkdir(parents=True, exist_ok=True)
            self.watcher.rewatch()
        except OSError:  # a file in the way: alarmed, looked at again next turn
            return
        self.log("inbox_watched", inbox=str(inbox), after=why or "back")
        if self.watcher.lost() is None:
            self.transaction(lambda: list(clear_alarms(self.store, [AlarmKind.INBOX_UNAVAILABLE])))
            self._inbox_lost = False

    # --- start-up -----------------------------------------------------------------------------
    def _check_state(self) -> None:
        """A program of ours in the job folder that this state does not explain: hold. A
        compensation in force beyond the profile's com_limit (lowered since it was made):
        a com_limit alarm, holding, before the next part is decided."""
        self._check_com_limits()
        found = unexplained_program(self.config, self.store, self.fresh)
        if found is None:
            return
        program, alarm = found

        limits = {f.name: self.profile.for_feature(f.name).law.com_limit
                  for f in self.profile.features}

        def body() -> list[Event]:
            record_mismatch(self.store, program, make_law(self.profile).state(),
                            adopt_refusal(program, limits))
            return list(raise_alarm(self.store, alarm))

        self.transaction(body)

    def _check_gauge_link(self) -> None:
        """A `gauge_link` alarm while the listener cannot open its port or has lost it (it
        retries by itself); cleared once it is open again, and one standing from before when
        this service has no port to listen to."""
        trouble = self.gauge_link() if self.gauge_link is not None else None
        if trouble is None:
            self._gauge_trouble_since = None
            if self._gauge_down is not False:
                self.transaction(lambda: clear_alarms(self.store, [AlarmKind.GAUGE_LINK]))
                self._gauge_down = False
            return
        if self._gauge_trouble_since is None:
            self._gauge_trouble_since = self.clock()
        # a port that is not there yet for a moment (the gauge's link made just after serve
        # started, an adapter re-plugged) is no alarm; one that stays away is
        if self._gauge_down or self.clock() - self._gauge_trouble_since < GAUGE_LINK_GRACE:
            return
        alarm = self.decider.policy.alarm(
            AlarmKind.GAUGE_LINK, f"gauge port {trouble}: no readings come until it is back "
            "(retried)", None)
        self.transaction(lambda: list(raise_alarm(self.store, alarm)))
        self._gauge_down = True

    def _check_com_limits(self) -> None:
        alarms = []
        for name in self.features:
            law = self.law(name)
            s = law.settings
            if s.beyond_com_limit(s.counts(law.current)):
                decider = self.deciders[name]
                alarms.append(decider.policy.alarm(
                    AlarmKind.COM_LIMIT, f"the compensation in force {law.current:.6g} is "
                    f"beyond law.com_limit {s.com_limit} of the profile: holding; `ncpost state "
                    f"reset --state {self.config.state}` starts from 0", None, decider.feature))
        if alarms:
            self.transaction(lambda: [e for a in alarms for e in raise_alarm(self.store, a)])

    def close(self) -> None:
        self.store.close()
        self._lock_file.close()

    def _tick(self) -> float:
        """How long the loop may wait for the watcher: until the next retry that is due."""
        due = [t for t in (self.dropper.next_retry(), self.publisher.next_retry(),
                           self.guard.retry_at()) if t is not None]
        return max(0.01, min([0.5, *(t - self.clock() for t in due)]))

    # --- an input that fails -----------------------------------------------------------------
    def _handle_safely(self, item: Item) -> None:
        """`_handle`, but an input that makes it fail is quarantined, never retried forever;
        state trouble is raised on, for the loop to wait and retry."""
        try:
            self._handle(item)
        except Exception as exc:
            if state_trouble(exc) is not None:
                raise
            why = f"could not be applied: {type(exc).__name__}: {exc}"
            self.log("record_failed", record=item.name, detail=why)
            try:
                part = None if isinstance(item, EventFile) else item.part
                self._bad(BadFile(item.path, item.sha256, why, part, whole=False))
            except Exception as again:
                if state_trouble(again) is not None:
                    raise
                self.intake.give_up(item.path, again)  # not looked at again by this run


def _reading(record: Record | BadFile, outcome: Outcome) -> Reading:
    assert outcome.status is not None
    if isinstance(record, BadFile):
        return Reading(record.name, record.sha256, record.part, None, outcome.status,
                       outcome.reason)
    return record.reading(outcome.status, outcome.reason)


__all__ = ["Remeasurer", "Service", "default_sinks"]

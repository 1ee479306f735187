"""The job-folder output: the newest decision's program, rendered from the master, dropped
atomically, exactly once.

Exactly once across crashes because the program is a pure function of the committed decision
and the master (dropping it again writes the same bytes), and the store says where each
decision's program is (`DropStatus`): pending until it is in the job folder, then dropped. The
`Dropper` is a sink (ncpost.loop.sinks): a committed decision makes it drop; a drop that failed
(job folder not writable, master refused or still changing) stays pending in the store and is
retried with backoff until it is done or a newer decision supersedes it.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from decimal import Decimal
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_writer
from ncpost.gcode import ENCODING, ERRORS, header_comment, program_filename, rewrite_feature_lines
from ncpost.gcode.engine import rewrite_pieces  # what rewrite_file streams: multi-line runs
from ncpost.laws import dec, settings_from_profile
from ncpost.loop.alarms import AlarmKind, clear_alarms, raise_alarm
from ncpost.loop.decide import event_program_row
from ncpost.loop.events import DecisionMade, DropFailed, Event, ProgramDropped
from ncpost.loop.master import (
    MasterCopy,
    MasterRefused,
    MasterUnsettled,
    MasterWatch,
    program_features,
    refusal,
)
from ncpost.loop.sinks import Retry
from ncpost.loop.statecheck import baseline, set_reset_program
from ncpost.loop.store import DecisionRow, DropStatus, NewAlarm, Store
from ncpost.process_events import MAX_PART
from ncpost.profile import Profile

# cleared once a good master is in
MASTER_ALARMS = (AlarmKind.MASTER_REFUSED, AlarmKind.MASTER_CHANGING)
Body = Callable[[], list[Event]]  # the writes of one transaction; returns what they did
Transaction = Callable[[Body], None]  # runs a body in the loop's one transaction, publishes


def feature_rows(store: Store, profile: Profile, *decisions: DecisionRow
                 ) -> dict[str, DecisionRow | None]:
    """With features: each program feature's current decision, `decisions` for their own
    features (of each other one what its program carries now; None: none yet, offset 0)."""
    own = {row.feature: row for row in decisions}
    return {name: own[name] if name in own else current_row(store, profile, name)
            for name in program_features(profile)}


def current_row(store: Store, profile: Profile, feature: str) -> DecisionRow | None:
    """What the job folder's program carries for `feature`: its newest final decision, or the
    program a process event dropped since (a dressing's compensation stays in force when
    another feature's decision drops the next program)."""
    last = store.latest_decision(final=True, feature=feature)
    if last is None:
        return None
    since = store.dropped_event_row(last.id, MAX_PART, feature=feature)
    if since is None:
        return last
    part, compensation = since
    settings = settings_from_profile(profile.for_feature(feature))
    return event_program_row(last, part, compensation, profile.process.queue, settings)


def feature_program(profile: Profile, master: MasterCopy,
                    rows: Mapping[str, DecisionRow | None]) -> Iterator[bytes]:
    """A master with feature sections: each section's X by its feature's offset, one header
    line per feature (`... FEATURE=<name>`), streamed in chunks. Each line's PART is the part
    its feature's compensation is for (its decided part + 1 + queue; 1 for a feature not
    decided yet: its compensation 0 is the first part's), so a machine sees which features'
    decisions a program holds (and never takes one not decided yet for decided)."""
    headers, offsets = [], {}
    queue = profile.process.queue
    for name, row in rows.items():
        part = 1 if row is None else row.part + 1 + queue
        law = row.law_state["law"] if row is not None else profile.feature_named(name).law.name
        com = dec(row.compensation_next) if row is not None else Decimal(0)
        offsets[name] = row.offset_next if row is not None else Decimal(0)
        headers.append(header_comment(profile.nc.dialect, part, com, offsets[name], law, name))
    yield from _chunks(rewrite_feature_lines(master.text(), offsets, profile,
                                             source=str(master.path), headers=headers))


def _chunks(pieces: Iterator[str]) -> Iterator[bytes]:
    """Text pieces as byte chunks of about 64 KB."""
    pending: list[str] = []
    size = 0
    for piece in pieces:
        pending.append(piece)
        size += len(piece)
        if size >= 65536:
            yield "".join(pending).encode(ENCODING, ERRORS)
            pending, size = [], 0
    yield "".join(pending).encode(ENCODING, ERRORS)


def program_for(profile: Profile, master: MasterCopy, decision: DecisionRow,
                law_name: str, rows: Mapping[str, DecisionRow | None] | None = None
                ) -> Iterator[bytes]:
    """The next program's bytes, in chunks of about 64 KB: the master with X shifted, the
    header after its start. From the master's plan where there is one (the same bytes);
    always from the copy's bytes, never from the file again. With features, `rows` are every
    program feature's current decision (`feature_rows`)."""
    next_part = decision.part + 1 + profile.process.queue
    if profile.has_features:
        yield from feature_program(profile, master,
                                   rows if rows is not None else {decision.feature: decision})
        return
    header = header_comment(profile.nc.dialect, next_part, dec(decision.compensation_next),
                            decision.offset_next, law_name)
    plan = master.plan
    if plan is not None and plan.renders(decision.offset_next):
        yield plan.render(decision.offset_next, header)
        return
    yield from _chunks(rewrite_pieces(master.text(), decision.offset_next, profile,
                                      source=str(master.path), header=header))


def drop_program(profile: Profile, master: MasterCopy, jobs: Path, decision: DecisionRow,
                 law_name: str, rows: Mapping[str, DecisionRow | None] | None = None
                 ) -> tuple[str, str]:
    """Write the program atomically into the job folder; returns (name, sha256).

    Only if the master file still holds the bytes it was rendered from when the program is
    about to be published. MasterRefused when the rewriter refuses the master, MasterUnsettled
    when it changed meanwhile (the job folder is then untouched); OSError when the job folder
    is the problem.
    """
    name = program_filename(profile)
    digest = hashlib.sha256()
    try:
        with atomic_writer(jobs / name) as out:
            for chunk in program_for(profile, master, decision, law_name, rows):
                digest.update(chunk)
                out.write(chunk)
            if not master.unchanged():
                raise MasterUnsettled(f"{master.path}: the master changed while the program "
                                      "was rendered: not published",
                                      profile.service.master_settle)
    except BadInput as exc:
        raise MasterRefused(exc.one_line()) from None
    return name, digest.hexdigest()


class Dropper:
    """The job folder as a sink: each committed decision's program, retried until it is in."""

    name = "drop"

    def __init__(self, profile: Profile, jobs: Path, master: MasterWatch, store: Store,
                 transaction: Transaction, log: Callable[..., None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.profile = profile
        self.jobs = jobs
        self.master = master
        self.store = store
        self.transaction = transaction
        self.log = log
        self.clock = clock
        svc = profile.service
        self.retry = Retry(svc.drop_retry_min, svc.drop_retry_max)
        self._retry_at: float | None = None  # on `clock`: when to try the job folder again
        self._backoff = self.retry.first
        self._settling = False  # the master was still settling at the last look
        self._ready: str | None = None  # the sha256 of the master last said to be ready
        # the features whose decisions this program carries (None: every one); the others
        # have outputs of their own (ncpost.outputs.sinks)
        self.features: tuple[str, ...] | None = None

    def carries(self, feature: str) -> bool:
        return self.features is None or feature in self.features

    # --- the sink ------------------------------------------------------------------------------
    def handle(self, events: Sequence[Event], store: Store) -> None:
        if any(isinstance(e, DecisionMade) and self.carries(e.feature) for e in events):
            latest = store.latest_decision(features=self.features)
            if latest is not None and latest.drop_status == DropStatus.PENDING:
                self.drop(latest)

    def next_retry(self) -> float | None:
        return self._retry_at

    def retry_due(self, *, force: bool = False) -> None:
        """The newest decision's program, if it is not in the job folder yet (and it is time)."""
        if not force and (self._retry_at is None or self.clock() < self._retry_at):
            return
        self._retry_at = None
        latest = self.store.latest_decision(final=True, features=self.features)
        if latest is not None and latest.drop_status in (DropStatus.PENDING,
                                                         DropStatus.REFUSED):
            self.drop(latest)
        elif self._settling or any(self.store.uncleared(kind) for kind in MASTER_ALARMS):
            # no program waits, but the alarm clears (and `master_ready` is said) once the
            # master is good
            self.check_master()

    # --- one drop ------------------------------------------------------------------------------
    def _held(self) -> bool:
        """A state that does not match the job folder: its decisions are never dropped."""
        return any(a.kind == AlarmKind.STATE_MISMATCH for a in self.store.holding())

    def drop(self, decision: DecisionRow) -> None:
        if self._held():
            return
        started = time.monotonic()
        try:
            copy = self.master.copy(self.profile)
            rows = feature_rows(self.store, self.profile, decision) \
                if self.profile.has_features else None
            name, sha = drop_program(self.profile, copy, self.jobs, decision,
                                     decision.law_state["law"], rows)
        except MasterUnsettled as exc:
            self._failed(decision, DropStatus.PENDING, AlarmKind.MASTER_CHANGING, str(exc),
                         exc.wait)
            return
        except MasterRefused as exc:
            self._failed(decision, DropStatus.REFUSED, AlarmKind.MASTER_REFUSED, str(exc))
            return
        except OSError as exc:
            why = f"{self.jobs}: cannot write the program: {exc.strerror or exc}"
            self._failed(decision, DropStatus.PENDING, AlarmKind.JOBS_UNWRITABLE, why)
            return
        ms = round(1000 * (time.monotonic() - started), 2)

        def body() -> list[Event]:
            self.store.set_drop(decision.id, DropStatus.DROPPED, program=name, sha256=sha,
                                in_force=decision.compensation_next)
            for row in (rows or {}).values():  # the program carries every feature's offset
                if row is not None and row.id != decision.id:
                    self.store.set_in_force(row.id, row.compensation_next)
            self.store.supersede_pending(decision.id, features=self.features)
            return [*self._clear(*MASTER_ALARMS, AlarmKind.JOBS_UNWRITABLE),
                    ProgramDropped(decision.part, name, sha, str(decision.offset_next), ms)]

        self.transaction(body)
        self._settling = False
        self._say_ready(copy)
        self._retry_at = None
        self._backoff = self.retry.first

    def _failed(self, decision: DecisionRow, status: DropStatus, kind: AlarmKind, why: str,
                retry_in: float | None = None) -> None:
        # a master being copied: look again once it could be settled; otherwise back off
        wait = self._backoff if retry_in is None else retry_in

        def body() -> list[Event]:
            events = []
            if kind == AlarmKind.MASTER_REFUSED:
                events += self._clear(AlarmKind.MASTER_CHANGING)  # settled, but refused
            self.store.set_drop(decision.id, status)
            self.store.supersede_pending(decision.id, features=self.features)
            events += self._raise(kind, why, decision.part)
            shown_wait = round(wait, 3) if retry_in is not None else wait
            return [*events, DropFailed(decision.part, kind, why, shown_wait)]

        self.transaction(body)
        self._retry_at = self.clock() + wait
        if retry_in is None:
            self._backoff = self.retry.after(self._backoff)

    # --- the master and the reset's program ------------------------------------------------------
    def check_master(self) -> None:
        """A master that cannot be used alarms at start, not only at the first part; a good one
        clears the master alarms even when no program waits for it."""
        try:
            copy = self.master.copy(self.profile)
        except MasterUnsettled as exc:
            if not self._settling:
                self.log("master_settling", detail=str(exc))
            self._settling = True
            self._retry_at = self.clock() + exc.wait
            return
        except MasterRefused as exc:
            why: str | None = str(exc)
        else:
            why = refusal(self.profile, copy)
        self._settling = False
        if why is None:
            self._backoff = self.retry.first
            self.transaction(lambda: self._clear(*MASTER_ALARMS))
            self._say_ready(copy)
            return
        self.transaction(lambda: [*self._clear(AlarmKind.MASTER_CHANGING),  # settled, refused
                                  *self._raise(AlarmKind.MASTER_REFUSED, why, None)])
        self._retry_at = self.clock() + self._backoff
        self._backoff = self.retry.after(self._backoff)

    def _say_ready(self, copy: MasterCopy) -> None:
        """`master_ready`, once per master content: complete, settled, programs are made from
        it (what a user who copied a new master, and the demo, wait for)."""
        if copy.sha256 != self._ready:
            self._ready = copy.sha256
            self.log("master_ready", master=str(copy.path), sha256=copy.sha256)

    def drop_reset(self) -> None:
        """After `ncpost state reset`: the master without shift into the job folder, once."""
        base = baseline(self.store)
        if base is None or base.source != "reset" or base.program_sha256 is not None:
            return
        dropped = self.store.latest_dropped(features=self.features)
        if dropped is not None and not base.covers(dropped.id):
            return  # a decision after the reset dropped its own program
        queue = self.profile.process.queue
        row = DecisionRow(part=base.part - 1 - queue, final=True, measured=0.0, error=0.0,
                          applied=0.0, compensation_next=0.0, offset_next=Decimal(0),
                          action="reset", reason="ncpost state reset", law_state=base.law_state,
                          in_force=0.0, oot_run=0, drop_status=DropStatus.PENDING)
        try:
            copy = self.master.copy(self.profile)
            name, sha = drop_program(self.profile, copy, self.jobs, row, base.law_state["law"])
        except (MasterUnsettled, MasterRefused, OSError) as exc:
            self.log("reset_drop_failed", detail=str(exc))  # again at the next tick
            return

        def body() -> list[Event]:
            set_reset_program(self.store, sha)
            return [ProgramDropped(row.part, name, sha, "0", reset=True)]

        self.transaction(body)

    # --- alarms, inside the transaction ----------------------------------------------------------
    def _clear(self, *kinds: AlarmKind) -> list[Event]:
        return clear_alarms(self.store, kinds)

    def _raise(self, kind: AlarmKind, why: str, part: int | None) -> list[Event]:
        alarm = NewAlarm(kind, why, part, kind in self.profile.service.hold_on)
        return raise_alarm(self.store, alarm)

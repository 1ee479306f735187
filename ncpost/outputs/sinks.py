"""The feature outputs as the service's job-folder sink: what `ncpost serve` does with each
committed decision when the feature's output is not a rewritten program.

Both outputs are the loop's `Dropper` (ncpost.loop.drop) with another `drop`: they keep its
exactly-once rule (the store says which decision is in force: pending until done, then
dropped; a pending one is done again after a crash or a failure, with backoff) and its alarms.

- `offset-program`: the program that sets the offset to base + offset, into the job folder
  atomically. A pure function of the decision, so a repeat writes the same bytes.
- `linuxcnc`: the tool's X offset in LinuxCNC's tool table through `ToolOffsetOutput`. LinuxCNC
  down or busy: an alarm, and the write is retried until it works (the alarm then clears). An
  operator's edit, a refused write or a missing tool: an alarm that holds; after `ncpost
  resume` the operator's value is adopted as the new base and writing goes on.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import ClassVar

from ncpost.controls.linuxcnc.offsets import OffsetFault, ToolOffsetError
from ncpost.errors import BadInput
from ncpost.gcode import header_comment, program_filename
from ncpost.laws import dec
from ncpost.loop.alarms import AlarmKind, clear_alarms, raise_alarm
from ncpost.loop.drop import Dropper, Transaction
from ncpost.loop.events import Event, ProgramDropped
from ncpost.loop.master import MasterWatch, program_carries
from ncpost.loop.store import Alarm, DecisionRow, DropStatus, NewAlarm, Store
from ncpost.outputs.kinds import LinuxCNCOutput, OffsetProgramOutput
from ncpost.outputs.linuxcnc import HOLDING_FAULTS, ToolOffsetOutput, state_file
from ncpost.outputs.offset_program import OffsetProgramDrop, offset_value
from ncpost.outputs.registry import OutputKind
from ncpost.profile import Feature, Profile

ALARM_OF_FAULT = {
    OffsetFault.UNAVAILABLE: AlarmKind.CONTROL_UNAVAILABLE,
    OffsetFault.BUSY: AlarmKind.CONTROL_BUSY,
    OffsetFault.OPERATOR_EDIT: AlarmKind.TOOL_TABLE_EDITED,
    OffsetFault.MISMATCH: AlarmKind.CONTROL_REFUSED,
    OffsetFault.NO_TOOL: AlarmKind.CONTROL_REFUSED,
}
CONTROL_ALARMS = tuple(dict.fromkeys(ALARM_OF_FAULT.values()))
# the alarms of a linuxcnc output that hold its feature until `ncpost resume`
HOLD_ALARMS = (AlarmKind.TOOL_TABLE_EDITED, AlarmKind.CONTROL_REFUSED)


@dataclass(frozen=True)
class ToolOffsetWritten(Event):
    """The tool table holds base + offset for the part (read back, committed)."""

    LOG: ClassVar[str] = "tool_offset"
    part: int
    feature: str
    tool: int
    base: str
    offset: str
    value: str
    wrote: bool  # False: the table already held it (a repeat after a crash, or a restart)


class _FeatureDropper(Dropper):
    """A Dropper whose output is one feature's: only that feature's decisions, its own
    alarms (of the feature: another feature's output goes on), no master rewritten or
    checked."""

    def __init__(self, profile: Profile, feature: Feature, jobs: Path, master: MasterWatch,
                 store: Store, transaction: Transaction, log: Callable[..., None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(profile, jobs, master, store, transaction, log, clock)
        self.feature = feature
        self.features = (feature.name,)

    def next_part(self, decision: DecisionRow) -> int:
        return decision.part + 1 + self.profile.process.queue

    def check_master(self) -> None:
        """The master is not rewritten for this output: nothing to check."""

    def drop_reset(self) -> None:
        """`ncpost state reset` needs no master program here: the next decision sets it."""

    def _done(self, decision: DecisionRow, events: list[Event], program: str,
              sha256: str | None, *cleared: AlarmKind) -> None:
        def body() -> list[Event]:
            self.store.set_drop(decision.id, DropStatus.DROPPED, program=program,
                                sha256=sha256, in_force=decision.compensation_next)
            self.store.supersede_pending(decision.id, features=self.features)
            return [*self._clear(*cleared), *events]

        self.transaction(body)
        self._retry_at = None
        self._backoff = self.retry.first

    def _clear(self, *kinds: AlarmKind) -> list[Event]:
        return clear_alarms(self.store, kinds, self.feature.name)

    def _raise(self, kind: AlarmKind, why: str, part: int | None) -> list[Event]:
        stops = kind in self.profile.service.hold_on
        return raise_alarm(self.store, NewAlarm(kind, why, part, stops, self.feature.name))


class OffsetProgramDropper(_FeatureDropper):
    """`offset-program`: each decision's offset program into the job folder, exactly once."""

    name = "offset_program"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        output = self.feature.output
        assert isinstance(output, OffsetProgramOutput)
        self.output = OffsetProgramDrop(output, Decimal(str(self.profile.axis.resolution)),
                                        self.jobs)

    def drop(self, decision: DecisionRow) -> None:
        if self._held():
            return
        started = time.monotonic()
        header = header_comment(self.output.output.control, self.next_part(decision),
                                dec(decision.compensation_next), decision.offset_next,
                                decision.law_state["law"], feature=self.feature.name)
        try:
            dropped = self.output.apply(decision.offset_next, header)
        except OSError as exc:
            why = f"{self.jobs}: cannot write the offset program: {exc.strerror or exc}"
            self._failed(decision, DropStatus.PENDING, AlarmKind.JOBS_UNWRITABLE, why)
            return
        ms = round(1000 * (time.monotonic() - started), 2)
        event = ProgramDropped(decision.part, dropped.name, dropped.sha256,
                               str(decision.offset_next), ms)
        self._done(decision, [event], dropped.name, dropped.sha256, AlarmKind.JOBS_UNWRITABLE)


class ToolOffsetDropper(_FeatureDropper):
    """`linuxcnc`: each decision's base + offset into LinuxCNC's tool table, exactly once."""

    name = "linuxcnc"

    def __init__(self, *args, output: ToolOffsetOutput | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        config = self.feature.output
        assert isinstance(config, LinuxCNCOutput)
        folder = Path(self.profile.source).parent if self.profile.source else None
        self.output = output or ToolOffsetOutput(
            config, Decimal(str(self.profile.axis.resolution)),
            state_file(self.store.state_dir, self.feature.name), profile_folder=folder)
        self._holding_alarm: int | None = None  # the hold this output raised, by alarm id

    def drop(self, decision: DecisionRow) -> None:
        if self._held() or self._still_held():
            return
        try:
            result = self.output.apply(self.next_part(decision), decision.offset_next)
        except ToolOffsetError as exc:
            self._fault(decision, exc)
            return
        event = ToolOffsetWritten(decision.part, self.feature.name, result.tool,
                                  str(result.base), str(result.offset), str(result.value),
                                  result.wrote)
        self._done(decision, [event], f"linuxcnc:T{result.tool}", None, *CONTROL_ALARMS)

    def _still_held(self) -> bool:
        """Our hold is open until resumed; once resumed, the operator's value is adopted."""
        if self._holding_alarm is None:
            # raised before a restart, perhaps resumed while serve was down: a hold of ours
            # whose condition was never cleared (the first good write after the adoption
            # clears it)
            open_hold = self._open_hold()
            if open_hold is None:
                return False
            self._holding_alarm = open_hold.id
        held = [a for a in self.store.holding() if a.id == self._holding_alarm]
        if held:
            return True
        try:
            self.output.adopt()
        except ToolOffsetError as exc:
            self.log("tool_offset_adopt_failed", detail=str(exc))
            return True  # tried again at the next retry
        self.log("tool_offset_adopted", tool=self.output.tool,
                 base=str(self.output.state().base))
        self._holding_alarm = None
        return False

    def _open_hold(self) -> Alarm | None:
        """The newest hold of this output not cleared yet (resumed or not)."""
        found = [a for a in self.store.alarms() if a.kind in HOLD_ALARMS and a.stops
                 and a.cleared_at is None and a.feature == self.feature.name]
        return found[-1] if found else None

    def _fault(self, decision: DecisionRow, exc: ToolOffsetError) -> None:
        kind = ALARM_OF_FAULT[exc.fault]
        self._failed(decision, DropStatus.PENDING, kind, str(exc))
        if exc.fault in HOLDING_FAULTS:
            alarm = self.store.uncleared(kind, feature=self.feature.name)
            self._holding_alarm = alarm.id if alarm is not None else None

    def _raise(self, kind: AlarmKind, why: str, part: int | None) -> list[Event]:
        stops = kind in HOLD_ALARMS or kind in self.profile.service.hold_on
        return raise_alarm(self.store, NewAlarm(kind, why, part, stops, self.feature.name))


class FeatureOutputs:
    """The job-folder sink of a profile whose features have outputs of their own: the
    rewritten program for the features it carries (if any) and one dropper per other
    feature, each with its own decisions, retries and alarms."""

    name = "drop"

    def __init__(self, droppers: Sequence[Dropper]) -> None:
        self.droppers = tuple(droppers)
        self.retry = self.droppers[0].retry  # the publisher's backoff: the drop's

    def handle(self, events: Sequence[Event], store: Store) -> None:
        for dropper in self.droppers:
            dropper.handle(events, store)

    def next_retry(self) -> float | None:
        due = [t for t in (d.next_retry() for d in self.droppers) if t is not None]
        return min(due, default=None)

    def retry_due(self, *, force: bool = False) -> None:
        for dropper in self.droppers:
            dropper.retry_due(force=force)

    def check_master(self) -> None:
        for dropper in self.droppers:
            dropper.check_master()

    def drop_reset(self) -> None:
        for dropper in self.droppers:
            dropper.drop_reset()


def job_dropper(profile: Profile, jobs: Path, master: MasterWatch, store: Store,
                transaction: Transaction, log: Callable[..., None],
                clock: Callable[[], float] = time.monotonic) -> Dropper | FeatureOutputs:
    """The job-folder sink for the profile's outputs: the rewritten program (of every
    feature whose output it is), and each other feature's offset program or LinuxCNC tool
    offset."""
    others = [f for f in profile.features if f.output.kind != OutputKind.PROGRAM]
    if not others:
        return Dropper(profile, jobs, master, store, transaction, log, clock)
    check_distinct(profile, others)
    droppers: list[Dropper] = []
    carried = program_carries(profile)
    if carried:
        program = Dropper(profile, jobs, master, store, transaction, log, clock)
        program.features = carried
        droppers.append(program)
    for feature in others:
        if isinstance(feature.output, OffsetProgramOutput):
            try:  # a base finer than the resolution: refused at start, not at the first part
                offset_value(feature.output, Decimal(0), Decimal(str(profile.axis.resolution)))
            except BadInput as exc:
                raise BadInput(exc.problem, source=profile.source,
                               key=f"feature.{feature.name}.output.base") from None
            cls: type[_FeatureDropper] = OffsetProgramDropper
        else:
            cls = ToolOffsetDropper
        droppers.append(cls(profile, feature, jobs, master, store, transaction, log, clock))
    return FeatureOutputs(droppers)


def check_distinct(profile: Profile, others: Sequence[Feature]) -> None:
    """Two features may not write the same thing: one file in the job folder (the program's
    or an offset program's), one tool of one LinuxCNC."""
    seen: dict[object, str] = {}
    if program_carries(profile):
        seen[("file", program_filename(profile))] = "the program"
    for feature in others:
        output = feature.output
        if isinstance(output, OffsetProgramOutput):
            target: object = ("file", output.file)
            key = "file"
        else:
            assert isinstance(output, LinuxCNCOutput)
            target = ("tool", output.ini, output.tool)
            key = "tool"
        if target in seen:
            raise BadInput(f"feature {feature.name!r} writes the same {key} as "
                           f"{seen[target]}", source=profile.source,
                           key=f"feature.{feature.name}.output.{key}")
        seen[target] = f"feature {feature.name!r}"

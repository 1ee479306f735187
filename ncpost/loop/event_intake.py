"""Process events through the service: an event record in the inbox is told to the law, kept in
the store with the law's state after it, and, where the law changes the next compensation, a
new program is dropped at once, before the part the event came before is ground.

The service calls `load_event` for an inbox file that says it is an event and `apply_event`
when its turn comes (after the reading of the part whose decision set that part's program).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ncpost.errors import BadInput
from ncpost.loop.store import NewEvent
from ncpost.process_events import ProcessEvent, parse_event

if TYPE_CHECKING:
    from ncpost.loop.service import Service


@dataclass(frozen=True)
class EventFile:
    """An inbox file holding a process event, read once: its bytes' hash is its identity."""

    path: Path
    sha256: str
    event: ProcessEvent

    def order(self, queue: int) -> float:
        """Where it goes among a batch's readings (sorted by part): after the reading whose
        decision set the program of the part it came before; last when that part is not said."""
        part = self.event.part
        return float("inf") if part is None else part - 1 - queue + 0.5


def load_event(data: bytes, path: Path) -> EventFile:
    """BadInput (one line naming the file and the key) for a record that is not a good event."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BadInput(f"not UTF-8 text: {exc}", source=path) from None
    return EventFile(path, hashlib.sha256(data).hexdigest(), parse_event(text, path))


def apply_event(service: Service, item: EventFile) -> None:
    """Tell the law, drop the changed program, keep the event; the record then leaves the inbox."""
    store, queue = service.store, service.profile.process.queue
    if store.event_known(item.sha256):
        service.log("event_known", record=item.path.name, detail="already applied")
        service._archive(item.path, "event")
        return
    event = item.event
    last = store.latest_decision(final=True)
    part = event.part if event.part is not None else (last.part if last else 0) + 1 + queue
    law = service.law()
    outcome = law.event(event.kind, part)
    program = sha = None
    running = service.applied_for(part)
    if (last is not None and not store.holding()
            and law.settings.counts(outcome.compensation_next) != law.settings.counts(running)):
        from ncpost.loop.service import MasterRefused, MasterUnsettled, drop_program

        s = law.settings
        for_part = replace(last, part=part - 1 - queue, compensation_next=outcome.compensation_next,
                           offset_next=s.offset_of(s.counts(outcome.compensation_next)))
        try:
            program, sha = drop_program(service.profile, service.master.copy(service.profile),
                                        service.config.jobs, for_part, law.name)
        except (MasterRefused, MasterUnsettled, OSError) as exc:
            # the next decision drops the law's program as usual; nothing is lost
            service.log("event_drop_failed", part=part, detail=str(exc))
    state = law.state()
    record = NewEvent(item.path.name, item.sha256, event.kind.value, part, event.feature,
                      event.to_dict()["at"], outcome.compensation_next, state, program, sha)
    with store.transaction():
        store.add_event(record)
    service.law_state = state
    service.log("event", kind=event.kind.value, part=part, record=item.path.name,
                action=outcome.action, compensation_next=outcome.compensation_next,
                program=program, reason=outcome.reason)
    service._archive(item.path, "event")

"""Where the loop's events go once committed: the JSON log, the alarm files, the job folder, ...

A sink is told each committed batch of events (one transaction's), in commit order. The store
is the truth and is already committed when a sink runs, so a sink that fails can neither lose
nor double a decision: the publisher logs the failure (`sink_failed`) and hands the same
batches to that sink again, oldest first, per the sink's own `Retry`, while the other sinks go
on. A sink that needs exactly-once (the drop) keeps its own progress in the store, so a batch
told twice, or lost in a crash, changes nothing it does.

Adding an output (docs/service.md "Adding an output") is one module with a class like::

    class OffsetFile:
        name = "offset_file"
        retry = Retry(first=0.5, most=30.0)

        def handle(self, events: Sequence[Event], store: Store) -> None:
            for event in events:
                if isinstance(event, DecisionMade) and event.row.final:
                    ...  # write it; raise to be called again with the same events

given to the service in `outputs` (`run_service(config, log, outputs=[OffsetFile(...)])`, which
`ncpost serve` calls in ncpost/cli.py). The order sinks are told in: the alarm files, the log,
the outputs, the job folder's program last.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from ncpost.loop.alarms import sync_alarm_files
from ncpost.loop.events import AlarmCleared, AlarmRaised, AlarmRepeated, Event
from ncpost.loop.inbox import state_trouble
from ncpost.loop.store import Store

Log = Callable[..., None]  # ncpost.loop.log.EventLog: log(event, **fields)


@dataclass(frozen=True)
class Retry:
    """Backoff of a failing sink: `first` s after the first failure, doubling up to `most`."""

    first: float = 0.5
    most: float = 30.0

    def after(self, backoff: float | None) -> float:
        return self.first if backoff is None else min(2 * backoff, self.most)


class Sink(Protocol):
    """An output of the loop. `handle` gets one committed transaction's events; raising makes
    the publisher call it again later with the same events (and any newer ones after them)."""

    name: str
    retry: Retry

    def handle(self, events: Sequence[Event], store: Store) -> None: ...


class LogSink:
    """Each event as one JSON line (the log never raises: a full disk keeps it on stderr)."""

    name = "log"
    retry = Retry()

    def __init__(self, log: Log) -> None:
        self.log = log

    def handle(self, events: Sequence[Event], store: Store) -> None:
        for event in events:
            self.log(event.LOG, **event.fields())


class AlarmFileSink:
    """`<state>/alarms/`: one file per open alarm, rebuilt from the store when alarms change."""

    name = "alarm_files"
    retry = Retry(first=0.1, most=5.0)

    def handle(self, events: Sequence[Event], store: Store) -> None:
        if any(isinstance(e, AlarmRaised | AlarmCleared | AlarmRepeated) for e in events):
            sync_alarm_files(store)


@dataclass
class _Behind:
    """A sink's batches not handled yet, and when to try again."""

    batches: list[tuple[Event, ...]] = field(default_factory=list)
    backoff: float | None = None
    retry_at: float = 0.0


class Publisher:
    """Hands committed events to every sink, in order; a failing one is retried on its own."""

    def __init__(self, sinks: Sequence[Sink], store: Store, log: Log,
                 clock: Callable[[], float]) -> None:
        self.sinks = list(sinks)
        self.store = store
        self.log = log
        self.clock = clock
        self._behind: dict[str, _Behind] = {}

    def publish(self, events: Sequence[Event]) -> None:
        """After a commit. State trouble in a sink is raised on (the loop waits for the state
        folder) once every sink had its turn; the batch stays with the sink that failed."""
        batch = tuple(events)
        trouble: BaseException | None = None
        for sink in self.sinks:
            behind = self._behind.get(sink.name)
            if behind is not None:  # keep the order: after what it has not handled yet
                behind.batches.append(batch)
                continue
            trouble = self._tell(sink, [batch]) or trouble
        if trouble is not None:
            raise trouble

    def retry_due(self) -> None:
        """Each sink that failed and whose retry time came: its batches again, oldest first."""
        trouble: BaseException | None = None
        for sink in self.sinks:
            behind = self._behind.get(sink.name)
            if behind is not None and self.clock() >= behind.retry_at:
                del self._behind[sink.name]
                trouble = self._tell(sink, behind.batches, behind.backoff) or trouble
        if trouble is not None:
            raise trouble

    def next_retry(self) -> float | None:
        """When the next sink is to be tried again, on the clock; None when none is behind."""
        return min((b.retry_at for b in self._behind.values()), default=None)

    def _tell(self, sink: Sink, batches: list[tuple[Event, ...]],
              backoff: float | None = None) -> BaseException | None:
        for index, batch in enumerate(batches):
            try:
                sink.handle(batch, self.store)
            except Exception as exc:
                wait = sink.retry.after(backoff)
                self._behind[sink.name] = _Behind(list(batches[index:]), wait,
                                                  self.clock() + wait)
                if state_trouble(exc) is not None:
                    return exc
                self._failed(sink, exc, wait)
                return None
        return None

    def _failed(self, sink: Sink, exc: Exception, wait: float) -> None:
        fields: dict[str, Any] = {"sink": sink.name, "detail": f"{type(exc).__name__}: {exc}",
                                  "retry_in": wait}
        self.log("sink_failed", **fields)

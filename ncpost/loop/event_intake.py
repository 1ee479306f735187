"""Process events in the inbox: an event record is told to the law, kept in the store with the
law's state after it, and, where the law changes the next compensation, a new program is
dropped at once, before the part the event came before is ground.

The intake calls `load_event` for an inbox file that says it is an event; the core
(`Decider.event`) decides what it changes; the service stores it when its turn comes (after
the reading of the part whose decision set that part's program).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.loop.inbox import shown
from ncpost.process_events import ProcessEvent, parse_event


@dataclass(frozen=True)
class EventFile:
    """An inbox file holding a process event, read once: its bytes' hash is its identity."""

    path: Path
    sha256: str
    event: ProcessEvent

    @property
    def name(self) -> str:
        return shown(self.path.name)

    def order(self, queue: int) -> float:
        """Where it goes among a batch's readings (sorted by part): after the reading whose
        decision set the program of the part it came before; last when that part is not said."""
        part = self.event.part
        return float("inf") if part is None else part - 1 - queue + 0.5


def load_event(data: bytes, path: Path, features: Sequence[str] = ("main",)) -> EventFile:
    """BadInput (one line naming the file and the key) for a record that is not a good event;
    `features`: the profile's, a feature not among them is not guessed at."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BadInput(f"not UTF-8 text: {exc}", source=path) from None
    event = parse_event(text, path)
    if event.feature is not None and event.feature not in features:
        raise BadInput(f"unknown feature {event.feature!r} (the profile's features: "
                       f"{', '.join(features)})", source=path, key="feature")
    return EventFile(path, hashlib.sha256(data).hexdigest(), event)

"""Process events: what the machine knows happened between two parts (a dressing, a new wheel,
a cold start, a new batch of blanks), told to the law so it need not find out from the gauge.

An event belongs to the part it came before: "dress at part k" means the wheel was dressed
after part k-1 and before part k was ground.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import Any

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_text
from ncpost.names import FEATURE_NAME, FEATURE_RULE


class EventKind(StrEnum):
    DRESS = "dress"
    WHEEL_CHANGE = "wheel_change"
    RESTART = "restart"
    NEW_BATCH = "new_batch"


KINDS = tuple(kind.value for kind in EventKind)


# --- the event record: one file in the inbox ----------------------------------------------------
# {"event": "dress", "part": 36, "at": "2026-12-15T06:01:02.120Z"} (optionally "feature": "OD1");
# "part" may be left out: the event then came before the next part the service has not decided.
MAX_RECORD_CHARS = 4096  # an event record is one short line; anything bigger is not one
MAX_PART = 10**9 - 1
_KEYS = ("event", "part", "at", "feature")
EVENT_KEY = re.compile(rb'"event"\s*:')  # the key, not a value (a gauge named "event")


@dataclass(frozen=True)
class ProcessEvent:
    """A process event as the inbox carries it."""

    kind: EventKind
    at: datetime
    part: int | None = None
    feature: str | None = None

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {"event": self.kind.value}
        if self.part is not None:
            data["part"] = self.part
        data["at"] = _timestamp(self.at)
        if self.feature is not None:
            data["feature"] = self.feature
        return data

    def to_json(self) -> str:
        return json.dumps(self.to_dict()) + "\n"

    def file_name(self) -> str:
        """Sorts after the readings of the same moment's names; unique to the microsecond."""
        stamp = self.at.astimezone(UTC).strftime("%Y%m%dT%H%M%S%fZ")
        return f"event-{stamp}-{self.kind.value}.json"


def _timestamp(moment: datetime) -> str:
    utc = moment.astimezone(UTC)
    return utc.strftime("%Y-%m-%dT%H:%M:%S.") + f"{utc.microsecond // 1000:03d}Z"


def is_event_record(data: bytes) -> bool:
    """Does this inbox file say it is an event (a JSON object with an "event" key)? Cheap: a
    reading never has that key, so the reading parser keeps everything else."""
    head = data[:MAX_RECORD_CHARS + 1]
    return head.lstrip()[:1] == b"{" and EVENT_KEY.search(head) is not None


def parse_event(text: str, source: str | Path = "<event>") -> ProcessEvent:
    """An event record read strictly: every field bounded, the first wrong key named."""
    if len(text) > MAX_RECORD_CHARS:
        raise BadInput(f"an event record is at most {MAX_RECORD_CHARS} characters",
                       source=source)
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        where = getattr(exc, "lineno", None)
        raise BadInput(f"not valid JSON: {getattr(exc, 'msg', 'nested too deep')}",
                       source=source, line=where) from None
    if not isinstance(data, dict):
        raise BadInput("an event record must be a JSON object", source=source)
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise BadInput("unknown key", source=source, key=unknown[0])
    for key in ("event", "at"):
        if key not in data:
            raise BadInput("missing key", source=source, key=key)
    kind = data["event"]
    if kind not in KINDS:
        raise BadInput(f"{kind!r} is not an event (known: {', '.join(KINDS)})", source=source,
                       key="event")
    part = data.get("part")
    if part is not None and (not isinstance(part, int) or isinstance(part, bool)
                             or not 1 <= part <= MAX_PART):
        raise BadInput(f"{part!r} is not a part number 1..{MAX_PART}", source=source,
                       key="part")
    feature = data.get("feature")
    if feature is not None and (not isinstance(feature, str)
                                or not FEATURE_NAME.fullmatch(feature)):
        raise BadInput(f"{feature!r} is not a feature name ({FEATURE_RULE})",
                       source=source, key="feature")
    return ProcessEvent(EventKind(kind), _moment(data["at"], source), part, feature)


def _moment(value: object, source: str | Path) -> datetime:
    text = value if isinstance(value, str) else None
    try:
        moment = datetime.fromisoformat(text) if text and len(text) <= 40 else None
        if moment is not None and moment.tzinfo is not None:
            moment.astimezone(UTC)  # a zone that cannot be UTC (year 1 at +14:00) is refused
    except (ValueError, OverflowError):
        moment = None
    if moment is None or moment.tzinfo is None:
        raise BadInput(f"{value!r} is not an ISO 8601 time with its zone (e.g. ending in Z)",
                       source=source, key="at")
    return moment


def write_event(inbox: Path, event: ProcessEvent) -> Path:
    """Put one event record into the inbox atomically (a temp file renamed into place)."""
    if not inbox.is_dir():
        raise BadInput("no such inbox folder", source=inbox)
    path = inbox / event.file_name()
    atomic_write_text(path, event.to_json())
    return path

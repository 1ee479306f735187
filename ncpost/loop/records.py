"""Inbox entries as the loop takes them: a measurement record, or a file that is none."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from ncpost.gauge.plausibility import implausible
from ncpost.gauge.records import RecordFileError, format_timestamp
from ncpost.gauge.records import parse_record as parse_gauge_record
from ncpost.loop.inbox import shown
from ncpost.loop.store import Reading, ReadingStatus
from ncpost.profile import Profile


class BadRecord(Exception):
    """An inbox file that is not a measurement record (yet: it may still be being written)."""

    def __init__(self, why: str, part: int | None = None) -> None:
        super().__init__(why)
        self.part = part


@dataclass(frozen=True)
class BadFile:
    """An inbox entry that stayed unreadable as a record: stored and alarmed, never applied.

    `whole`: its bytes were read (archived like any record); otherwise (a FIFO, a directory, a
    link, an oversized or unreadable file) it is moved aside as it is, never opened again.
    """

    path: Path
    sha256: str
    why: str
    part: int | None = None  # its part number, where that much was readable
    whole: bool = True

    @property
    def name(self) -> str:
        return shown(self.path.name)


@dataclass(frozen=True)
class Record:
    """One inbox file, read once: its bytes' hash is its identity."""

    path: Path
    sha256: str
    part: int | None
    dimension: Decimal | None
    unit: str | None
    gauge: str | None
    measured_at: str | None
    raw: str | None
    rejected: str | None  # why the listener rejected it; None for an accepted reading
    feature: str = "main"  # the part's feature it is of (the profile's first by default)

    @property
    def name(self) -> str:
        return shown(self.path.name)

    def reading(self, status: ReadingStatus, reason: str | None = None) -> Reading:
        return Reading(self.name, self.sha256, self.part, self.dimension, status,
                       reason, self.unit, self.gauge, self.measured_at, self.raw, self.feature)

    def refusal(self, profile: Profile) -> str | None:
        """Why it must not reach the law: the listener's rejection, or implausible here
        (defence in depth: a record may come from another listener, or be dropped by hand)."""
        if self.rejected is not None:
            return self.rejected
        assert self.dimension is not None and self.unit is not None
        return implausible(self.dimension, self.unit, profile.for_feature(self.feature))


def read_inbox_record(data: bytes, path: Path, *, rejected_folder: bool = False,
                      features: tuple[str, ...] = ("main",)) -> Record:
    """A record (docs/interface.md 3.1), read strictly by the gauge's parser; exact decimals.
    `features`: the profile's; a record for another is a bad record."""
    try:
        found = parse_gauge_record(data.decode("utf-8"), shown(path), features)
    except UnicodeDecodeError as exc:
        raise BadRecord(f"not UTF-8 text: {exc}") from None
    except RecordFileError as exc:
        raise BadRecord(exc.one_line(), exc.part) from None
    rejected = found.rejected
    if rejected_folder and rejected is None:
        rejected = "rejected: kept in rejected/ by the listener"
    assert found.feature is not None
    return Record(path, hashlib.sha256(data).hexdigest(), found.part, found.dimension,
                  found.unit, found.gauge, format_timestamp(found.measured_at), found.raw,
                  rejected, found.feature)

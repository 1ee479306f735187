"""Features (characteristics) and their readings, as the store holds them.

A machine has the profile's features (`[[feature]]`), or one, `main`: the profile's measured
dimension. Every output (the Q-DAS export, MQTT topics, OPC UA objects) names features the same
way.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.laws import dec
from ncpost.loop.store import Store
from ncpost.profile import Profile, load_profile

MAIN = "main"


@dataclass(frozen=True)
class Feature:
    name: str
    description: str
    nominal: Decimal
    lower: Decimal
    upper: Decimal
    unit: str


def features(profile: Profile) -> tuple[Feature, ...]:
    """The profile's features (`[[feature]]`, or `main`), with their nominal and limits."""
    found = []
    for f in profile.features:
        nominal, tolerance = dec(f.desired), dec(f.tolerance)
        description = "measured dimension" if f.name == MAIN else f"feature {f.name}"
        found.append(Feature(f.name, description, nominal, nominal - tolerance,
                             nominal + tolerance, profile.process.unit))
    return tuple(found)


class Use(enum.IntEnum):
    """What became of a reading; the numbers are Q-DAS's K0002 attributes."""

    VALID = 0  # the reading a final decision was made on
    INVALID = 129  # shown, not in the statistics: re-measured, or not applied (late, second)
    NOT_PLAUSIBLE = 290  # rejected by the listener or the service's plausibility check


@dataclass(frozen=True)
class FeatureReading:
    feature: str
    part: int
    value: Decimal  # exactly as the gauge sent it
    use: Use
    measured_at: datetime  # aware, UTC
    record: str
    why: str | None  # for a reading not VALID: what the service said


def _stamp(text: str) -> datetime:
    moment = datetime.fromisoformat(text)
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


def readings(store: Store) -> list[FeatureReading]:
    """Every stored reading that has a value, in the order the service received them."""
    rows = store.db.execute(
        "SELECT r.id, r.record, r.part, r.dimension, r.status, r.reason,"
        " COALESCE(r.measured_at, r.received_at),"
        " (SELECT COUNT(*) FROM decisions d WHERE d.reading_id = r.id AND d.seq IS NOT NULL),"
        " (SELECT d.reason FROM decisions d WHERE d.reading_id = r.id AND d.seq IS NULL"
        "  ORDER BY d.id LIMIT 1)"
        " , COALESCE(r.feature, 'main')"
        " FROM readings r WHERE r.dimension IS NOT NULL AND r.part IS NOT NULL ORDER BY r.id"
    ).fetchall()
    found = []
    for _, record, part, dimension, status, reason, stamp, finals, asked, feature in rows:
        if status == "rejected":
            use, why = Use.NOT_PLAUSIBLE, reason
        elif finals:
            use, why = Use.VALID, None
        elif asked is not None:
            use, why = Use.INVALID, f"re-measured: {asked}"
        else:
            use, why = Use.INVALID, f"{status}: {reason}" if reason else status
        found.append(FeatureReading(feature, int(part), Decimal(dimension), use,
                                    _stamp(stamp), record, why))
    return found


def state_profile(state: Path, profile: str | Path | None) -> Profile:
    """The profile given, else the one the state started with, else the shipped default."""
    if profile is not None:
        return load_profile(profile)
    with Store(state, create=False) as store:
        config = store.meta("config") or {}
    source = config.get("profile") if isinstance(config, dict) else None
    if source and Path(source).exists():
        return load_profile(source)
    if source:
        raise BadInput(f"the profile this state started with ({source}) is gone: give "
                       "--profile", source=state)
    return load_profile()

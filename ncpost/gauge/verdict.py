"""What one frame from the counter is worth, before it is numbered and filed: pure, no I/O."""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal

from ncpost.gauge.plausibility import implausible
from ncpost.gauge.protocols import GaugeProtocol
from ncpost.gauge.records import SERIES_NAMES, RecordError
from ncpost.profile import Profile

FAULT = "fault: the counter sent a '?' fault record"


@dataclass(frozen=True)
class Verdict:
    raw: str  # the line as received, printable
    value: Decimal | None  # in the profile's unit; None unless it parsed as a number
    why: str | None  # "<kind>: <detail>" if rejected, None for a usable reading
    final: bool  # the part's reading, usable or not (accepted, implausible): not asked again
    cut_rest: bool = False  # may be the rest of a line cut off just before (no sign first)

    @property
    def kind(self) -> str | None:
        return None if self.why is None else self.why.split(":", 1)[0]


def judge(frame: bytes, protocol: GaugeProtocol, profile: Profile) -> Verdict:
    """A usable reading, a spoiled line (garbled, cut, a `?` fault record: ask again), or an
    implausible value (the part as the counter measured it: final, never learned from)."""
    try:
        reading = protocol.parse(frame)
    except RecordError as exc:
        return Verdict(exc.raw, None, str(exc), final=False, cut_rest=protocol.continues(frame))
    if reading.fault:
        return Verdict(reading.raw, None, FAULT, final=False)
    unit = profile.process.unit
    value = reading.value_in(unit)
    if reading.series not in profile.gauge.series:
        # the counter in series mode: a minimum, a maximum or a spread is not what the
        # profile takes for the size; asked again it would send the same kind of line
        why = (f"implausible: a series '{reading.series}' line ({SERIES_NAMES[reading.series]}) "
               f"is not taken as the part's size (gauge.series = {profile.gauge.series!r})")
        return Verdict(reading.raw, value, why, final=True)
    return Verdict(reading.raw, value, implausible(value, unit, profile), final=True)


__all__ = ["Verdict", "judge"]

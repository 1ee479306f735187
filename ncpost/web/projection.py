"""What the operator page shows, computed from stored rows: pure functions, no SQL, no clock.

Today ncpost.web.feed reads the rows from the store; a sink that the service feeds with its
events after each commit can hand in the same rows. Everything here is plain JSON out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from ncpost.laws.base import dec
from ncpost.sim.capability import capability

MAIN = "main"  # the one feature of a profile without [[feature]]
MR_TO_LIMIT = 2.66  # individuals chart: 3 / d2 with d2 = 1.128 for moving ranges of two


@dataclass(frozen=True)
class FeatureSpec:
    name: str
    desired: float
    tolerance: float
    e_lim: float

    def in_tolerance(self, value: float) -> bool:
        """Strict, in exact decimals, as ncpost.sim.capability counts."""
        return abs(dec(self.desired) - dec(value)) < dec(self.tolerance)


@dataclass(frozen=True)
class ReadingIn:
    """One stored reading: what the gauge sent and what became of it."""

    id: int
    part: int | None
    feature: str
    dimension: float | None
    status: str  # applied | remeasure | rejected | bad | not_applied | ...
    reason: str | None
    gauge: str | None
    measured_at: str | None


@dataclass(frozen=True)
class DecisionIn:
    """One stored decision; `final` is False for a re-measure request."""

    id: int
    part: int
    feature: str
    final: bool
    measured: float
    applied: float
    compensation_next: float
    offset_next: str  # exact decimal text
    action: str
    reason: str
    drop_status: str
    program: str | None
    decided_at: str


@dataclass(frozen=True)
class Rejected:
    dimension: float | None  # None: a fault record, no value
    reason: str


@dataclass(frozen=True)
class Point:
    """One part of one feature as the chart and the table show it."""

    feature: str
    part: int
    measured: float | None = None  # what the decision was made on; None: no decision
    in_tolerance: bool | None = None
    first_reading: float | None = None  # the law asked again: this reading was set aside
    rejected: tuple[Rejected, ...] = ()
    applied: float | None = None  # compensation the part was ground with
    compensation_next: float | None = None
    offset_next: str | None = None
    action: str | None = None
    reason: str | None = None
    held: bool = False  # decided while an alarm held the loop
    at: str | None = None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["rejected"] = [asdict(r) for r in self.rejected]
        return out


def point_of(feature: FeatureSpec, part: int, readings: Iterable[ReadingIn],
             decisions: Iterable[DecisionIn]) -> Point:
    """Merge every row about one part: the final decision, a first reading read again,
    readings rejected before the gauge gave a good one."""
    rejected = tuple(Rejected(r.dimension, r.reason or r.status) for r in readings
                     if r.status in ("rejected", "bad"))
    final = first = None
    for d in decisions:
        if d.final:
            final = d
        elif d.action == "remeasure":
            first = d
    at = next((r.measured_at for r in readings if r.measured_at), None)
    point = Point(feature.name, part, rejected=rejected, at=at,
                  first_reading=None if first is None else first.measured)
    if final is None:
        return point
    return Point(
        feature.name, part, measured=final.measured,
        in_tolerance=feature.in_tolerance(final.measured), first_reading=point.first_reading,
        rejected=rejected, applied=final.applied, compensation_next=final.compensation_next,
        offset_next=final.offset_next, action=final.action, reason=final.reason,
        held=final.drop_status == "held", at=at or final.decided_at)


def points_of(feature: FeatureSpec, readings: Sequence[ReadingIn],
              decisions: Sequence[DecisionIn]) -> list[Point]:
    """Every part the rows mention, in part order."""
    by_part: dict[int, tuple[list[ReadingIn], list[DecisionIn]]] = {}
    for r in readings:
        if r.part is not None and r.feature == feature.name:
            by_part.setdefault(r.part, ([], []))[0].append(r)
    for d in decisions:
        if d.feature == feature.name:
            by_part.setdefault(d.part, ([], []))[1].append(d)
    return [point_of(feature, part, *rows) for part, rows in sorted(by_part.items())]


@dataclass(frozen=True)
class ControlLimits:
    """Individuals chart: centre line and natural limits from the mean moving range."""

    centre: float
    upper: float
    lower: float


def control_limits(values: Sequence[float]) -> ControlLimits | None:
    if len(values) < 2:
        return None
    centre = math.fsum(values) / len(values)
    ranges = [abs(b - a) for a, b in zip(values, values[1:], strict=False)]
    spread = MR_TO_LIMIT * math.fsum(ranges) / len(ranges)
    return ControlLimits(centre, centre + spread, centre - spread)


@dataclass(frozen=True)
class HoldingAlarm:
    id: int
    kind: str
    message: str


@dataclass(frozen=True)
class Status:
    """The loop of one feature now: what the status panel says."""

    feature: str
    loop: str  # compensating | holding | waiting
    why: str
    law: str
    gauge: str | None
    last_part: int | None
    offset_next: str | None  # the X shift of the latest decision
    compensation_next: float | None
    program: str | None
    drop_status: str | None
    window: int  # parts the figures below are computed over
    in_tolerance: int = 0
    in_tolerance_rate: float | None = None
    cpk: float | None = None
    mean: float | None = None
    sigma: float | None = None
    limits: ControlLimits | None = None
    holding: tuple[HoldingAlarm, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def status_of(feature: FeatureSpec, recent: Sequence[float], latest: DecisionIn | None,
              holding: Sequence[HoldingAlarm], *, law: str, gauge: str | None) -> Status:
    """`recent`: the measured values of the last N decided parts, oldest first."""
    if holding:
        ids = ", ".join(f"#{a.id} {a.kind}" for a in holding)
        loop, why = "holding", (f"alarm {ids} holds the loop: the program in force stays until "
                                "an operator resumes")
    elif latest is None:
        loop, why = "waiting", "no part decided yet"
    else:
        loop, why = "compensating", f"part {latest.part}: {latest.action}: {latest.reason}"
    base = Status(
        feature.name, loop, why, law, gauge, latest.part if latest else None,
        latest.offset_next if latest else None, latest.compensation_next if latest else None,
        latest.program if latest else None, latest.drop_status if latest else None,
        len(recent), holding=tuple(holding))
    if not recent:
        return base
    cap = capability(recent, feature.desired, feature.tolerance)
    return replace(base, in_tolerance=cap.in_tolerance, in_tolerance_rate=cap.share_in_tolerance,
                   cpk=cap.cpk, mean=cap.mean, sigma=cap.sigma, limits=control_limits(recent))

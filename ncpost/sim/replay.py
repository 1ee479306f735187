"""Closed-loop replay of a law on an uncompensated series (docs/interface.md: replay).

Arithmetic on dimensions is exact decimal, so "in tolerance" at the boundary is decided the way
the paper counts it, not by a float rounding error.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

from ncpost.errors import BadInput
from ncpost.laws import Law, dec
from ncpost.sim.series import Series

COLUMNS = (
    "part", "uncompensated", "compensation", "dimension", "measured", "error",
    "in_tolerance", "action",
)


@dataclass(frozen=True)
class Row:
    part: int
    uncompensated: float
    compensation: float
    dimension: Decimal
    measured: Decimal
    error: Decimal
    in_tolerance: bool
    action: str


@dataclass(frozen=True)
class Result:
    law: str
    rows: tuple[Row, ...]
    tolerance: float
    params: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        rows = self.rows
        after = rows[1:]
        errors = [float(r.error) for r in rows]
        rms = math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else 0.0
        return {
            "law": self.law,
            "parts": len(rows),
            "in_tolerance": sum(r.in_tolerance for r in rows),
            "in_tolerance_after_first": sum(r.in_tolerance for r in after),
            "max_abs_error": _max_abs(rows),
            "max_abs_error_after_first": _max_abs(after),
            "rms_error": round(rms, 7),
            "params": dict(self.params),
        }

    def to_csv(self) -> str:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(COLUMNS)
        for r in self.rows:
            writer.writerow([
                r.part, repr(r.uncompensated), repr(r.compensation), plain(r.dimension),
                plain(r.measured), plain(r.error), str(r.in_tolerance).lower(), r.action,
            ])
        return out.getvalue()


def plain(value: Decimal) -> str:
    """A decimal without exponent or trailing zeros: 9.4368, -0.0018, 0."""
    return format(value.normalize(), "f") if value else "0"


def _max_abs(rows: tuple[Row, ...]) -> float:
    return float(max((abs(r.error) for r in rows), default=Decimal(0)))


# what the law is told of part i, given its true dimension and the gauge's first reading
Tell = Callable[[int, Decimal, Decimal], Decimal]


def check_gain(gain: float, key: str = "--gain") -> float:
    """A plant gain: finite and not 0 (a plant that never answers the compensation)."""
    if not math.isfinite(gain) or gain == 0:
        raise BadInput(f"{key} must be a finite number other than 0 (got {gain!r})", key=key)
    return gain


def replay(
    series: Series,
    law: Law,
    *,
    gain: float = 1.0,
    queue: int = 0,
    initial: float = 0.0,
    events: bool = True,
    tell: Tell | None = None,
) -> Result:
    """Run `law` in closed loop on `series`; `queue` parts wait between grinder and gauge.

    An event of the series (with `events`) is told to the law when it happens: before its part
    is ground, which is after the law set that part's program (it may still change it) and,
    with a queue, before the parts still queued are measured. `tell` replaces what the law
    reads of each part (the bench's causal bound reads the noise-free size).
    """
    settings = law.settings
    desired = dec(settings.desired)
    tolerance = dec(settings.tolerance)
    gain_d = dec(float(gain))
    planned: dict[int, float] = {i: initial for i in range(min(queue + 1, len(series)))}
    rows: list[Row] = []
    for i, part in enumerate(series.parts):
        ground = i + queue  # the part that goes into the grinder as part i is measured
        kind = series.event(ground) if events and ground < len(series) else None
        if kind is not None:
            planned[ground] = law.event(kind, series.parts[ground]).compensation_next
        com = planned.pop(i)
        dimension = dec(series.dimension[i]) + gain_d * dec(com)
        measured = dimension + dec(series.gauge_error[i])
        reading = measured if tell is None else tell(i, dimension, measured)
        decision = law.update(float(reading), com, part=part)
        action = decision.action
        if action == "remeasure":
            again = dimension if tell is None else tell(i, dimension, dimension)
            decision = law.update(float(again), com, part=part, remeasured=True)
        planned[i + 1 + queue] = decision.compensation_next
        error = desired - dimension
        rows.append(Row(part, series.dimension[i], com, dimension, measured, error,
                        abs(error) < tolerance, action))
    return Result(law.name, tuple(rows), settings.tolerance, dict(law.params))

"""Process capability of a run: the figures a quality engineer asks for first."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from decimal import Decimal

from ncpost.laws.base import dec


@dataclass(frozen=True)
class Capability:
    parts: int
    in_tolerance: int
    share_in_tolerance: float
    mean: float
    sigma: float
    cp: float | None
    cpk: float | None
    max_abs_error: float

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


def capability(values: Sequence[float], desired: float, tolerance: float) -> Capability:
    """Cp, Cpk with the sample standard deviation (n-1), limits desired +- tolerance.

    "In tolerance" is strict (|desired - value| < tolerance), as the paper counts; it is decided
    in exact decimals so a part exactly on the limit is never counted by a rounding error.
    """
    n = len(values)
    if n == 0:
        raise ValueError("capability of an empty run")
    target, tol = dec(desired), dec(tolerance)
    errors = [abs(target - dec(v)) for v in values]
    good = sum(e < tol for e in errors)
    mean = math.fsum(values) / n
    sigma = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    upper, lower = desired + tolerance, desired - tolerance
    if sigma > 0:
        cp = (upper - lower) / (6 * sigma)
        cpk = min(upper - mean, mean - lower) / (3 * sigma)
    else:
        cp = cpk = None
    return Capability(
        parts=n,
        in_tolerance=good,
        share_in_tolerance=good / n,
        mean=mean,
        sigma=sigma,
        cp=cp,
        cpk=cpk,
        max_abs_error=float(max(errors, default=Decimal(0))),
    )


WEAR_METHOD = (
    "tool-wear capability (Montgomery, Introduction to Statistical Quality Control, control "
    "of tool wear; ISO 22514-2, time-dependent model with a moving location): straight-line "
    "wear at a common rate between dressings (Quesenberry, J. Quality Technology 20 (1988) "
    "220-229), sigma within from the residuals; Cp within = tolerance / 6 sigma within; "
    "Cpk sawtooth from the fitted sawtooth +- 3 sigma within"
)
# |t| of the common wear rate from which the sawtooth index is the one that applies
TREND_T = 3.0


@dataclass(frozen=True)
class WearCapability:
    """Capability of a sawtooth process: the mean moves by design (the wheel wears and is
    dressed), so what the machine can do is the part scatter around the moving mean (Cp
    within), and how the run used the tolerance is that scatter plus how far the mean travelled
    (Cpk sawtooth), not the overall standard deviation Cpk uses."""

    method: str
    segments: int
    rate: float  # the common wear rate, dimension per part
    rate_t: float  # the rate over its standard error
    sigma_within: float
    travel: float  # how far the fitted mean moved
    allowed_travel: float  # tolerance width - 6 sigma within: how far it may move
    cp_within: float | None
    cpk_sawtooth: float | None
    applies: bool  # dressed and the wear is real (|rate_t| >= TREND_T): this, not Cpk

    def to_dict(self) -> dict[str, float | int | bool | str | None]:
        return asdict(self)


def _segments(values: Sequence[float], starts: Sequence[int]) -> list[list[float]]:
    cuts = sorted({0, *(s for s in starts if 0 < s < len(values))}) + [len(values)]
    return [list(values[a:b]) for a, b in zip(cuts, cuts[1:], strict=False)]


def wear_capability(values: Sequence[float], desired: float, tolerance: float,
                    starts: Sequence[int] = ()) -> WearCapability | None:
    """Fit `value = level of its segment + rate * parts since the segment began` (segments
    begin at index 0 and at each index in `starts`: a dressing, a new wheel, a restart);
    None when there are too few parts for a rate and a scatter (fewer than segments + 3)."""
    segments = _segments(values, starts)
    n, k = len(values), len(segments)
    if n < k + 3:
        return None
    centred = []  # per segment: (x - mean x, y - mean y, mean y)
    for seg in segments:
        mx, my = (len(seg) - 1) / 2, math.fsum(seg) / len(seg)
        centred.append(([x - mx for x in range(len(seg))], [y - my for y in seg], my))
    sxx = math.fsum(x * x for xs, _, _ in centred for x in xs)
    sxy = math.fsum(x * y for xs, ys, _ in centred for x, y in zip(xs, ys, strict=True))
    rate = sxy / sxx if sxx else 0.0
    fitted = [my + rate * x for xs, _, my in centred for x in xs]
    residuals = [y - rate * x for xs, ys, _ in centred for x, y in zip(xs, ys, strict=True)]
    sigma = math.sqrt(math.fsum(r * r for r in residuals) / (n - k - 1))
    rate_t = rate * math.sqrt(sxx) / sigma if sigma else 0.0
    low, high = min(fitted) - 3 * sigma, max(fitted) + 3 * sigma
    upper, lower = desired + tolerance, desired - tolerance
    middle = (low + high) / 2
    if sigma > 0:
        cp_within = (upper - lower) / (6 * sigma)
        cpk = min((upper - middle) / (high - middle), (middle - lower) / (middle - low))
    else:
        cp_within = cpk = None
    return WearCapability(WEAR_METHOD, k, rate, rate_t, sigma, max(fitted) - min(fitted),
                          2 * tolerance - 6 * sigma, cp_within, cpk,
                          k > 1 and abs(rate_t) >= TREND_T)

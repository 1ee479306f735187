"""Exact decimal shifting of NC number text, keeping the way the programmer wrote it.

A control reads `X10.` and `X10` differently, and `X.5`, `X+0.5` or `X05.000` are each some shop's
house style, so a shifted value keeps its sign style, leading-zero style, zero padding and
decimal point; only digits change. Arithmetic is `Decimal` with a trap on inexact results, so a
value too long to add exactly is refused rather than rounded.
"""

from __future__ import annotations

import re
from decimal import Context, Decimal, Inexact, InvalidOperation

# Wide enough for any NC value; an inexact or invalid operation raises instead of rounding.
EXACT = Context(prec=60, traps=[Inexact, InvalidOperation])
WIDE = Context(prec=60)  # for quotients that may not terminate (checked by the caller)
# The reader's limit: a value that is shifted has at most this many digits (longer ones are
# refused), so value, offset and sum always fit EXACT's 60 digits.
MAX_DIGITS = 40
# The last-digit tables (Shifter here, fast.py's numpy tables) cover values with fewer
# decimals than this; values with more take the exact general path.
TABLE_PLACES = 10

_NUMBER = re.compile(r"([-+]?)(\d*)(?:(\.)(\d*))?", re.ASCII)


def places_needed(value: Decimal) -> int:
    """Decimals `value` needs once trailing zeros are dropped (0.0040 needs 3)."""
    exponent = value.normalize(EXACT).as_tuple().exponent
    return max(0, -int(exponent))


def _style(text: str) -> tuple[str, str, bool, str]:
    match = _NUMBER.fullmatch(text)
    if match is None or not (match.group(2) or match.group(4)):
        raise ValueError(f"not a plain NC number: {text!r}")
    sign, whole, point, frac = match.groups()
    return sign, whole, bool(point), frac or ""


def _write(value: Decimal, places: int, sign: str, whole: str, point: bool) -> str:
    quantum = Decimal(1).scaleb(-places, EXACT)
    # copy_abs, not abs(): abs() rounds to the default context's 28 digits
    digits = format(value.quantize(quantum, context=EXACT).copy_abs(), "f")
    int_part, _, frac_part = digits.partition(".")
    if whole == "" and int_part == "0" and places > 0:
        int_part = ""  # `.5` style: no leading zero
    elif len(whole) > 1 and whole.startswith("0"):
        int_part = int_part.zfill(len(whole))  # `05.000` style: zero padded
    prefix = "-" if value < 0 else "+" if sign == "+" else ""
    if places > 0:
        return f"{prefix}{int_part}.{frac_part}"
    return f"{prefix}{int_part}{'.' if point else ''}"


def shift_text(text: str, shift: Decimal, shift_places: int | None = None) -> str:
    """`text` plus `shift`, with as many decimals as the original or the shift needs."""
    sign, whole, point, frac = _style(text)
    if shift_places is None:
        shift_places = places_needed(shift)
    value = EXACT.add(Decimal(text), shift)
    return _write(value, max(len(frac), shift_places), sign, whole, point)


def shift_increments(text: str, units: int) -> str:
    """A value without decimal point read as a count of increments, plus `units` increments."""
    sign, whole, point, frac = _style(text)
    if point:
        raise ValueError(f"not an increment count: {text!r}")
    return _write(Decimal(int(text) + units), 0, sign, whole, False)


def digit_count(text: str) -> int:
    return sum(char.isdigit() for char in text)


def code_number(text: str) -> str:
    """A G or M number normalised exactly (`01` and `1.0` are "1"), however many digits."""
    return format(Decimal(text).normalize(Context(prec=max(28, len(text)))), "f")


def has_point(text: str) -> bool:
    return "." in text


def value_of(text: str) -> Decimal:
    _style(text)
    return Decimal(text)


class Shifter:
    """Shifted text for one shift amount, fast: a shift of a few microns changes only the last
    few digits of a value, so those are looked up in a small table (`_low`). A carry, a borrow,
    a value with fewer decimals than the shift or a result of zero take the exact general path.
    Tables hold at most 10**digits entries each, so memory stays constant on any program.
    """

    def __init__(self, shift: Decimal) -> None:
        self.shift = shift
        self.places = places_needed(shift) if shift else 0
        # per number of decimals: (digits touched, table for values >= 0, table for < 0, units)
        self._specs: dict[int, tuple[int, dict[str, str], dict[str, str], int]] = {}
        self._exact: dict[str, str] = {}  # the general path's results (X20.0 recurs a lot)
        for scale in range(self.places, TABLE_PLACES):
            units = int(shift.scaleb(scale, EXACT))
            digits = len(str(abs(units))) + 1
            if scale >= 1 and digits <= scale:
                self._specs[scale] = (digits, {}, {}, units)

    def __call__(self, text: str) -> str:
        point = text.find(".")
        spec = self._specs.get(len(text) - point - 1) if point >= 0 else None
        if spec is not None:
            digits, positive, negative, units = spec
            negative_value = text.startswith("-")
            table = negative if negative_value else positive
            low = text[-digits:]
            new = table.get(low)
            if new is None:
                new = table[low] = self._low(low, -units if negative_value else units, digits,
                                             negative_value)
            if new:
                return text[:-digits] + new
        exact = self._exact.get(text)
        if exact is None:
            if len(self._exact) >= 4096:
                self._exact.clear()
            exact = self._exact[text] = shift_text(text, self.shift, self.places)
        return exact

    @staticmethod
    def _low(low: str, units: int, digits: int, negative_value: bool) -> str:
        value = int(low) + units
        if not 0 <= value < 10**digits or (negative_value and value == 0):
            return ""  # carry, borrow, or a negative value reaching zero: the general path
        return str(value).zfill(digits)

"""The fast path: runs of "plain" lines, checked and shifted in bulk.

A plain line holds only words that cannot change any modal state (no M, no G other than
G0..G3, comments without X or G, ...). Checking that line by line in Python is too slow for
big programs, so a chunk of lines is handled at once:

- structure: each line's *skeleton* (every digit replaced by 9) is checked once against the
  dialect's plain-line pattern and remembered; a line is structurally plain iff its skeleton is
  (the skeleton keeps every character but the digits' values). SINUMERIK's `X=AC(<number>)`
  and `X=IC(<number>)` are plain too: they set no mode, only their own line's factor;
- G values, which the skeleton hides, are checked with numpy;
- shifting: a shift of a few microns changes only the last few digits of a value, so those are
  added with numpy for all X values of the chunk at once; a carry, a borrow, or any value the
  tables do not cover goes through the exact `Shifter` instead.

The slow path gives the same bytes; a property test compares both.
"""

from __future__ import annotations

import re
from bisect import bisect_left
from collections.abc import Callable
from decimal import Decimal

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ncpost.gcode.numbers import EXACT, TABLE_PLACES, Shifter, places_needed
from ncpost.gcode.wordaddr import NUMBER

DIGITS_TO_NINE = str.maketrans("0123456789", "9999999999")
WINDOW = 14  # characters looked at after an X; longer values take the exact path
PAD = b" " * (WINDOW + 4)  # after the text, so every value's window is in the array
_POWERS = 10 ** np.arange(0, TABLE_PLACES, dtype=np.int64)
_LIMIT = 20000  # remembered skeletons per state; cleared when full


Variant = tuple[bool, bool, bool]  # (no G: canned cycle, no I: G90.1, no X=AC: see engine)


class Skeletons:
    """Which line skeletons are plain, per state variant (`Variant`)."""

    def __init__(self, structure: re.Pattern[str], ignore_case: bool) -> None:
        self.structure = structure
        self.ignore_case = ignore_case
        self._plain: dict[Variant, set[str]] = {}
        self._not_plain: dict[Variant, set[str]] = {}

    def plain(self, skeleton: str, variant: Variant) -> bool:
        if "NCPOST" in skeleton or not self.structure.fullmatch(skeleton):
            return False  # NCPOST: a header or a feature marker, for the line-by-line path
        no_g, no_i, no_ac = variant
        upper = skeleton.upper() if self.ignore_case else skeleton
        if upper.count("X") > 1 or (no_g and "G" in upper) or (no_ac and "X=A" in upper):
            return False
        if no_i and re.search(r"I[-+.\d]", upper, re.ASCII):
            return False
        value = re.search(r"X(?:=[AI]C\()?([-+.\d]*)", upper, re.ASCII)
        return value is None or len(value.group(1)) < WINDOW - 1

    def not_plain(self, text: str, lines: list[str], offsets: np.ndarray,
                  variant: Variant) -> list[int]:
        """Indices of the lines whose skeleton is not plain, in order (`text`: the skeleton
        text, `lines`: its lines, `offsets`: where each starts)."""
        plain = self._plain.setdefault(variant, set())
        other = self._not_plain.setdefault(variant, set())
        distinct = set(lines)
        fresh = distinct - plain - other
        if len(plain) + len(fresh) >= _LIMIT:
            plain.clear()
            other.clear()
        for skeleton in fresh:
            (plain if self.plain(skeleton, variant) else other).add(skeleton)
        present = other.intersection(distinct)
        if not present:
            return []
        # Find those lines with str.find rather than looking at every line in Python.
        framed = "\n" + text + ("" if text.endswith("\n") else "\n")
        starts = []
        for skeleton in present:
            needle = "\n" + skeleton + "\n"
            found = framed.find(needle)
            while found >= 0:
                starts.append(found)  # = the line's offset in `text`
                found = framed.find(needle, found + len(needle) - 1)
        return np.searchsorted(offsets, sorted(starts)).tolist()


# per X in a chunk: position, line, X=..( form, AC form (both None if the chunk has no form)
XWords = tuple[np.ndarray, np.ndarray, "np.ndarray | None", "np.ndarray | None"]


class ChunkScan:
    """One chunk of lines (each ending in LF), scanned once with numpy."""

    def __init__(self, text: str, skeletons: Skeletons, ignore_case: bool) -> None:
        self.text = text
        self.skeleton_text = text.translate(DIGITS_TO_NINE)
        self.skeleton_lines = self.skeleton_text.split("\n")
        self.skeletons = skeletons
        # latin-1 with replacement keeps one byte per character, so positions stay valid;
        # only plain (ASCII) lines are ever edited or decoded back.
        self.data = np.frombuffer(text.encode("latin-1", "replace") + PAD, dtype=np.uint8)
        self.size = len(text)
        core = self.data[: self.size]
        ends = np.flatnonzero(core == 10) + 1
        if not text.endswith("\n"):  # the file's last line, without line end
            ends = np.append(ends, self.size)
        self.offsets = np.concatenate(([0], ends))
        self.lines = len(ends)
        self.ignore_case = ignore_case
        self._not_plain: dict[Variant, list[int]] = {}
        self._x_words: XWords | None = None
        self.g_at = np.flatnonzero((core | 32) == ord("g") if ignore_case else core == ord("G"))
        first, second, third = (self.data[self.g_at + k] for k in (1, 2, 3))
        short = _in(first, 48, 51) & _ends(second)
        padded = (first == 48) & _in(second, 48, 51) & _ends(third)
        self.g_digit = np.where(padded, second, first)
        bad = self.g_at[~(short | padded)]
        self.bad_g = sorted(set(self._line_of(bad).tolist())) if bad.size else []

    def _line_of(self, positions: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.offsets, positions, side="right") - 1

    def run_end(self, start: int, end: int, variant: Variant) -> int:
        """The end of the plain run starting at line `start` (at most `end`)."""
        not_plain = self._not_plain.get(variant)
        if not_plain is None:
            not_plain = self._not_plain[variant] = self.skeletons.not_plain(
                self.skeleton_text, self.skeleton_lines, self.offsets, variant
            )
        for blockers in (not_plain, self.bad_g):
            index = bisect_left(blockers, start)
            if index < len(blockers):
                end = min(end, blockers[index])
        return end

    def last_motion(self, start: int, end: int) -> str | None:
        """The digit of the last G0..G3 in lines [start, end), or None."""
        lo, hi = np.searchsorted(self.g_at, self.offsets[[start, end]])
        return chr(int(self.g_digit[hi - 1])) if hi > lo else None

    def _all_x_words(self) -> XWords:
        if self._x_words is None:
            core = self.data[: self.size]
            xs = np.flatnonzero((core | 32) == ord("x") if self.ignore_case else core == ord("X"))
            form = self.data[xs + 1] == ord("=")  # in a plain line: X=AC( or X=IC(
            absolute = None
            if form.any():
                absolute = form & ((self.data[xs + 2] | 32) == ord("a"))
            else:
                form = None
            self._x_words = (xs, self._line_of(xs), form, absolute)
        return self._x_words

    def x_words(self, start: int, end: int) -> tuple[np.ndarray, np.ndarray | None,
                                                      np.ndarray | None]:
        """The X words of plain lines [start, end): their lines, whether each is an
        `X=AC(..)`/`X=IC(..)` form, and whether that form is AC (None, None: no forms)."""
        _, lines, form, absolute = self._all_x_words()
        lo, hi = np.searchsorted(lines, (start, end))
        if form is None or not form[lo:hi].any():
            return lines[lo:hi], None, None
        return lines[lo:hi], form[lo:hi], absolute[lo:hi]

    def run_text(self, start: int, end: int) -> str:
        return self.text[int(self.offsets[start]) : int(self.offsets[end])]

    def line(self, index: int) -> str:
        return self.run_text(index, index + 1)

    def shifted_values(self, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The X values that shift with `factors` per line: where each value's address (or
        the "(" of `X=AC(`) is, and its factor."""
        xs, lines, form, _ = self._all_x_words()
        factor = factors[lines]
        keep = factor != 0
        if form is not None:  # the value of X=AC(..) starts after its "(": the address
            xs = np.where(form, xs + 4, xs)
        return xs[keep], factor[keep]

    def shift(
        self, factors: np.ndarray, shifters: Callable[[int], Shifter], base: Decimal
    ) -> Shifted:
        """Shift the X values of every line by `base * factors[line]`."""
        xs, factor = self.shifted_values(factors)
        out = self.data[: self.size].copy()
        done = table_shift(self.data, xs, factor, base, out)
        return Shifted(out.tobytes().decode("latin-1"), self.offsets, xs[~done].tolist(),
                       factor[~done].tolist(), shifters)


class Shifted:
    """A shifted chunk: the table-shifted text plus the values left to the exact path."""

    def __init__(self, text: str, starts: np.ndarray, rest: list[int], factors: list[int],
                 shifters: Callable[[int], Shifter]) -> None:
        self.text = text
        self.starts = starts
        self.rest = rest
        self.factors = factors
        self.shifters = shifters

    def run(self, start: int, end: int) -> str:
        first, last = int(self.starts[start]), int(self.starts[end])
        lo, hi = bisect_left(self.rest, first), bisect_left(self.rest, last)
        if lo == hi:
            return self.text[first:last]
        pieces, position = [], first
        for index in range(lo, hi):
            match = NUMBER.match(self.text, self.rest[index] + 1)
            pieces.append(self.text[position : match.start()])
            pieces.append(self.shifters(self.factors[index])(match.group()))
            position = match.end()
        pieces.append(self.text[position:last])
        return "".join(pieces)


class Values:
    """Where the values after some addresses end, their decimals and signs: what the table
    shift needs besides the shift (plan.py keeps it for a master's values)."""

    def __init__(self, data: np.ndarray, xs: np.ndarray) -> None:
        window = sliding_window_view(data, WINDOW)[xs + 1]  # the characters after each X
        numeric = ((window >= 48) & (window <= 57)) | (window == 46) | (window == 45) | \
            (window == 43)
        self.length = np.argmin(numeric, axis=1)  # the value's length: first non-number
        points = window == 46
        point = np.argmax(points, axis=1)
        has_point = points[np.arange(xs.size), point]
        decimals = self.length - point - 1
        self.scale = np.clip(decimals, 0, TABLE_PLACES - 1)
        # could be done by the tables: a point, and no more decimals than the tables know (a
        # value with more would get its shift at the wrong decimal place)
        self.covered = has_point & (point < self.length) & (decimals < TABLE_PLACES)
        self.last = xs + self.length  # position of each value's last character
        self.negative = window[:, 0] == 45 if xs.size else np.zeros(0, dtype=bool)


def table_shift(
    data: np.ndarray, xs: np.ndarray, factor: np.ndarray, base: Decimal, out: np.ndarray,
    values: Values | None = None,
) -> np.ndarray:
    """Last-digit arithmetic for every X value it covers; True where it did the value."""
    done = np.zeros(xs.size, dtype=bool)
    if xs.size == 0:
        return done
    if values is None:
        values = Values(data, xs)
    scale = values.scale
    units_of, digits_of = _tables(base)
    digits = digits_of[scale]
    rows = np.flatnonzero(values.covered & (digits > 0))
    if rows.size == 0:
        return done
    last = values.last[rows]
    negative = values.negative[rows]
    units = units_of[scale[rows]] * factor[rows]
    units = np.where(negative, -units, units)  # a negative value: its magnitude shrinks
    digits = digits[rows]
    widths = [int(digits[0])] if digits.min() == digits.max() else np.unique(digits).tolist()
    for width in widths:  # mostly one: all values have the same number of decimals
        group = np.flatnonzero(digits == width) if len(widths) > 1 else np.arange(rows.size)
        ends = last[group]
        low = data[ends].astype(np.int64) - 48
        for place in range(1, width):
            low += (data[ends - place].astype(np.int64) - 48) * _POWERS[place]
        new = low + units[group]
        # a carry or borrow, or a negative value reaching zero (-0.000): the exact path
        ok = (new >= 0) & (new < _POWERS[width]) & ~(negative[group] & (new == 0))
        ends, new = ends[ok], new[ok]
        for place in range(width):
            out[ends - place] = new % 10 + 48
            new //= 10
        done[rows[group[ok]]] = True
    return done


def _in(char: np.ndarray, low: int, high: int) -> np.ndarray:
    return (char >= low) & (char <= high)


def _ends(char: np.ndarray) -> np.ndarray:
    return ~(_in(char, 48, 57) | (char == 46))


_TABLE_CACHE: dict[Decimal, tuple[np.ndarray, np.ndarray]] = {}


def _tables(base: Decimal) -> tuple[np.ndarray, np.ndarray]:
    """Per number of decimals: the base shift in units of the last decimal, and how many
    trailing digits to add it to (0: not covered, the exact path takes those values)."""
    tables = _TABLE_CACHE.get(base)
    if tables is None:
        places = places_needed(base)
        units = np.zeros(TABLE_PLACES, dtype=np.int64)
        digits = np.zeros(TABLE_PLACES, dtype=np.int64)
        for scale in range(max(places, 1), TABLE_PLACES):
            value = int(base.scaleb(scale, EXACT))
            width = len(str(abs(2 * value)))  # room for diameter-mode (2x) shifts
            if width + 1 <= scale:
                units[scale], digits[scale] = value, min(scale, width + 2)
        if len(_TABLE_CACHE) > 64:
            _TABLE_CACHE.clear()
        tables = _TABLE_CACHE[base] = (units, digits)
    return tables

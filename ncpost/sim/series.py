"""Series CSV files (`part,dimension[,gauge_error][,event][,noise_free]`): strict reading, clear
errors.

A series of several features per part has a `feature` column (`part,feature,dimension,...`,
one row per part and feature): each feature's rows are a series of their own, read by name.

`event` names a process event that happened before that part was ground (empty: none);
`noise_free` is the part's uncompensated size without the part scatter, which a generator knows
and the bench's causal bound is told.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_writer
from ncpost.names import FEATURE_NAME, FEATURE_RULE
from ncpost.process_events import KINDS, EventKind


@dataclass(frozen=True)
class Series:
    """What each part would measure without compensation, plus any transient gauge error."""

    parts: tuple[int, ...]
    dimension: tuple[float, ...]
    gauge_error: tuple[float, ...]
    source: str = "<series>"
    # per part, the event before it (None: none); empty: the series has no event column
    events: tuple[EventKind | None, ...] = ()
    noise_free: tuple[float, ...] | None = None

    def __len__(self) -> int:
        return len(self.parts)

    def event(self, i: int) -> EventKind | None:
        return self.events[i] if self.events else None

    def head(self, n: int) -> Series:
        return replace(self, parts=self.parts[:n], dimension=self.dimension[:n],
                       gauge_error=self.gauge_error[:n], events=self.events[:n],
                       noise_free=None if self.noise_free is None else self.noise_free[:n])


def _number(text: str, column: str, source: str, line: int) -> float:
    try:
        value = float(text)
    except ValueError:
        raise BadInput(f"column '{column}': '{text}' is not a number", source=source,
                       line=line) from None
    if not math.isfinite(value):
        raise BadInput(f"column '{column}': '{text}' is not a finite number", source=source,
                       line=line)
    return value



COLUMNS = ("part", "feature", "dimension", "gauge_error", "event", "noise_free")


def _rows(text: str, source: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of each row, strictly: a stray or unclosed quote is an error,
    not a field silently glued to the next lines."""
    reader = csv.reader(text.splitlines(), strict=True)
    try:
        for row in reader:
            yield reader.line_num, row
    except csv.Error as exc:
        raise BadInput(f"not valid CSV: {exc}", source=source, line=reader.line_num) from None


def _header(row: list[str], source: str) -> dict[str, int]:
    """Column name -> index; a repeated or unknown column is refused: the reader would use one
    copy and drop the other, or silently ignore a misspelt `gauge_error`."""
    header = [h.strip() for h in row]
    for column in ("part", "dimension"):
        if column not in header:
            raise BadInput(f"missing column '{column}' (header is: {','.join(header)})",
                           source=source, line=1)
    index: dict[str, int] = {}
    for i, name in enumerate(header):
        if name in index:
            raise BadInput(f"column {name!r} appears twice (header is: {','.join(header)})",
                           source=source, line=1)
        if name not in COLUMNS:
            raise BadInput(f"unknown column {name!r} (known: {', '.join(COLUMNS)})",
                           source=source, line=1)
        index[name] = i
    return index


def series_features(text: str, source: str = "<series>") -> tuple[str, ...]:
    """The features of a series with a `feature` column, in the order they first come; ()
    for a series of one feature."""
    rows = _rows(text, source)
    header = [h.strip() for h in next(rows, (1, []))[1]]
    if "feature" not in header:
        return ()
    column = header.index("feature")
    names: dict[str, None] = {}
    for line_no, row in rows:
        if not row or all(not cell.strip() for cell in row):
            continue
        name = row[column].strip() if column < len(row) else ""
        if not FEATURE_NAME.fullmatch(name):
            raise BadInput(f"column 'feature': {name!r} is not a feature name ({FEATURE_RULE})",
                           source=source, line=line_no)
        names.setdefault(name)
    return tuple(names)


def parse_series(text: str, source: str = "<series>", feature: str | None = None) -> Series:
    """The series in `text`; of one feature's rows where it has a `feature` column (then
    `feature` is required). A series without that column is the series of any feature."""
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise BadInput("empty file: expected a header 'part,dimension'", source=source)
    rows = _rows(text, source)
    index = _header(next(rows)[1], source)
    if "feature" in index:
        known = series_features(text, source)
        if feature is None or feature not in known:
            asked = "" if feature is None else f"no rows of feature {feature!r}; "
            raise BadInput(f"{asked}the series has several features ({', '.join(known)}): "
                           "give one (--feature NAME)", source=source)
    has_error = "gauge_error" in index
    parts: list[int] = []
    dims: list[float] = []
    errors: list[float] = []
    events: list[EventKind | None] = []
    noise_free: list[float] = []
    for line_no, row in rows:
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(index):
            raise BadInput(f"expected {len(index)} fields, found {len(row)}", source=source,
                           line=line_no)
        if "feature" in index and row[index["feature"]].strip() != feature:
            continue
        part_text = row[index["part"]].strip()
        if not part_text.isdigit() or int(part_text) < 1:
            raise BadInput(f"column 'part': '{part_text}' is not a positive whole number",
                           source=source, line=line_no)
        part = int(part_text)
        if parts and part <= parts[-1]:
            kind = "duplicate" if part in parts else "non-increasing"
            raise BadInput(f"{kind} part number {part} (after {parts[-1]})", source=source,
                           line=line_no)
        parts.append(part)
        dims.append(_number(row[index["dimension"]].strip(), "dimension", source, line_no))
        gauge = row[index["gauge_error"]].strip() if has_error else ""
        errors.append(_number(gauge, "gauge_error", source, line_no) if gauge else 0.0)
        if "event" in index:
            events.append(_event(row[index["event"]].strip(), source, line_no))
        if "noise_free" in index:
            noise_free.append(_number(row[index["noise_free"]].strip(), "noise_free", source,
                                      line_no))
    if not parts:
        raise BadInput("no data rows after the header", source=source)
    return Series(tuple(parts), tuple(dims), tuple(errors), source, tuple(events),
                  tuple(noise_free) if "noise_free" in index else None)


def _event(text: str, source: str, line: int) -> EventKind | None:
    if not text:
        return None
    if text not in KINDS:
        raise BadInput(f"column 'event': '{text}' is not an event (known: {', '.join(KINDS)})",
                       source=source, line=line)
    return EventKind(text)


def _read(path: Path) -> str:
    """The file's text; UTF-8, with or without the byte order mark a spreadsheet writes."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BadInput(f"cannot read series: {exc.strerror or exc}", source=path) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise BadInput(f"not UTF-8 text: byte 0x{data[exc.start]:02x}", source=path,
                       line=line) from None


def load_series(path: str | Path, feature: str | None = None) -> Series:
    """A series file; `feature`: that feature's rows of a series with a `feature` column."""
    path = Path(path)
    return parse_series(_read(path), str(path), feature)


def load_feature_series(path: str | Path) -> dict[str, Series]:
    """Every feature's series of a file with a `feature` column, in the file's order."""
    path = Path(path)
    text = _read(path)
    names = series_features(text, str(path))
    if not names:
        raise BadInput("no column 'feature': a series of one feature", source=path)
    return {name: parse_series(text, str(path), name) for name in names}


def write_series(path: str | Path, series: Series) -> None:
    with atomic_writer(path, mode="w") as handle:  # never a partial series on a full disk
        writer = csv.writer(handle, lineterminator="\n")
        with_error = any(series.gauge_error)
        with_events = any(series.events)
        truth = series.noise_free
        writer.writerow(["part", "dimension"] + (["gauge_error"] if with_error else [])
                        + (["event"] if with_events else [])
                        + (["noise_free"] if truth is not None else []))
        for i, (part, dim) in enumerate(zip(series.parts, series.dimension, strict=True)):
            writer.writerow([part, repr(dim)]
                            + ([repr(series.gauge_error[i])] if with_error else [])
                            + ([series.event(i) or ""] if with_events else [])
                            + ([repr(truth[i])] if truth is not None else []))


def write_feature_series(path: str | Path, series: Mapping[str, Series]) -> None:
    """Several features' series in one file, one row per part and feature, part by part
    (the features of a part in the mapping's order); every feature has the same parts. A
    column is written when any feature has it (`gauge_error` 0, `event` empty elsewhere)."""
    if len({s.parts for s in series.values()}) != 1:
        raise ValueError("every feature's series must have the same parts")
    used = ["dimension"]
    used += ["gauge_error"] if any(any(s.gauge_error) for s in series.values()) else []
    used += ["event"] if any(any(s.events) for s in series.values()) else []
    with_truth = all(s.noise_free is not None for s in series.values())
    used += ["noise_free"] if with_truth else []
    with atomic_writer(path, mode="w") as handle:  # never a partial series on a full disk
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["part", "feature", *used])
        first = next(iter(series.values()))
        for i, part in enumerate(first.parts):
            for name, one in series.items():
                cells = {"dimension": repr(one.dimension[i]),
                         "gauge_error": repr(one.gauge_error[i]),
                         "event": one.event(i) or "",
                         "noise_free": repr(one.noise_free[i]) if with_truth else ""}
                writer.writerow([part, name, *(cells[c] for c in used)])

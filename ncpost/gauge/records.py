"""ND 28x counter lines and measurement-record files: pure parsing and formatting, no I/O.

The counter sends no checksum, so the frame is the only defence against a corrupted line:
anything that is not exactly a record is a typed error, never a guessed number.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from decimal import ROUND_HALF_UP, Decimal, InvalidOperation
from pathlib import Path
from typing import Any, Literal

from ncpost.errors import BadInput
from ncpost.names import FEATURE_NAME, FEATURE_RULE
from ncpost.numbers import dec

STX = b"\x02"  # asks the counter for one line
DC1 = b"\x11"  # XON: resume output
DC3 = b"\x13"  # XOFF: pause output
TERMINATOR = b"\r\n"
BODY_LENGTH = 15  # sign, 10-character value, blank, unit, status, series
LINE_LENGTH = BODY_LENGTH + len(TERMINATOR)
VALUE_WIDTH = 10
MM_PER_INCH = Decimal("25.4")

Unit = Literal["mm", "inch"]
UNIT_CHARS: dict[str, Unit | None] = {" ": "mm", '"': "inch", "?": None}
STATUS_CHARS = "<>= "  # below, above, within the counter's sorting limits; blank: none
# The series character (column 15) and what a line of it holds: one declaration for the
# grammar and for the messages that name it
SERIES_NAMES = {"S": "the series' minimum", "A": "actual", "G": "the series' maximum",
                "D": "the series' max - min", " ": "single"}
SERIES_CHARS = "".join(SERIES_NAMES)  # "SAGD "
ErrorKind = Literal["unterminated", "overlong", "short", "non-ascii", "garbled"]

_VALUE = re.compile(r" *[0-9]+(\.[0-9]+)?")


def raw_text(data: bytes) -> str:
    """Printable form of a received line: CR LF dropped, anything not ASCII shown as \\xNN."""
    return data.removesuffix(TERMINATOR).decode("ascii", errors="backslashreplace")


class RecordError(ValueError):
    """A line that is not a counter record; `kind` says how, for counting and for the file name."""

    def __init__(self, kind: ErrorKind, detail: str, data: bytes) -> None:
        self.kind = kind
        self.detail = detail
        self.data = bytes(data)
        super().__init__(f"{kind}: {detail}")

    @property
    def raw(self) -> str:
        return raw_text(self.data)


@dataclass(frozen=True)
class Reading:
    """One counter record. `value` is None for a fault record (`?`): a fault is never a number."""

    raw: str
    value: Decimal | None
    unit: Unit | None
    status: str
    series: str

    @property
    def fault(self) -> bool:
        return self.value is None

    def value_in(self, unit: Unit) -> Decimal:
        """The value converted to `unit` (inch to mm is exact; mm to inch keeps 2 more decimals)."""
        if self.value is None or self.unit is None:
            raise ValueError("a fault record has no value")
        return convert(self.value, self.unit, unit)


def convert(value: Decimal, unit: Unit, to: Unit) -> Decimal:
    if unit == to:
        return value
    if unit == "inch":
        return value * MM_PER_INCH
    exponent = min(value.as_tuple().exponent, 0)  # type: ignore[operator]
    return (value / MM_PER_INCH).quantize(Decimal(1).scaleb(exponent - 2), ROUND_HALF_UP)


def parse_line(data: bytes) -> Reading:
    """Parse one line exactly as the counter frames it, CR LF included; RecordError otherwise."""
    if not data.endswith(TERMINATOR):
        if len(data) > LINE_LENGTH:
            raise RecordError("overlong", f"{len(data)} bytes without CR LF", data)
        raise RecordError("unterminated", f"no CR LF after {len(data)} bytes", data)
    body = data[: -len(TERMINATOR)]
    if len(body) > BODY_LENGTH:
        raise RecordError("overlong", f"{len(body)} characters before CR LF, a record has "
                          f"{BODY_LENGTH}", data)
    for column, byte in enumerate(body, start=1):
        if byte > 0x7F:
            raise RecordError("non-ascii", f"byte 0x{byte:02x} in column {column}", data)
        if byte < 0x20 or byte == 0x7F:
            raise RecordError("garbled", f"control character 0x{byte:02x} in column {column}",
                              data)
    if len(body) < BODY_LENGTH:
        raise RecordError("short", f"{len(body)} characters before CR LF, a record has "
                          f"{BODY_LENGTH}", data)
    text = body.decode("ascii")
    sign, field, blank, unit_char, status, series = (
        text[0], text[1:11], text[11], text[12], text[13], text[14])
    if blank != " ":
        raise RecordError("garbled", f"column 12 is '{blank}', not a blank", data)
    if unit_char not in UNIT_CHARS:
        raise RecordError("garbled", f"unit character '{unit_char}' (column 13) is not "
                          "a blank, '\"' or '?'", data)
    if status not in STATUS_CHARS:
        raise RecordError("garbled", f"status character '{status}' (column 14) is not "
                          "'<', '>', '=' or a blank", data)
    if series not in SERIES_CHARS:
        raise RecordError("garbled", f"series character '{series}' (column 15) is not "
                          "S, A, G, D or a blank", data)
    unit = UNIT_CHARS[unit_char]
    if unit is None:  # what a fault record carries in its value field means nothing
        return Reading(text, None, None, status, series)
    if sign not in "+-":
        raise RecordError("garbled", f"sign '{sign}' (column 1) is not '+' or '-'", data)
    if not _VALUE.fullmatch(field):
        raise RecordError("garbled", f"value field '{field}' is not a right-aligned number",
                          data)
    value = Decimal(field.strip())
    return Reading(text, -value if sign == "-" else value, unit, status, series)


def _value_field(value: Decimal | float | int | str, decimals: int) -> tuple[str, str]:
    try:
        number = dec(value).quantize(Decimal(1).scaleb(-decimals), ROUND_HALF_UP)
    except (InvalidOperation, ValueError):
        number = Decimal("NaN")
    if not number.is_finite():
        raise ValueError(f"'{value}' is not a number the counter can show")
    digits = f"{abs(number):f}"
    if len(digits) > VALUE_WIDTH:
        raise ValueError(f"{value} does not fit the counter's {VALUE_WIDTH}-character field")
    return ("-" if number < 0 else "+"), digits.rjust(VALUE_WIDTH)


def format_line(value: Decimal | float | int | str, *, unit: Unit = "mm", status: str = "=",
                series: str = "A", decimals: int = 4) -> bytes:
    """The line a counter sends for `value`: `+    9.4362  =A` CR LF."""
    if len(status) != 1 or status not in STATUS_CHARS:
        raise ValueError(f"status must be one of '<', '>', '=', ' ', not {status!r}")
    if len(series) != 1 or series not in SERIES_CHARS:
        raise ValueError(f"series must be one of S, A, G, D, ' ', not {series!r}")
    unit_char = next(char for char, name in UNIT_CHARS.items() if name == unit)
    sign, field = _value_field(value, decimals)
    return f"{sign}{field} {unit_char}{status}{series}".encode("ascii") + TERMINATOR


def fault_line(value: Decimal | float | int | str | None = None, *, series: str = "A",
               decimals: int = 4) -> bytes:
    """A `?` fault record; the value field, if given, is what the display held (not a reading)."""
    sign, field = ("+", " " * VALUE_WIDTH) if value is None else _value_field(value, decimals)
    return f"{sign}{field} ? {series}".encode("ascii") + TERMINATOR


class LineBuffer:
    """Cuts a byte stream into frames at CR LF, whatever the chunks it arrives in.

    A run of more than `keep` bytes without CR LF comes out as one overlong frame (its first
    `keep` bytes), and the rest of it up to the next CR LF is skipped, so noise never grows memory
    and never swallows the next good line.
    """

    def __init__(self, keep: int = 80) -> None:
        if keep <= LINE_LENGTH:
            raise ValueError(f"keep must exceed {LINE_LENGTH}")
        self._keep = keep
        self._data = bytearray()
        self._skipping = False

    def feed(self, chunk: bytes) -> list[bytes]:
        self._data += chunk
        frames: list[bytes] = []
        while True:
            end = self._data.find(TERMINATOR)
            if self._skipping:
                if end < 0:
                    self._keep_tail_cr()
                    return frames
                del self._data[: end + len(TERMINATOR)]
                self._skipping = False
                continue
            if end >= 0 and end + len(TERMINATOR) <= self._keep:
                frames.append(bytes(self._data[: end + len(TERMINATOR)]))
                del self._data[: end + len(TERMINATOR)]
                continue
            if end >= 0 or len(self._data) >= self._keep:
                frames.append(bytes(self._data[: self._keep]))
                self._skipping = True
                continue
            return frames

    def _keep_tail_cr(self) -> None:
        # a CR at the end may be the first half of the CR LF that ends the skipped run
        self._data = bytearray(b"\r") if self._data.endswith(b"\r") else bytearray()

    @property
    def pending(self) -> bool:
        """Bytes of an unfinished line are waiting for the rest of it."""
        return bool(self._data) and not self._skipping

    def take_partial(self) -> bytes | None:
        """Give up on the unfinished line (it went stale): its bytes, or None if there are none."""
        partial = bytes(self._data) if self.pending else None
        self._data.clear()
        self._skipping = False
        return partial


# --- measurement-record files (docs/interface.md 3.1) ------------------------------------------

RECORD_NAME = re.compile(r"(?P<seq>[0-9]{10})-(?P<part>[0-9]+)\.json")
REJECTED_NAME = re.compile(r"(?P<seq>[0-9]{10})-(?P<kind>[a-z-]+)\.json")
REJECTED_DIR = "rejected"


def record_name(seq: int, part: int) -> str:
    """Sequence first, so that lexical order is arrival order, re-measures included."""
    return f"{seq:010d}-{part:06d}.json"


def rejected_name(seq: int, kind: str) -> str:
    return f"{seq:010d}-{kind}.json"


def format_timestamp(moment: datetime) -> str:
    """UTC with milliseconds and a Z, as docs/interface.md's example: 2026-12-14T10:31:02.120Z."""
    utc = moment.astimezone(UTC).replace(tzinfo=None)  # isoformat: 4-digit years, not strftime's
    return utc.isoformat(timespec="milliseconds") + "Z"


@dataclass(frozen=True)
class MeasurementRecord:
    """One reading as a file: accepted into the inbox, or kept in rejected/ with the reason.

    `part` of a rejected reading is its part's number where the line stood for a part (free
    mode, or an implausible answer in request mode: see `listener.rejection_uses_part`), so the
    next part is numbered on; otherwise the number the part would have had, left for the retry.
    """

    part: int
    dimension: Decimal | None
    unit: Unit
    gauge: str
    measured_at: datetime
    raw: str
    rejected: str | None = None
    # the part's feature this reading is of; None: the profile has no [[feature]] tables, and
    # the record file says none (as before features)
    feature: str | None = None

    @property
    def rejected_kind(self) -> str | None:
        return None if self.rejected is None else self.rejected.split(":", 1)[0]

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "part": self.part,
            **({} if self.feature is None else {"feature": self.feature}),
            # a <= 12-digit decimal survives the float's shortest repr exactly
            "dimension": None if self.dimension is None else float(self.dimension),
            "unit": self.unit,
            "gauge": self.gauge,
            "measured_at": format_timestamp(self.measured_at),
            "raw": self.raw,
        }
        if self.rejected is not None:
            data["rejected"] = self.rejected
        return data

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), ensure_ascii=False) + "\n"

    def file_name(self, seq: int) -> str:
        kind = self.rejected_kind
        return record_name(seq, self.part) if kind is None else rejected_name(seq, kind)


# Bounds of a record file: whatever a hand or a hostile writer drops into the inbox, reading it
# never hangs, overflows or recurses, and every value that reaches the store and the law is sane.
MAX_RECORD_BYTES = 65536  # a listener's record is about 200 bytes
MAX_PART = 999_999_999  # nine digits: a part a second for 31 years
MAX_DIMENSION = Decimal(10_000)  # mm (or inch): no part on a grinder is larger
MAX_NUMBER_CHARS = 40  # a number's text in the JSON (a 5000-digit number is not a reading)
MAX_TEXT = {"unit": 8, "gauge": 256, "measured_at": 64, "raw": 1024, "rejected": 1024}


class RecordFileError(BadInput):
    """A record file that is not a record; `part` is its part number if that much was readable
    (so a gap before the next decided part can say a bad record came for it)."""

    part: int | None = None


class _Number:
    """A JSON number token that is not a value: too many characters, or NaN/Infinity."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __str__(self) -> str:
        if len(self.text) > MAX_NUMBER_CHARS:
            return f"a {len(self.text)}-character number"
        return f"'{self.text}'"


def _json_int(text: str) -> int | _Number:
    return _Number(text) if len(text) > MAX_NUMBER_CHARS else int(text)


def _json_float(text: str) -> Decimal | _Number:
    return _Number(text) if len(text) > MAX_NUMBER_CHARS else Decimal(text)


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    found: dict[str, Any] = {}
    for key, value in pairs:
        if key in found:  # json.loads would silently keep the last one
            raise _DuplicateKey(key)
        found[key] = value
    return found


class _DuplicateKey(Exception):
    def __init__(self, key: str) -> None:
        self.key = key


def _part(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | _Number):
        raise ValueError("must be a whole number")
    if isinstance(value, _Number) or not 1 <= value <= MAX_PART:
        raise ValueError(f"{value} is not a part number from 1 to {MAX_PART}")
    return value


def _dimension(value: Any) -> Decimal | None:
    if value is None:
        return None  # allowed for a rejected reading only: checked with `rejected`
    if isinstance(value, bool) or not isinstance(value, int | Decimal | _Number):
        raise ValueError("must be a number")
    if isinstance(value, _Number) or not Decimal(value).is_finite():
        raise ValueError(f"{value} is not a finite number of at most {MAX_NUMBER_CHARS} "
                         "characters")
    number = Decimal(value)
    if number.copy_abs() > MAX_DIMENSION:  # copy_abs: exact, never overflows
        raise ValueError(f"{number} is beyond +-{MAX_DIMENSION}")
    return number


def _text(key: str) -> Any:
    def check(value: Any) -> str:
        if not isinstance(value, str):
            raise ValueError("must be a string")
        if len(value) > MAX_TEXT[key]:
            raise ValueError(f"a {len(value)}-character string; at most {MAX_TEXT[key]}")
        return value
    return check


def _unit(value: Any) -> Unit:
    text = _text("unit")(value)
    if text not in ("mm", "inch"):
        raise ValueError(f"'{text}' is not mm or inch")
    return text  # type: ignore[return-value]


def _moment(value: Any) -> datetime:
    text = _text("measured_at")(value)
    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"'{text}' is not an ISO 8601 time") from None
    if moment.tzinfo is None:
        raise ValueError("the time must say its zone (e.g. end in Z)")
    try:
        return moment.astimezone(UTC)
    except OverflowError:  # 0001-01-01T00:00:00+14:00 is before year 1 in UTC
        raise ValueError(f"'{text}' is not a time that exists in UTC") from None


def _feature(value: Any) -> str | None:
    if value is None:
        return None  # absent: the profile's first feature
    if not isinstance(value, str):
        raise ValueError("must be a string")
    if not FEATURE_NAME.fullmatch(value):
        raise ValueError(f"{value[:40]!r} is not a feature name ({FEATURE_RULE})")
    return value


def _rejected(value: Any) -> str | None:
    if value is None:
        return None
    text = _text("rejected")(value)
    if not text.strip():
        raise ValueError("must say why the reading was rejected (it is empty)")
    return text


# One declaration drives the checks: key -> (required, check), in the documented order, so the
# first missing or bad key is the one named.
_FIELDS: dict[str, tuple[bool, Any]] = {
    "part": (True, _part),
    "feature": (False, _feature),
    "dimension": (True, _dimension),
    "unit": (True, _unit),
    "gauge": (True, _text("gauge")),
    "measured_at": (True, _moment),
    "raw": (True, _text("raw")),
    "rejected": (False, _rejected),
}


def _load_json(text: str, source: str | Path) -> Any:
    if len(text) > MAX_RECORD_BYTES:
        raise RecordFileError(f"{len(text)} characters; a record has at most "
                              f"{MAX_RECORD_BYTES}", source=source)
    try:
        return json.loads(text, parse_int=_json_int, parse_float=_json_float,
                          parse_constant=_Number, object_pairs_hook=_json_object)
    except json.JSONDecodeError as exc:
        raise RecordFileError(f"not valid JSON: {exc.msg}", source=source,
                              line=exc.lineno) from None
    except RecursionError:
        raise RecordFileError("not valid JSON: nested too deep", source=source) from None
    except _DuplicateKey as exc:
        raise RecordFileError("the key appears twice", source=source, key=exc.key) from None


def parse_record(text: str, source: str | Path = "<record>",
                 features: Sequence[str] | None = None) -> MeasurementRecord:
    """Read a record file strictly (the inbox also takes files dropped by hand): every key
    bounded; RecordFileError naming the file and the key otherwise.

    `features`: the profile's feature names. A record without `feature` is then for the first,
    and a feature not among them is a bad record; without `features` the key is only checked
    for its form."""
    data = _load_json(text, source)
    if not isinstance(data, dict):
        raise RecordFileError("a record must be a JSON object", source=source)
    unknown = sorted(set(data) - set(_FIELDS))
    values: dict[str, Any] = {}
    try:
        for key, (required, check) in _FIELDS.items():
            if key not in data and required:
                raise RecordFileError("missing key", source=source, key=key)
            try:
                values[key] = check(data.get(key))
            except ValueError as exc:
                raise RecordFileError(str(exc), source=source, key=key) from None
        if unknown:
            raise RecordFileError("unknown key", source=source, key=unknown[0])
        if values["dimension"] is None and values["rejected"] is None:
            raise RecordFileError("must be a number (null only in a rejected reading)",
                                  source=source, key="dimension")
        feature = values["feature"]
        if features:
            if feature is None:
                feature = features[0]
            elif feature not in features:
                raise RecordFileError(f"unknown feature {feature!r} (the profile's features: "
                                      f"{', '.join(features)})", source=source, key="feature")
    except RecordFileError as exc:
        exc.part = values.get("part")
        raise
    return MeasurementRecord(values["part"], values["dimension"], values["unit"],
                             values["gauge"], values["measured_at"], values["raw"],
                             values["rejected"], feature)

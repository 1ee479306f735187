"""The keys an output kind takes, declared once: each key's type, bounds and meaning drive the
check, its error message and the documentation's key table.

An output kind is a frozen dataclass whose fields are declared with `key(...)`; `check` turns a
raw TOML value into the field's value or raises `KeyProblem` with the rule the value broke.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Any


class KeyProblem(ValueError):
    """A value a key does not take; the message says what the key needs."""


@dataclass(frozen=True)
class Whole:
    """A whole number (a tool, an offset number) within bounds."""

    ge: int | None = None
    le: int | None = None

    def rule(self) -> str:
        if self.ge is not None and self.le is not None:
            return f"a whole number {self.ge}..{self.le}"
        if self.ge is not None:
            return f"a whole number >= {self.ge}"
        return "a whole number"

    def check(self, raw: object) -> int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise KeyProblem(f"must be {self.rule()}")
        if (self.ge is not None and raw < self.ge) or (self.le is not None and raw > self.le):
            raise KeyProblem(f"must be {self.rule()}")
        return raw


@dataclass(frozen=True)
class Seconds:
    """A positive, finite time in seconds."""

    def rule(self) -> str:
        return "seconds > 0"

    def check(self, raw: object) -> float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise KeyProblem(f"must be {self.rule()}")
        if not math.isfinite(raw) or raw <= 0:
            raise KeyProblem(f"must be {self.rule()}")
        return float(raw)


@dataclass(frozen=True)
class Exact:
    """An exact decimal value (a length in the profile's unit): a TOML number or a string.

    A TOML float is taken as the decimal it was written as (`0.1` is 0.1, not the binary
    float nearest to it), so a value in the profile reaches the control digit for digit."""

    max_digits: int = 20

    def rule(self) -> str:
        return f"a finite decimal number of at most {self.max_digits} digits"

    def check(self, raw: object) -> Decimal:
        if isinstance(raw, bool) or not isinstance(raw, int | float | str):
            raise KeyProblem(f"must be {self.rule()}")
        try:
            value = Decimal(repr(raw)) if isinstance(raw, float) else Decimal(str(raw).strip())
        except InvalidOperation:
            raise KeyProblem(f"must be {self.rule()}") from None
        if not value.is_finite() or len(value.as_tuple().digits) > self.max_digits:
            raise KeyProblem(f"must be {self.rule()}")
        return value


@dataclass(frozen=True)
class Choice:
    """One of a closed set of names."""

    names: tuple[str, ...]
    meaning: str | None = None  # the rule in words, where the list is long

    def rule(self) -> str:
        return self.meaning or "one of " + ", ".join(repr(name) for name in self.names)

    def check(self, raw: object) -> str:
        if not isinstance(raw, str) or raw not in self.names:
            raise KeyProblem(f"must be {self.rule()}")
        return raw


@dataclass(frozen=True)
class Text:
    """A non-empty line of text matching `pattern` (a path, a file name)."""

    pattern: str
    meaning: str

    def rule(self) -> str:
        return self.meaning

    def check(self, raw: object) -> str:
        if not isinstance(raw, str) or not re.fullmatch(self.pattern, raw):
            raise KeyProblem(f"must be {self.rule()}")
        return raw


KeyType = Whole | Seconds | Exact | Choice | Text
REQUIRED = dataclasses.MISSING


def key(type_: KeyType, help: str, default: Any = REQUIRED) -> Any:
    """A dataclass field declared as an output key: its type, its meaning, its default
    (none: the key is required)."""
    return dataclasses.field(default=default, metadata={"key": type_, "help": help})


@dataclass(frozen=True)
class KeyInfo:
    """One declared key as the checker and the documentation read it."""

    name: str
    type: KeyType
    help: str
    default: Any

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> str:
        """`help (rule; default x)` or `(rule; required)`: the documentation's text."""
        tail = "required" if self.required else f"default {_shown(self.default)}"
        return f"{self.help} ({self.type.rule()}; {tail})"


def declared_keys(cls: type) -> tuple[KeyInfo, ...]:
    """The keys declared on the dataclass `cls`, in declaration order."""
    return tuple(
        KeyInfo(f.name, f.metadata["key"], f.metadata["help"], f.default)
        for f in dataclasses.fields(cls) if "key" in f.metadata
    )


def _shown(default: object) -> str:
    if default is None:
        return "none"
    if isinstance(default, float):
        return format(default, "g")
    return str(default)

"""The open registry of output kinds: a kind is a frozen dataclass registered under its name,
whose fields, declared with `keys.key`, are the keys its `[feature.output]` table takes.

`load_output` is the one place an output table is checked: the kind's declared keys drive the
check and its one-line messages (`feature.grind.output.tool must be a whole number >= 1 (got
0)`), and the documentation's key table is made from the same declaration.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ncpost.errors import BadInput
from ncpost.outputs.keys import KeyInfo, KeyProblem, declared_keys


class OutputKind(enum.StrEnum):
    PROGRAM = "program"  # the rewritten master program (the default)
    LINUXCNC = "linuxcnc"  # a tool's X offset in a running LinuxCNC's tool table
    OFFSET_PROGRAM = "offset-program"  # a short program that sets a wear offset


@dataclass(frozen=True, kw_only=True)
class OutputConfig:
    """A checked output table. Subclasses declare their keys as fields (`keys.key`)."""

    kind: ClassVar[OutputKind]
    help: ClassVar[str]

    def problem(self) -> tuple[str, str] | None:
        """A problem between keys, as (key, message), once each key alone is valid."""
        return None


# kind -> class, in registration order (the documentation's order)
OUTPUTS: dict[OutputKind, type[OutputConfig]] = {}


def register(cls: type[OutputConfig]) -> type[OutputConfig]:
    """Class decorator: make the output kind `cls.kind` known."""
    OUTPUTS[cls.kind] = cls
    return cls


def output_keys(kind: OutputKind) -> tuple[KeyInfo, ...]:
    return declared_keys(OUTPUTS[kind])


def _bad(where: str, name: str, problem: str) -> BadInput:
    return BadInput(problem, key=f"{where}.{name}")


def load_output(table: Mapping[str, Any], where: str) -> OutputConfig:
    """The output `table` (a `[feature.output]` TOML table, `{}` for the default) checked
    against its kind's declared keys; `where` names the table in messages
    (`feature.grind.output`). BadInput keyed `where.key` with the bad value."""
    raw_kind = table.get("kind", OutputKind.PROGRAM.value)
    try:
        kind = OutputKind(raw_kind) if isinstance(raw_kind, str) else None
    except ValueError:
        kind = None
    if kind is None or kind not in OUTPUTS:
        known = ", ".join(repr(k.value) for k in OUTPUTS)
        raise _bad(where, "kind", f"must be one of {known} (got {raw_kind!r})")
    cls = OUTPUTS[kind]
    keys = {info.name: info for info in declared_keys(cls)}
    for name in table:
        if name != "kind" and name not in keys:
            has = ", ".join(keys) or "no keys"
            raise _bad(where, name, f"unknown key for output kind {kind.value!r} (it takes: "
                                    f"{has}) (got {table[name]!r})")
    values: dict[str, Any] = {}
    for name, info in keys.items():
        if name not in table:
            if info.required:
                raise _bad(where, name, f"is required for output kind {kind.value!r}: "
                                        f"{info.describe()}")
            continue
        try:
            values[name] = info.type.check(table[name])
        except KeyProblem as problem:
            raise _bad(where, name, f"{problem} (got {table[name]!r})") from None
    config = cls(**values)
    clash = config.problem()
    if clash is not None:
        name, message = clash
        raise _bad(where, name, f"{message} (got {table.get(name)!r})")
    return config

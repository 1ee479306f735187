"""Helpers the G-code test modules share (this module holds no tests itself)."""

from __future__ import annotations

from collections.abc import Callable
from decimal import Decimal

import pytest

from ncpost.errors import BadInput
from ncpost.gcode import rewrite_lines
from ncpost.profile import profile_from_dict


def dialect_helpers(dialect: str, source: str) -> tuple[Callable[..., str], Callable[..., None]]:
    """`rewrite(text, offset, header, **nc)` and `refused(text, match, line, **nc)`."""

    def rewrite(text: str, offset: str = "0.004", header: str | None = None, **nc: object) -> str:
        profile = profile_from_dict({"nc": {"dialect": dialect, **nc}})
        lines = text.splitlines(keepends=True)
        return "".join(
            rewrite_lines(lines, Decimal(offset), profile, source=source, header=header)
        )

    def refused(text: str, match: str, line: int | None = None, **nc: object) -> None:
        with pytest.raises(BadInput, match=match) as info:
            rewrite(text, **nc)
        assert info.value.source == source
        if line is not None:
            assert info.value.line == line
            assert f"{source}:{line}" in info.value.one_line()

    return rewrite, refused

"""Helpers the G-code test modules share: a dialect's rewrite/refusal pair and LinuxCNC's own
interpreter (`rs274 -g`, the `rs274` fixture in tests/conftest.py) as the oracle."""

from __future__ import annotations

import os
import re
import subprocess
from collections.abc import Callable
from decimal import Decimal
from pathlib import Path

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


_CANON = re.compile(r"\s*\d+ N\.{5} (\w+)\((.*)\)\s*$")
MOVES = {"STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "ARC_FEED"}


def run_rs274(rs274: str, path: Path, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """`rs274 -g PATH` in PATH's folder, with a HOME of its own there: rs274 maps its tool
    table at $HOME/.tool.mmap, and two runs on one file (the suite's two workers, another
    suite) died of SIGBUS now and then (2 of 40 pairs on this machine; 0 of 60 apart)."""
    home = path.parent / ".rs274-home"
    home.mkdir(exist_ok=True)
    return subprocess.run([rs274, "-g", str(path)], capture_output=True, text=True,
                          cwd=path.parent, env={**os.environ, "HOME": str(home)},
                          timeout=timeout, check=False)


def canonical(rs274: str, program: str, folder: Path, name: str) -> list[tuple[str, list[str]]]:
    path = folder / name
    path.write_text(program, encoding="utf-8", newline="")
    done = run_rs274(rs274, path)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    calls = []
    for line in done.stdout.splitlines():
        match = _CANON.match(line)
        if match:
            calls.append((match.group(1), [arg.strip() for arg in match.group(2).split(",")]))
    return calls


def assert_shifted(original: list, rewritten: list, statuses: list[bool], shift: Decimal) -> None:
    """Moves: X + shift where the axis is in the shifted frame; everything else identical."""
    assert len(original) == len(rewritten)
    plane = "XY"
    moves = 0
    for (name, args), (new_name, new_args) in zip(original, rewritten, strict=True):
        assert name == new_name
        if name == "SELECT_PLANE":
            plane = args[0].removeprefix("CANON_PLANE_")
        if name not in MOVES:
            assert args == new_args, name
            continue
        expected = shift if statuses[moves] else Decimal(0)
        moves += 1
        x_fields = (1, 3) if name == "ARC_FEED" and plane == "XZ" else (0, 2) \
            if name == "ARC_FEED" else (0,)
        for index, (old, new) in enumerate(zip(args, new_args, strict=True)):
            if index in x_fields:
                assert Decimal(new) - Decimal(old) == expected, (name, index, old, new)
            else:
                assert old == new, (name, index)
    assert moves == len(statuses)

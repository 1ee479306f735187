"""The G-code rewriter: shift the X axis of a master NC program exactly, or refuse.

Public API (used by the CLI, the service and the simulated grinder):
`rewrite_lines`, `rewrite_file`, `round_offset`, `header_comment`, `measure_shift`,
`program_filename`, `dialect_names`. One handler module per dialect (fanuc, sinumerik,
linuxcnc, registered by name in base.py) sits behind one interface (base.py); the rules are in
engine.py. See docs/gcode.md.
"""

from __future__ import annotations

import io
import re
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from decimal import ROUND_HALF_EVEN, Context, Decimal, InvalidOperation
from pathlib import Path
from typing import TYPE_CHECKING

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_chunks
from ncpost.gcode.base import dialect_names, handler_class, load_dialect
from ncpost.gcode.engine import BOM, Rewriter, rewrite_pieces, split_eol
from ncpost.names import FEATURE_NAME

if TYPE_CHECKING:
    from ncpost.profile import Profile

__all__ = [
    "dialect_names",
    "header_comment",
    "measure_shift",
    "program_filename",
    "rewrite_feature_file",
    "rewrite_feature_lines",
    "rewrite_file",
    "rewrite_lines",
    "round_offset",
]

_WIDE = Context(prec=60)
_LAW_NAME = re.compile(r"[A-Za-z0-9_.+-]+", re.ASCII)
ENCODING = "utf-8"
ERRORS = "surrogateescape"  # any byte survives a read/write round trip unchanged


def _decimal(value: Decimal | int | str | float, what: str) -> Decimal:
    try:
        number = Decimal(repr(value)) if isinstance(value, float) else Decimal(value)
    except (InvalidOperation, ValueError, TypeError):
        raise BadInput(f"{what} {value!r} is not a number", key=what) from None
    if not number.is_finite():
        raise BadInput(f"{what} {value!r} is not a finite number", key=what)
    return number


def round_offset(offset: Decimal, profile: Profile) -> Decimal:
    """The offset rounded to the axis resolution, half to even (docs/interface.md, rewrite)."""
    resolution = _decimal(profile.axis.resolution, "axis.resolution")
    steps = _WIDE.divide(_decimal(offset, "offset"), resolution)
    return _WIDE.multiply(steps.to_integral_value(rounding=ROUND_HALF_EVEN), resolution)


def _check_header(header: str | None) -> None:
    if header is not None and ("\n" in header or "\r" in header):
        raise ValueError("the header must be a single line without line ending")


def rewrite_lines(
    lines: Iterable[str],
    offset: Decimal,
    profile: Profile,
    *,
    source: str = "<program>",
    header: str | None = None,
) -> Iterator[str]:
    """Stream the rewritten program line by line; lines keep their own line endings.

    `offset` is the physical X movement in mm, already rounded. Raises BadInput (source, line,
    construct) for anything unsupported, possibly after some lines were yielded: callers that
    write files must write atomically (`rewrite_file` does).
    """
    _check_header(header)
    rewriter = Rewriter(lines, _decimal(offset, "offset"), profile, source=source, header=header)
    for piece in rewriter.pieces():
        if piece.count("\n") > 1:
            # Only fast-path runs hold several lines; they contain no other line separators.
            yield from piece.splitlines(keepends=True)
        else:
            yield piece


def rewrite_feature_lines(
    lines: Iterable[str],
    offsets: Mapping[str, Decimal],
    profile: Profile,
    *,
    source: str = "<program>",
    headers: Sequence[str] = (),
    fast: bool = True,
) -> Iterator[str]:
    """Like `rewrite_lines` for a master with feature sections (`NCPOST FEATURE=<name>` ...
    `NCPOST END` comment lines): X words in a feature's section shift by `offsets[name]`
    (already rounded), X words outside every section stay. `headers`: lines put in after the
    program start (one per feature). Raises BadInput for bad markers, as for any refusal."""
    for header in headers:
        _check_header(header)
    rewriter = Rewriter(lines, Decimal(0), profile, source=source, header=headers, fast=fast,
                        sections={name: _decimal(value, f"offset of feature {name}")
                                  for name, value in offsets.items()})
    for piece in rewriter.pieces():
        yield from piece.splitlines(keepends=True) if piece.count("\n") > 1 else (piece,)


def rewrite_file(
    master: Path,
    offset: Decimal,
    profile: Profile,
    output: Path | None,
    *,
    header: str | None = None,
) -> None:
    """Rewrite `master` into `output` atomically (None: stdout, only once all of it is good)."""
    _check_header(header)
    offset = _decimal(offset, "offset")
    master = Path(master)
    with _open_master(master) as handle:
        chunks = (
            piece.encode(ENCODING, ERRORS)
            for piece in rewrite_pieces(handle, offset, profile, source=str(master),
                                        header=header)
        )
        _write(chunks, output)


def rewrite_feature_file(
    master: Path,
    offsets: Mapping[str, Decimal],
    profile: Profile,
    output: Path | None,
    *,
    headers: Sequence[str] = (),
) -> None:
    """`rewrite_file` for a master with feature sections: each section's X words shift by
    its feature's offset (`rewrite_feature_lines`), atomically or to stdout."""
    master = Path(master)
    with _open_master(master) as handle:
        chunks = (line.encode(ENCODING, ERRORS)
                  for line in rewrite_feature_lines(handle, offsets, profile, source=str(master),
                                                    headers=headers))
        _write(chunks, output)


def _open_master(master: Path) -> io.TextIOWrapper:
    try:
        return open(master, encoding=ENCODING, errors=ERRORS, newline="")  # noqa: SIM115
    except OSError as exc:
        raise BadInput(f"cannot read NC program: {exc.strerror or exc}", source=master) from None


def _write(chunks: Iterable[bytes], output: Path | None) -> None:
    if output is None:
        _to_stdout(chunks)
        return
    try:
        atomic_write_chunks(output, chunks)
    except OSError as exc:
        raise BadInput(f"cannot write: {exc.strerror or exc}", source=output) from None


def _to_stdout(chunks: Iterable[bytes]) -> None:
    # Spooled to a temporary file first: a refusal on the last line must not leave half a
    # program in a shell redirection.
    with tempfile.TemporaryFile() as spool:
        for chunk in chunks:
            spool.write(chunk)
        spool.seek(0)
        sys.stdout.flush()
        shutil.copyfileobj(spool, sys.stdout.buffer)
        sys.stdout.buffer.flush()


def header_comment(dialect: str, part: int, com: Decimal, offset: Decimal, law: str,
                   feature: str | None = None) -> str:
    """`NCPOST PART=.. COM=.. OFFSET=.. LAW=..` in the dialect's comment syntax, no line ending;
    with `feature`, ` FEATURE=<name>` after it (one such line per feature of a program)."""
    handler = handler_class(dialect)
    if isinstance(part, bool) or not isinstance(part, int) or part < 1:
        raise BadInput(f"part {part!r} is not a positive whole number", key="part")
    if not _LAW_NAME.fullmatch(law or ""):
        raise BadInput(f"law name {law!r} cannot go into an NC comment", key="law")
    if feature is not None and not FEATURE_NAME.fullmatch(feature):
        raise BadInput(f"feature name {feature!r} cannot go into an NC comment", key="feature")
    com_text = format(_decimal(com, "com"), "f")
    offset_text = format(_decimal(offset, "offset"), "f")
    named = "" if feature is None else f" FEATURE={feature}"
    return handler.comment(
        f"NCPOST PART={part} COM={com_text} OFFSET={offset_text} LAW={law}{named}"
    )


def program_filename(profile: Profile) -> str:
    """The file name of a dropped program (`O1234.nc`, `INSERT35.MPF`, ...)."""
    return f"{profile.nc.program_name}{profile.nc.extension}"


# --- measure_shift -----------------------------------------------------------------------------
_HEADER_TEXT = re.compile(
    r"NCPOST PART=\d+ COM=[-+.\d]+ OFFSET=[-+.\d]+ LAW=[A-Za-z0-9_.+-]+", re.ASCII)


def _lines(text: str) -> list[str]:
    return list(io.StringIO(text, newline=""))


def _start_count(lines: list[str], profile: Profile) -> int:
    patterns = handler_class(profile.nc.dialect).start_patterns
    count = index = 0
    for line in lines:
        content = split_eol(line)[0]
        matched = next(
            (j for j in range(index, len(patterns)) if patterns[j].fullmatch(content)), None
        )
        if matched is None:
            break
        count += 1
        index = matched + 1
    return count


def _without_header(lines: list[str], start: int, profile: Profile) -> list[str]:
    if start < len(lines):
        content = split_eol(lines[start])[0]
        comment = handler_class(profile.nc.dialect).comment
        match = _HEADER_TEXT.search(content)
        if match is not None and comment(match.group()) == content:
            return lines[:start] + lines[start + 1 :]
    return lines


def measure_shift(master_text: str, program_text: str, profile: Profile) -> Decimal:
    """The physical X shift `program_text` applies relative to `master_text`, from the texts.

    Raises BadInput if they differ in anything but the shiftable X values (or the work-shift
    lines) and the NCPOST header, or if the values disagree on the shift.
    """
    if master_text.startswith(BOM) and program_text.startswith(BOM):
        master_text, program_text = master_text[1:], program_text[1:]
    master = _lines(master_text)
    start = _start_count(master, profile)
    program = _without_header(_lines(program_text), start, profile)
    if profile.nc.strategy == "work-shift":
        return _measure_work_shift(master, program, start, profile)
    sites: list[tuple[str, str, list]] = []
    rewriter = Rewriter(master, Decimal(0), profile, source="<master>", fast=False)
    rewriter.on_edits = lambda content, eol, edits: sites.append((content, eol, edits))
    for _ in rewriter.pieces():
        pass
    if len(program) != len(sites):
        raise BadInput(
            f"the program has {len(program)} lines, its master {len(sites)}", source="<program>"
        )
    shift: Decimal | None = None
    for lineno, (line, (content, eol, edits)) in enumerate(zip(program, sites, strict=True), 1):
        got, got_eol = split_eol(line)
        if got_eol != eol:
            raise BadInput("line ending differs from the master", source="<program>", line=lineno)
        for value in _site_shifts(got, content, edits, rewriter, lineno):
            if shift is not None and value != shift:
                raise BadInput(
                    f"inconsistent shift: {value} here, {shift} before", source="<program>",
                    line=lineno,
                )
            shift = value
    return shift if shift is not None else Decimal(0)


def _site_shifts(got: str, content: str, edits: list, rewriter: Rewriter, lineno: int) -> list:
    if not edits:
        if got != content:
            raise BadInput("differs from the master where no X value is shifted",
                           source="<program>", line=lineno)
        return []
    edits = sorted(edits, key=lambda edit: edit[0].start)
    pattern, last = [], 0
    for ref, _factor in edits:
        pattern.append(re.escape(content[last : ref.start]))
        pattern.append(r"([-+]?(?:\d+(?:\.\d*)?|\.\d+))")
        last = ref.end
    pattern.append(re.escape(content[last:]))
    match = re.fullmatch("".join(pattern), got, re.ASCII)
    if match is None:
        raise BadInput("differs from the master in more than its X values",
                       source="<program>", line=lineno)
    shifts = []
    for (ref, factor), value in zip(edits, match.groups(), strict=True):
        diff = _WIDE.subtract(Decimal(value), Decimal(ref.text))
        if ref.reading == "increments":
            diff = _WIDE.multiply(diff, rewriter.increment)
        shifts.append(_WIDE.divide(diff, factor))
    return shifts


def _measure_work_shift(
    master: list[str], program: list[str], start: int, profile: Profile
) -> Decimal:
    dialect = load_dialect(profile)
    value = (
        dialect.parse_shift_line(split_eol(program[start])[0]) if start < len(program) else None
    )
    if value is None:
        raise BadInput("no work-shift line after the program start", source="<program>",
                       line=start + 1)
    per_mm = dialect.shift_value(Decimal(1), dialect.initial_modes())
    shift = _WIDE.divide(value, per_mm)
    expected = "".join(rewrite_lines(master, shift, profile, source="<master>"))
    if expected != "".join(program):
        raise BadInput("differs from its master in more than the work shift",
                       source="<program>")
    return shift


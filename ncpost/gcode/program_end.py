"""Is a master program complete? Its dialect's program end must be its last block.

A master being copied in place, or cut short, still parses: every block it has is a good block.
What it lacks is its end. So the service uses a master only when the end is there, and nothing
significant follows it (text after the end is what a half-overwritten file looks like).

What each control takes as the end of a program file:
- FANUC: M02/M30 ends a main program, M99 a subprogram. A file that starts with `%` (tape
  format, what a PC sends) ends with `%` (end of record); the end block comes before it.
- SINUMERIK: M2/M02/M30 ends a main program, M17 or RET a subprogram. `%_N_..._MPF` is the
  archive header; there is no closing `%`.
- LinuxCNC (`rs274`): M2/M30; or a file demarcated by `%` lines (the first non-blank line `%`,
  the end at the next `%`, no M2 needed; subroutines may follow an M2 inside). A `%` file
  without its closing `%` is refused even where it has an M2: rs274 runs it but warns "percent
  sign missing from end of file", which is what a cut copy looks like.
"""

from __future__ import annotations

import re

# Program ends per dialect: an M code (leading zeros allowed) or a keyword, as a whole word.
_M_END = {
    "fanuc": {2, 30, 99},
    "sinumerik": {2, 30, 17},
    "linuxcnc": {2, 30},
}
_END_NAMES = {"fanuc": "M02/M30 (M99 for a subprogram)",
              "sinumerik": "M2/M30 (M17 or RET for a subprogram)",
              "linuxcnc": "M2/M30, or a closing %"}
# An M word: not the tail of a name (DIAM90, _M30), which a letter or '_' would show.
_M_WORD = re.compile(r"(?<![A-Z_$])M0*(\d+)(?![\d.])", re.ASCII)
_RET = re.compile(r"(?<![A-Z_0-9])RET(?![A-Z_0-9])", re.ASCII)
_PAREN = re.compile(r"\([^()]*\)", re.ASCII)
_STRING = re.compile(r'"[^"]*"', re.ASCII)
_NAME = re.compile(r"<[^<>]*>", re.ASCII)  # LinuxCNC o-word and parameter names


def _code(dialect: str, text: str) -> str | None:
    """The line without comments, upper case, no blanks; None when a comment is left open
    (a line cut in its comment)."""
    text = text.upper()
    if dialect == "sinumerik":
        text = _STRING.sub("", text).split(";", 1)[0]
    else:
        text = _PAREN.sub("", text)
        if "(" in text or ")" in text:
            return None
        text = text.split(";", 1)[0]  # LinuxCNC: a comment; FANUC: end of block
        if dialect == "linuxcnc":
            text = _NAME.sub("", text)
    return "".join(text.split())


class _Lines:
    """The file's lines as byte spans, read only where needed: a master has 35,000 lines, and
    what decides is its first line, its last ones and where a `%` line is."""

    def __init__(self, dialect: str, data: bytes) -> None:
        self.dialect = dialect
        self.data = data

    def code(self, span: tuple[int, int]) -> str | None:
        """The line's code ('' for none); None for a comment left open (a cut line)."""
        text = self.data[span[0] : span[1]].decode("utf-8", "surrogateescape")
        return _code(self.dialect, text)

    def number(self, span: tuple[int, int]) -> int:
        return self.data.count(b"\n", 0, span[0]) + 1

    def first(self) -> tuple[int, int] | None:
        data, start = self.data, 0
        while start < len(data):
            ends = [i for i in (data.find(b"\n", start), data.find(b"\r", start)) if i >= 0]
            stop = min(ends) if ends else len(data)
            if self.code((start, stop)) != "":
                return start, stop
            start = stop + (2 if data[stop : stop + 2] == b"\r\n" else 1)
        return None

    def last_before(self, end: int) -> tuple[int, int] | None:
        """The last significant line ending before byte `end` (a line start or the size)."""
        data = self.data
        while end > 0:
            stop = end
            if data[stop - 1 : stop] == b"\n":
                stop -= 1
            if data[stop - 1 : stop] == b"\r" and stop > 0:
                stop -= 1
            start = max(data.rfind(b"\n", 0, stop), data.rfind(b"\r", 0, stop)) + 1
            if self.code((start, stop)) != "":
                return start, stop
            end = start
        return None

    def percent_after(self, position: int) -> int | None:
        """Where the first `%` line at or after byte `position` (a line start) begins."""
        data = self.data
        at = data.find(b"%", position)
        while at >= 0:  # a '%' is rare in a program: look at the lines that have one
            start = max(data.rfind(b"\n", 0, at), data.rfind(b"\r", 0, at)) + 1
            ends = [i for i in (data.find(b"\n", at), data.find(b"\r", at)) if i >= 0]
            stop = min(ends) if ends else len(data)
            if start >= position and data[start:stop].strip() == b"%":
                return start
            at = data.find(b"%", stop)
        return None


def _is_end(dialect: str, code: str) -> bool:
    if code.startswith("/"):
        return False  # a block the control may skip (block delete) is no reliable end
    if any(int(m) in _M_END[dialect] for m in _M_WORD.findall(code)):
        return True
    return dialect == "sinumerik" and _RET.search(code) is not None


def missing_end(dialect: str, data: bytes) -> str | None:
    """Why `data` is not a complete program of `dialect`, or None when its end is there."""
    if dialect not in _M_END:
        raise ValueError(f"unknown NC dialect {dialect!r}")
    lines = _Lines(dialect, data)
    first = lines.first()
    if first is None:
        return "incomplete: the program is empty"
    wanted = _END_NAMES[dialect]
    percent_start = dialect != "sinumerik" and lines.code(first) == "%"
    closing = None
    if dialect != "sinumerik":
        body_start = first[1] + 1 if percent_start else 0
        closing = lines.percent_after(min(body_start, len(data)))
    if closing is not None:
        after = lines.last_before(len(data))
        if after is not None and after[0] > closing:
            return (f"text after the closing % (line {lines.number(after)}): the file is not "
                    "one whole program (half overwritten?)")
        if dialect == "linuxcnc" and percent_start:
            return None
        end = closing
    elif percent_start:
        return ("incomplete: it starts with % but has no closing %: still being written, "
                "or cut short")
    else:
        end = len(data)
    last = lines.last_before(end)
    code = None if last is None or (percent_start and last == first) else lines.code(last)
    if last is None or code is None or not _is_end(dialect, code):
        where = "" if last is None else (f" (line {lines.number(last)}: "
                                          f"{_quote(data[last[0] : last[1]])})")
        return (f"incomplete: its last block is no program end ({wanted}){where}: still being "
                "written, cut short, or something follows its end")
    return None


def _quote(raw: bytes) -> str:
    text = raw.decode("utf-8", "replace").strip()
    return repr(text if len(text) <= 40 else text[:40] + "...")

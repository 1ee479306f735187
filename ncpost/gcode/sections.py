"""Feature sections: each feature's blocks, marked in the master, shift by its own offset.

A master for several features marks each feature's blocks with a comment line of its own,
`NCPOST FEATURE=<name>`, and closes them with one holding `NCPOST END`, in the dialect's
comment syntax (`(NCPOST FEATURE=od)`, `; NCPOST END`). X words inside a section shift by that
feature's offset; X words outside every section do not move. Unbalanced, nested or unknown
markers, a marker that is not a comment line of its own, or a listed feature without a section
are refused. The engine asks a `Sections` object at every line that may be a marker (every
line with `NCPOST` in it takes the line-by-line path).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from decimal import Decimal

from ncpost.errors import BadInput
from ncpost.names import FEATURE_NAME, FEATURE_RULE

MENTION = re.compile(r"NCPOST[ \t]+(?:FEATURE=|END\b)", re.ASCII)  # a line that must be a marker
_INNER = re.compile(r"NCPOST (?:FEATURE=(?P<name>[A-Za-z0-9_-]{1,32})|END)", re.ASCII)


def _comment_line(form: str) -> re.Pattern[str]:
    """A line that is only a comment of this form (`({})`, `; {}`), its text as group 1."""
    before, _, after = (part.strip() for part in form.partition("{}"))
    return re.compile(rf"[ \t]*{re.escape(before)}[ \t]*(.*?)[ \t]*{re.escape(after)}[ \t]*",
                      re.ASCII)


class Sections:
    """Which feature's section a program is in, line by line."""

    def __init__(self, offsets: Mapping[str, Decimal], comment_formats: tuple[str, ...],
                 source: str) -> None:
        for name in offsets:
            if not FEATURE_NAME.fullmatch(name):
                raise BadInput(f"feature name {name!r}: {FEATURE_RULE}",
                               key="feature")
        self.offsets = dict(offsets)
        self.source = source
        self._markers = [_comment_line(form) for form in comment_formats]
        self.current: str | None = None  # the open section's feature
        self.opened_at = 0
        self.seen: set[str] = set()

    def offset(self) -> Decimal:
        """The offset X words shift by here: the open feature's, or none outside sections."""
        return self.offsets[self.current] if self.current is not None else Decimal(0)

    def line(self, content: str, lineno: int) -> bool:
        """Follow one line; True if it was a marker (the section may have changed)."""
        if "NCPOST" not in content or not MENTION.search(content):
            return False
        outer = next((m for m in (p.fullmatch(content) for p in self._markers) if m), None)
        inner = _INNER.fullmatch(outer.group(1)) if outer is not None else None
        if inner is None:
            raise self._error("a feature marker must be a comment line of its own: "
                              "NCPOST FEATURE=<name> or NCPOST END", lineno)
        name = inner.group("name")
        if name is None:
            if self.current is None:
                raise self._error("NCPOST END without an open feature section", lineno)
            self.current = None
            return True
        if self.current is not None:
            raise self._error(f"feature section {name} inside the section of {self.current} "
                              f"(opened at line {self.opened_at}): sections do not nest", lineno)
        if name not in self.offsets:
            raise self._error(f"unknown feature {name} (features: "
                              f"{', '.join(sorted(self.offsets))})", lineno)
        self.current, self.opened_at = name, lineno
        self.seen.add(name)
        return True

    def finish(self) -> None:
        if self.current is not None:
            raise self._error(f"the section of feature {self.current} is not closed "
                              "(NCPOST END)", self.opened_at)
        missing = sorted(set(self.offsets) - self.seen)
        if missing:
            raise BadInput(f"feature {missing[0]} has no section in the program "
                           f"(NCPOST FEATURE={missing[0]} ... NCPOST END)", source=self.source)

    def _error(self, problem: str, lineno: int) -> BadInput:
        return BadInput(problem, source=self.source, line=lineno)

"""Tokenizer for word-address NC text (ISO 6983 / RS-274): FANUC and LinuxCNC share it.

Every character of a line ends up in some token, so nothing that could be an X word slips past
as "unknown text": what the scanner does not recognise is refused. Token spans index the line,
so the rewriter can replace exactly the characters of one value.
"""

from __future__ import annotations

import re
import string
from decimal import Decimal
from typing import NamedTuple

from ncpost.errors import BadInput
from ncpost.gcode import base
from ncpost.gcode.base import HARMLESS, XRef
from ncpost.gcode.numbers import code_number

NUMBER = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)", re.ASCII)

# ISO 6983 codes that FANUC and LinuxCNC read alike: their tables start from these.
ISO_M_CODES: base.CodeTable = {
    **base.CORE_M_CODES, "98": (base.CALL, None), "99": (base.FLOW, None),  # call, return
}
ISO_G_CODES: base.CodeTable = {
    **base.CORE_G_CODES,
    "10": (base.OFFSET, None),
    "20": (base.UNITS, "inch"), "21": (base.UNITS, "mm"),
    "28": (base.HOME, None), "30": (base.HOME, None),
    "41.1": HARMLESS, "42.1": HARMLESS, "43": HARMLESS, "49": HARMLESS,
    "52": (base.CONFLICT, None),
    "58": HARMLESS, "59": HARMLESS, "61": HARMLESS,
    "80": (base.CANNED_OFF, None),
    "92": (base.CONFLICT, "position"),
    "98": HARMLESS, "99": HARMLESS,  # canned cycle return level
    **dict.fromkeys(("81", "82", "83", "84", "85", "86", "87", "88", "89"), (base.CANNED, None)),
}
_WS = re.compile(r"[ \t]*", re.ASCII)
_LETTERS = frozenset(string.ascii_letters)
_DIGIT_CHARS = frozenset(string.digits)
_ALPHA = re.compile(r"[A-Za-z]+", re.ASCII)
_NAMED = re.compile(r"<[^<>]*>", re.ASCII)
_DIGITS = re.compile(r"\d+", re.ASCII)
# letter, spaces, number, then (group 4) a digit or point after spaces: a malformed number
_SIMPLE_WORD = re.compile(
    r"([A-Za-z])(?![A-Za-z])([ \t]*)([-+]?(?:\d+(?:\.\d*)?|\.\d+))[ \t]*([\d.])?", re.ASCII
)


class Token(NamedTuple):
    kind: str  # "word", "keyword", "param", "expr", "op", "number", "comment", "delete", "oword"
    text: str
    start: int
    end: int
    letter: str = ""  # words: the address letter, upper case
    value: str = ""  # words: the value text
    value_kind: str = ""  # words: "num", "param", "expr"
    value_start: int = 0


class Scanner:
    """Splits one line into tokens; `paren_comments`, `semicolon` say how the dialect comments."""

    def __init__(self, *, semicolon: str, lowercase: bool) -> None:
        self.semicolon = semicolon  # "comment" (LinuxCNC) or "eob" (FANUC end of block)
        self.lowercase = lowercase

    def significant(self, text: str, lineno: int, source: str) -> list[Token]:
        """The tokens that mean something (no comments, block delete); none for a `%` line."""
        if text.strip() == "%":
            return []
        return [t for t in self.scan(text, lineno, source) if t.kind not in ("comment", "delete")]

    def scan(self, text: str, lineno: int, source: str) -> list[Token]:
        tokens: list[Token] = []
        pos = _WS.match(text).end()
        if text.startswith("/", pos):
            end = pos + 1
            if end < len(text) and text[end] in _DIGIT_CHARS:
                end += 1
            tokens.append(Token("delete", text[pos:end], pos, end))
            pos = end
        size = len(text)
        while pos < size:
            char = text[pos]
            if char in " \t":
                pos = _WS.match(text, pos).end()
                continue
            if char == "(":
                pos = self._comment(text, pos, lineno, source, tokens)
            elif char == ";":
                if self.semicolon == "eob" and text[pos + 1 :].strip():
                    raise _bad(source, lineno, "text after ';' (end of block)")
                tokens.append(Token("comment", text[pos:], pos, size))
                pos = size
            elif char in _LETTERS:  # ISO 6983 is ASCII: an 'é' or a '１' is no address
                pos = self._alpha(text, pos, lineno, source, tokens)
            elif char == "#":
                end = self._param(text, pos, lineno, source)
                tokens.append(Token("param", text[pos:end], pos, end))
                pos = end
            elif char == "[":
                end = self._bracket(text, pos, lineno, source)
                tokens.append(Token("expr", text[pos:end], pos, end))
                pos = end
            elif char in _DIGIT_CHARS or char == ".":
                match = NUMBER.match(text, pos)
                if match is None:
                    raise _bad(source, lineno, f"unexpected {char!r}")
                tokens.append(Token("number", match.group(), pos, match.end()))
                pos = match.end()
            elif char in "=+-*/<>,":
                tokens.append(Token("op", char, pos, pos + 1))
                pos += 1
            else:
                raise _bad(source, lineno, f"unexpected character '{char}'")  # escaped on output
        return tokens

    def _comment(self, text: str, pos: int, lineno: int, source: str, tokens: list[Token]) -> int:
        end = text.find(")", pos + 1)
        if end < 0:
            raise _bad(source, lineno, "comment '(' is not closed on its line")
        if "(" in text[pos + 1 : end]:
            raise _bad(source, lineno, "nested '(' inside a comment")
        tokens.append(Token("comment", text[pos : end + 1], pos, end + 1))
        return end + 1

    def _alpha(self, text: str, pos: int, lineno: int, source: str, tokens: list[Token]) -> int:
        simple = _SIMPLE_WORD.match(text, pos)  # the common case in one match: G1, X-10.5
        if simple is not None and not simple.group(4) and simple.group(1) not in "Oo":
            letter = simple.group(1)
            if not self.lowercase and letter.islower():
                raise _bad(source, lineno, f"lower-case address {letter!r} (not ISO code)")
            end = simple.end(3)
            tokens.append(Token("word", text[pos:end], pos, end, letter.upper(),
                                simple.group(3), "num", simple.start(3)))
            return end
        run = _ALPHA.match(text, pos)
        name = run.group()
        if not self.lowercase and not name.isupper():
            raise _bad(source, lineno, f"lower-case address {name!r} (not ISO code)")
        if len(name) > 1:
            tokens.append(Token("keyword", name, pos, run.end()))
            return run.end()
        letter = name.upper()
        start = _WS.match(text, run.end()).end()
        if letter == "O" and self.semicolon == "comment":
            return self._oword(text, pos, start, lineno, source, tokens)
        value_end, kind = self._value(text, start, lineno, source, letter)
        tokens.append(
            Token("word", text[pos:value_end], pos, value_end, letter,
                  text[start:value_end], kind, start)
        )
        return value_end

    def _value(self, text: str, pos: int, lineno: int, source: str, letter: str) -> tuple[int, str]:
        match = NUMBER.match(text, pos)
        if match is not None:
            end = match.end()
            after = _WS.match(text, end).end()
            if after < len(text) and (text[after] in _DIGIT_CHARS or text[after] == "."):
                what = "a malformed number" if after == end else "spaces inside a number"
                raise _bad(source, lineno, f"{letter}{text[pos:after + 1]}...: {what}")
            return end, "num"
        sign = pos + 1 if text.startswith(("-", "+"), pos) else pos
        if text.startswith("#", sign):
            return self._param(text, sign, lineno, source), "param"
        if text.startswith("[", sign):
            return self._bracket(text, sign, lineno, source), "expr"
        func = _ALPHA.match(text, sign)
        if func is not None:  # a unary function: X SIN[30]
            after = _WS.match(text, func.end()).end()
            if text.startswith("[", after):
                return self._bracket(text, after, lineno, source), "expr"
        raise _bad(source, lineno, f"address {letter} without a value")

    def _param(self, text: str, pos: int, lineno: int, source: str) -> int:
        end = pos
        while text.startswith("#", end):
            end = _WS.match(text, end + 1).end()
        for pattern in (_DIGITS, _NAMED):
            match = pattern.match(text, end)
            if match is not None:
                return match.end()
        if text.startswith("[", end):
            return self._bracket(text, end, lineno, source)
        raise _bad(source, lineno, "'#' without a parameter number or name")

    def _bracket(self, text: str, pos: int, lineno: int, source: str) -> int:
        depth = 0
        for index in range(pos, len(text)):
            char = text[index]
            if char == "[":
                depth += 1
            elif char == "]":
                depth -= 1
                if depth == 0:
                    return index + 1
            elif char in "(;":
                break
        raise _bad(source, lineno, "'[' is not closed on its line")

    def _oword(
        self, text: str, pos: int, start: int, lineno: int, source: str, tokens: list[Token]
    ) -> int:
        match = _DIGITS.match(text, start) or _NAMED.match(text, start)
        if match is None:
            raise _bad(source, lineno, "O-word without a number or <name>")
        name = match.group()
        name = name.lower() if name.startswith("<") else str(int(name))
        tokens.append(Token("oword", text[pos : match.end()], pos, match.end(), "O", name))
        return match.end()


def code_of(token: Token, lineno: int, source: str) -> str:
    """A G or M number, normalised (`G01` and `G1.0` are both "1")."""
    if token.value_kind != "num":
        raise _bad(source, lineno, f"{token.letter}-code given by a variable ({token.text})")
    value = Decimal(token.value)
    if value < 0:
        raise _bad(source, lineno, f"negative {token.letter}-code {token.text}")
    return code_number(token.value)


def unique(words: list[Token], letters: str, lineno: int, source: str) -> None:
    """Two X words in one block: the controls disagree on which wins, so neither is guessed."""
    for letter in letters:
        if sum(1 for word in words if word.letter == letter) > 1:
            raise _bad(source, lineno, f"two {letter} words in one block")


def x_ref(token: Token, reading: str = "mm") -> XRef:
    form = "num" if token.value_kind == "num" else "expr"
    return XRef(token.value_start, token.end, token.value, form, token.letter, reading)


def _bad(source: str, lineno: int, problem: str) -> BadInput:
    return BadInput(problem, source=source, line=lineno)



def plain_structure(
    letters: str, x_number: str, *, comments: tuple[str, ...], ignore_case: bool
) -> re.Pattern[str]:
    """The skeleton of one plain line: harmless words, one kind of X value, G words (their
    values are checked apart), comments without X or G; a CR may end it."""
    words = [f"[{letters}]{NUMBER.pattern}", r"N\d+", f"X{x_number}", r"G\d+", *comments]
    line = rf"(?:[ \t]*/\d?)?(?:[ \t]*(?:{'|'.join(words)}))*+[ \t]*\r?"
    return re.compile(line, (re.I if ignore_case else 0) | re.ASCII)


def comment_text(excluded: str) -> str:
    """The characters a plain line's comment may hold: printable ASCII (numpy maps it one to
    one) without X and G (the bulk scan would take them for words) and without `excluded`."""
    chars = "".join(chr(code) for code in range(0x20, 0x7F) if chr(code) not in "XxGg" + excluded)
    return f"[\\t{re.escape(chars)}]"


# Number patterns for X values in plain lines.
X_ANY = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)"
X_POINT = r"[-+]?(?:\d+\.\d*|\.\d+)"

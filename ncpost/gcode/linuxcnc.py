"""LinuxCNC (rs274ngc): `( )` and `;` comments, `#` parameters, O-word subroutines, G7/G8.

Case-insensitive, spaces allowed between a letter and its value. Semantics follow rs274 (its
`-g` output is the test oracle): the absolute arc centre I of G90.1 is a radius even under G7,
and a G52 shift is read as a diameter under G7 and is not affected by G91.
"""

from __future__ import annotations

import re
from decimal import Decimal
from typing import TYPE_CHECKING, ClassVar

from ncpost.errors import BadInput
from ncpost.gcode import base
from ncpost.gcode.base import HARMLESS, Block, Modes
from ncpost.gcode.numbers import EXACT
from ncpost.gcode.wordaddr import (
    ISO_G_CODES,
    ISO_M_CODES,
    X_ANY,
    Scanner,
    Token,
    code_of,
    comment_text,
    plain_structure,
    unique,
    x_ref,
)

if TYPE_CHECKING:
    from ncpost.profile import Profile

G_CODES: base.CodeTable = {
    **ISO_G_CODES,
    "4": HARMLESS,  # dwell: P only (X with it is refused below)
    "5": (base.MOTION, "line"), "5.1": (base.MOTION, "line"),
    "5.2": (base.REFUSE, "NURBS blocks are not supported"),
    "5.3": (base.REFUSE, "NURBS blocks are not supported"),
    "7": (base.DIAMETER, "diameter"), "8": (base.DIAMETER, "radius"),
    "17.1": (base.PLANE, "other"), "18.1": (base.PLANE, "other"), "19.1": (base.PLANE, "other"),
    "28.1": (base.OFFSET, "position"), "30.1": (base.OFFSET, "position"),
    "33.1": (base.MOTION, "line"),
    "38.2": (base.MOTION, "line"), "38.3": (base.MOTION, "line"),
    "38.4": (base.MOTION, "line"), "38.5": (base.MOTION, "line"),
    "43.1": (base.OFFSET, None), "43.2": (base.OFFSET, None),
    "59.1": HARMLESS, "59.2": HARMLESS, "59.3": HARMLESS, "61.1": HARMLESS,
    "70": (base.REFUSE, "lathe finishing cycle: its contour is not shifted"),
    "71": (base.REFUSE, "lathe roughing cycle: its contour is not shifted"),
    "72": (base.REFUSE, "lathe roughing cycle: its contour is not shifted"),
    "73": (base.CANNED, None), "74": (base.CANNED, None),  # chip-break drilling, tapping
    "76": (base.MOTION, "line"),  # threading: relative to the (shifted) start point
    "90.1": (base.ARC, "abs"), "91.1": (base.ARC, "inc"),
    "92.1": (base.CONFLICT, None), "92.2": (base.CONFLICT, None), "92.3": (base.CONFLICT, None),
    "93": HARMLESS,
}
M_CODES: base.CodeTable = {
    **ISO_M_CODES,
    **dict.fromkeys(("0", "1", "3", "4", "5", "6", "7", "8", "9", "19", "48", "49", "50", "51",
                     "52", "53", "60", "61", "62", "63", "64", "65", "66", "67", "68"), HARMLESS),
    **dict.fromkeys(("70", "71", "72", "73"),
                    (base.REFUSE, "saving/restoring the modal state hides mode changes")),
    **dict.fromkeys((str(code) for code in range(100, 200)), HARMLESS),  # user M-codes
}
_O_WORDS = {
    "sub", "endsub", "call", "return", "if", "elseif", "else", "endif", "while", "endwhile",
    "do", "repeat", "endrepeat", "break", "continue",
}
_AXES = set("YZABCUVW")
_OTHER = set("DEFHJKLNPQRST")
_COMMENTS = (rf"\({comment_text('()')}*\)", rf";{comment_text('')}*(?=\r?\Z)")


class LinuxCnc(base.Dialect):
    name = "linuxcnc"
    ignore_case = True
    other_comment_formats = (";{}",)
    start_patterns: ClassVar[tuple[re.Pattern[str], ...]] = (
        re.compile(r"[ \t]*%[ \t]*", re.ASCII),)
    shift_sets_distance = False
    shift_diameter_safe = True

    shift_line = re.compile(r"G52 X([-+]?(?:\d+(?:\.\d*)?|\.\d+))", re.ASCII)
    signature = re.compile(
        r"^[ \t]*%[ \t]*$|\bo<[^<>]*>|#<[^<>]*>|\bG9[01]\.1\b|"
        r"\bo\d+[ \t]+(?:sub|endsub|call|if|else|endif|while|endwhile|do|repeat|return)\b",
        re.I | re.ASCII,
    )

    def __init__(self, profile: Profile) -> None:
        super().__init__(profile)
        self.scanner = Scanner(semicolon="comment", lowercase=True)
        self.structure = plain_structure(
            "A-FHIJKLPQRSTUVWYZ", X_ANY, comments=_COMMENTS, ignore_case=True
        )

    def shift_value(self, offset: Decimal, modes: Modes) -> Decimal:
        return EXACT.multiply(offset, 2) if modes.diameter == "diameter" else offset

    def shift_lines(self, value: str, modes: Modes) -> tuple[str, str]:
        return f"G52 X{value}", "G52 X0"

    def parse(self, content: str, lineno: int, source: str, modes: Modes) -> Block:
        block = Block(lineno)
        tokens = self.scanner.significant(content, lineno, source)
        if tokens and tokens[0].kind == "word" and tokens[0].letter == "N":
            tokens = tokens[1:]
        if tokens and tokens[0].kind == "oword":
            self._oword(tokens, block, source)
            return block
        words = self._assignments(tokens, block, source)
        unique(words, "XI", lineno, source)
        self._words(words, block, source)
        return block

    def _oword(self, tokens: list[Token], block: Block, source: str) -> None:
        oword = tokens[0]
        keyword = tokens[1].text.lower() if len(tokens) > 1 and tokens[1].kind == "keyword" else ""
        if keyword not in _O_WORDS:
            raise BadInput(f"{oword.text} without a known keyword (sub, call, if, ...)",
                           source=source, line=block.lineno)
        for token in tokens[2:]:
            if token.kind in ("word", "keyword", "oword"):
                raise BadInput(f"unexpected {token.text!r} in an O-word statement",
                               source=source, line=block.lineno)
        name = oword.value
        if keyword == "sub":
            block.subs_defined = (name,)
        elif keyword == "call":
            block.subs_called = (name,)
        block.add(base.FLOW, None, f"{oword.text} {tokens[1].text}")

    def _assignments(self, tokens: list[Token], block: Block, source: str) -> list[Token]:
        """Parameter settings (`#1 = 5`) may share a line with words; returns the words."""
        words: list[Token] = []
        index = 0
        while index < len(tokens):
            token = tokens[index]
            if token.kind == "word":
                words.append(token)
                index += 1
                continue
            if token.kind != "param" or index + 1 >= len(tokens) or tokens[index + 1].text != "=":
                raise BadInput(f"unexpected {token.text!r}", source=source, line=block.lineno)
            target = token.text.lstrip("#").strip()
            if not target.startswith("<") and (not target.isdigit() or int(target) >= 5000):
                block.add(base.OFFSET, None, f"{token.text}=")
            index = self._expression_end(tokens, index + 2, block, source)
        return words

    @staticmethod
    def _expression_end(tokens: list[Token], index: int, block: Block, source: str) -> int:
        if index < len(tokens) and tokens[index].text in ("-", "+"):
            index += 1
        if index < len(tokens):
            kind = tokens[index].kind
            if kind in ("number", "param", "expr"):
                return index + 1
            if kind == "keyword" and index + 1 < len(tokens) and tokens[index + 1].kind == "expr":
                return index + 2
        raise BadInput("parameter setting without a value", source=source, line=block.lineno)

    def _words(self, words: list[Token], block: Block, source: str) -> None:
        lineno = block.lineno
        letters = {w.letter for w in words}
        l_word = next((code_of(w, lineno, source) for w in words if w.letter == "L"), None)
        for word in words:
            letter = word.letter
            if letter == "G":
                code = code_of(word, lineno, source)
                if code == "10":
                    if l_word == "2" and "R" in letters:
                        block.add(base.REFUSE, "G10 L2 R rotates the coordinate system",
                                  word.text)
                    # L10, L11, L20 set an offset so that the current position reads a value
                    block.add(base.OFFSET, None if l_word in ("1", "2") else "position",
                              word.text)
                else:
                    base.table_effect(G_CODES, code, word.text, block)
                if code in ("4", "76") and "X" in letters:
                    block.add(base.REFUSE, "X in this block is not an end point", word.text)
            elif letter == "M":
                base.table_effect(M_CODES, code_of(word, lineno, source), word.text, block,
                                  unknown=base.UNKNOWN_M)
            elif letter == "X":
                block.xs.append(x_ref(word))
                block.axis_words = True
            elif letter == "I":
                block.centres.append(x_ref(word))
            elif letter in _AXES:
                block.axis_words = True
            elif letter not in _OTHER:
                raise BadInput(f"address {letter} is not supported", source=source, line=lineno)

"""FANUC (ISO code): `%` tape marks, O-numbers, `( )` comments, `/` block delete, N numbers.

Assumes G-code system B/C semantics (G90/G91 select absolute/incremental, as on machining and
grinding centres and lathes set to system B or C). I/J/K are always incremental. A G-code not
in the table below is refused: only codes known not to move X in an unexpected way pass.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, ClassVar

from ncpost.errors import BadInput
from ncpost.gcode import base
from ncpost.gcode.base import HARMLESS, Block, Modes
from ncpost.gcode.wordaddr import (
    ISO_G_CODES,
    ISO_M_CODES,
    X_ANY,
    X_POINT,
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
    "4": (base.DWELL, None),
    "5.1": HARMLESS, "8": HARMLESS, "9": HARMLESS, "11": HARMLESS, "13.1": HARMLESS,
    "7.1": (base.REFUSE, "cylindrical interpolation is not supported"),
    "12.1": (base.REFUSE, "polar coordinate interpolation is not supported"),
    "15": HARMLESS, "16": (base.REFUSE, "polar coordinate command: X is a radius"),
    "22": (base.REFUSE, "stored stroke check limits are not shifted"), "23": HARMLESS,
    "25": HARMLESS, "26": HARMLESS,
    "27": (base.HOME, None), "29": (base.HOME, None), "30.1": (base.HOME, None),
    "31": (base.MOTION, "line"),
    "37": (base.REFUSE, "automatic tool length measurement is not supported"),
    "39": HARMLESS, "40.1": HARMLESS, "44": HARMLESS,
    "45": (base.REFUSE, "tool offset increase/decrease moves X by an offset amount"),
    "46": (base.REFUSE, "tool offset increase/decrease moves X by an offset amount"),
    "47": (base.REFUSE, "tool offset increase/decrease moves X by an offset amount"),
    "48": (base.REFUSE, "tool offset increase/decrease moves X by an offset amount"),
    "50.1": HARMLESS,
    "51": (base.REFUSE, "scaling changes what an X shift means"),
    "51.1": (base.REFUSE, "programmable mirror image reverses X"),
    "54.1": HARMLESS, "60": HARMLESS, "62": HARMLESS, "63": HARMLESS,
    "65": (base.CALL, None), "66": (base.CALL, None), "66.1": (base.CALL, None),
    "67": HARMLESS,
    "68": (base.REFUSE, "coordinate rotation mixes X with another axis"),
    "68.1": (base.REFUSE, "coordinate rotation mixes X with another axis"),
    "68.2": (base.REFUSE, "tilted working plane mixes X with other axes"),
    "69": HARMLESS, "69.1": HARMLESS,
    "84.2": (base.CANNED, None), "84.3": (base.CANNED, None),  # rigid tapping
    "92.1": (base.CONFLICT, "position"),
}
for _code in range(70, 80):  # lathe, grinding and drilling cycles share these numbers
    G_CODES[str(_code)] = (
        base.REFUSE,
        "canned cycle whose meaning depends on the control type (lathe, grinder, mill); "
        "its X values are not shifted (nc.fanuc_cycles = \"lathe\" for a lathe's G70-G76)",
    )
M_CODES: base.CodeTable = {**ISO_M_CODES, "198": (base.CALL, None)}  # 198: external call
# nc.fanuc_cycles = "lathe": the multiple repetitive cycles of FANUC lathe controls.
_CONTOUR_CYCLES = ("70", "71", "72", "73")  # the finishing shape is in blocks P..Q (ns..nf)
_END_POINT_CYCLES = ("74", "75", "76")  # X(U) is the end point (hole, groove, thread root)

_MACRO_FLOW = {"GOTO", "WHILE", "DO", "END"}
_MACRO_WORDS = _MACRO_FLOW | {
    "IF", "THEN", "EQ", "NE", "GT", "LT", "GE", "LE", "AND", "OR", "XOR", "MOD",
    "SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ATN", "SQRT", "SQR", "ABS", "BIN", "BCD",
    "ROUND", "RND", "FIX", "FUP", "LN", "EXP", "POW", "ADP", "MAX", "MIN",
    "POPEN", "PCLOS", "DPRNT", "BPRNT", "SETVN",
}
_AXES = set("YZABCUVW")
_OTHER = set("DEFHIJKLNPQRST")
_PLAIN_LETTERS = "A-FHIJKLPQRSTUVWYZ"
_COMMENT = rf"\({comment_text('()')}*\)"


_PROGRAM_NUMBER = re.compile(r"[ \t]*(%[ \t]*[O:]|:)(?=\d)", re.ASCII)


def _system_variable(number: int) -> bool:
    """Writable FANUC system variables that hold offsets (tool, work) or positions."""
    return number >= 2000 and not 3000 <= number < 4000


class Fanuc(base.Dialect):
    name = "fanuc"
    start_patterns: ClassVar[tuple[re.Pattern[str], ...]] = (
        # `%`, or `%O1200(NAME)` on one line; `:` is ISO code's program number address
        re.compile(r"[ \t]*%[ \t]*(?:[O:]\d{1,8}[ \t]*(?:\([^()]*\))?[ \t]*;?[ \t]*)?", re.ASCII),
        re.compile(r"[ \t]*[O:]\d{1,8}[ \t]*(?:\([^()]*\))?[ \t]*;?[ \t]*", re.ASCII),
    )
    shift_sets_distance = True
    shift_diameter_safe = False
    point_required = True

    shift_line = re.compile(r"G90 G52 X([-+]?\d*\.\d*)", re.ASCII)
    signature = re.compile(
        r"^[ \t]*(?:%[ \t]*$|%?[O:]\d+)|#\d+[ \t]*=|\b(?:G65|M98)[ \t]*P|\bGOTO[ \t]*\d",
        re.ASCII)

    def __init__(self, profile: Profile) -> None:
        super().__init__(profile)
        self.scanner = Scanner(semicolon="eob", lowercase=False)
        self.no_point = profile.nc.no_decimal_point
        self.lathe_cycles = profile.nc.fanuc_cycles == "lathe"
        x_number = X_ANY if self.no_point == "calculator" else X_POINT
        self.structure = plain_structure(
            _PLAIN_LETTERS, x_number, comments=(_COMMENT,), ignore_case=False
        )

    def shift_lines(self, value: str, modes: Modes) -> tuple[str, str]:
        return f"G90 G52 X{value}", "G90 G52 X0."

    def parse(self, content: str, lineno: int, source: str, modes: Modes) -> Block:
        block = Block(lineno)
        number = _PROGRAM_NUMBER.match(content)
        if number is not None:  # `%O1200` and `:1200` read as `O1200` (same length: spans)
            start, end = number.span(1)
            content = content[:start] + " " * (end - start - 1) + "O" + content[end:]
        tokens = self.scanner.significant(content, lineno, source)
        if any(t.kind != "word" for t in tokens):
            self._macro(tokens, block, source)
        else:
            self._words(tokens, block, source)
        return block

    def _words(self, words: list[Token], block: Block, source: str) -> None:
        lineno = block.lineno
        unique(words, "X", lineno, source)
        letters = [w.letter for w in words if w.letter != "N"]
        for word in words:
            letter = word.letter
            if letter == "G":
                code = code_of(word, lineno, source)
                if code == "50":  # lathe: coordinate system setting with X; else harmless
                    if "X" in letters:
                        block.add(base.CONFLICT, "position", word.text)
                    continue
                if self.lathe_cycles and code in _CONTOUR_CYCLES + _END_POINT_CYCLES:
                    self._lathe_cycle(code, word, "X" in letters, block)
                else:
                    base.table_effect(G_CODES, code, word.text, block)
            elif letter == "M":
                # other M-codes are assumed not to call macros (FANUC parameters can make
                # them do so: see docs/gcode.md)
                base.table_effect(M_CODES, code_of(word, lineno, source), word.text, block,
                                  unknown=None)
            elif letter == "O":
                if letters != ["O"]:
                    raise BadInput("program number O with other words on its line",
                                   source=source, line=lineno)
                block.add(base.PROGRAM, word.value, word.text)
            elif letter == "X":
                block.xs.append(x_ref(word, self._reading(word, lineno, source)))
                block.axis_words = True
            elif letter in _AXES:
                block.axis_words = True
            elif letter not in _OTHER:
                raise BadInput(f"address {letter} is not supported", source=source, line=lineno)

    @staticmethod
    def _lathe_cycle(code: str, word: Token, has_x: bool, block: Block) -> None:
        """G70-G76 of a lathe: they move from where the tool stands, so the engine wants that
        point shifted (base.CYCLE); G74-G76's X is an end point and shifts like any other."""
        if code in _CONTOUR_CYCLES and has_x:
            block.add(base.REFUSE, "X in a contour cycle's block (the finishing shape is in "
                      "its blocks P..Q)", word.text)
        if code == "70":  # runs blocks P..Q again, out of text order: modes must not vary
            block.add(base.FLOW, None, word.text)
        block.add(base.CYCLE, None, word.text)

    def _reading(self, word: Token, lineno: int, source: str) -> str:
        if word.value_kind != "num" or "." in word.value:
            return "mm"
        if self.no_point == "refuse":
            raise BadInput(
                f"{word.text} has no decimal point: the control may read it as increments; "
                "set nc.no_decimal_point to \"calculator\" or \"increments\"",
                source=source, line=lineno,
            )
        return "mm" if self.no_point == "calculator" else "increments"

    def _macro(self, tokens: list[Token], block: Block, source: str) -> None:
        """A custom macro statement (#1=..., IF, GOTO, WHILE ... DO, END)."""
        lineno = block.lineno
        if tokens and tokens[0].kind == "word" and tokens[0].letter == "N":
            tokens = tokens[1:]
        for token in tokens:
            if token.kind == "word":
                raise BadInput(f"address {token.letter} inside a macro statement",
                               source=source, line=lineno)
            if token.kind == "keyword":
                name = token.text
                if name not in _MACRO_WORDS:
                    raise BadInput(f"unknown word {name}", source=source, line=lineno)
                if name in _MACRO_FLOW:
                    block.add(base.FLOW, None, name)
        if len(tokens) > 1 and tokens[0].kind == "param" and tokens[1].text == "=":
            target = tokens[0].text.lstrip("#")
            if not target.isdigit() or _system_variable(int(target)):
                block.add(base.OFFSET, None, f"{tokens[0].text}=")

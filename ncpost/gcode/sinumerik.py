"""Siemens SINUMERIK: `;` comments, `X=AC(..)`/`X=IC(..)`, DIAMON/DIAMOF/DIAM90, R-parameters,
labels, G53/G153/SUPA.

Case-insensitive. A user name needs two leading letters (or `_`), so a letter followed by a digit
is an address (`X10`, `G1`, `R1`); `X1=` is an axis name and refused. A name the handler does not
know may be a subprogram call, so it is refused unless the program declares it with DEF.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, ClassVar, NamedTuple

from ncpost.errors import BadInput
from ncpost.gcode import base
from ncpost.gcode.base import HARMLESS, Block, Modes, XRef
from ncpost.gcode.numbers import code_number
from ncpost.gcode.wordaddr import X_ANY, comment_text, plain_structure

if TYPE_CHECKING:
    from ncpost.profile import Profile

_WS = re.compile(r"[ \t]*", re.ASCII)

G_CODES: base.CodeTable = {
    **base.CORE_G_CODES,
    "4": HARMLESS,  # dwell: F (seconds) or S (revolutions); X with it is refused
    "9": HARMLESS,
    "25": HARMLESS, "26": HARMLESS,  # spindle limits with S; working area with X is refused
    "34": (base.MOTION, "line"), "35": (base.MOTION, "line"),
    "331": (base.MOTION, "line"), "332": (base.MOTION, "line"), "63": (base.MOTION, "line"),
    "450": HARMLESS, "451": HARMLESS,
    "153": (base.MACHINE, None),
    "500": HARMLESS,
    "58": (base.CONFLICT, None), "59": (base.CONFLICT, None),
    "60": HARMLESS, "641": HARMLESS, "642": HARMLESS, "643": HARMLESS,
    "644": HARMLESS, "645": HARMLESS, "601": HARMLESS, "602": HARMLESS, "603": HARMLESS,
    "621": HARMLESS,
    "70": (base.UNITS, "inch"), "700": (base.UNITS, "inch"),
    "71": (base.UNITS, "mm"), "710": (base.UNITS, "mm"),
    "74": (base.REFUSE, "reference point approach is not supported"),
    "75": (base.REFUSE, "fixed point approach is not supported"),
    "93": HARMLESS,
    "92": HARMLESS,  # with S: spindle speed limit for G96 (not an offset here); X is refused
    "290": HARMLESS,  # Siemens mode (the one this handler reads)
    "291": (base.REFUSE, "ISO dialect mode: the program would be read as ISO code"),
    "961": HARMLESS, "962": HARMLESS, "971": HARMLESS, "972": HARMLESS, "973": HARMLESS,
    "110": (base.REFUSE, "pole programming: positions become polar"),
    "111": (base.REFUSE, "pole programming: positions become polar"),
    "112": (base.REFUSE, "pole programming: positions become polar"),
    **dict.fromkeys((str(code) for code in range(505, 600)), HARMLESS),  # settable offsets
}

M_CODES: base.CodeTable = {**base.CORE_M_CODES, "17": (base.FLOW, None)}  # M17: return
_FLOW = {
    "GOTOF", "GOTOB", "GOTO", "GOTOC", "GOTOS", "IF", "ELSE", "ENDIF", "WHILE", "ENDWHILE",
    "FOR", "TO", "ENDFOR", "REPEAT", "UNTIL", "LOOP", "ENDLOOP", "CASE", "OF", "DEFAULT",
    "REPEATB", "RET",
}
_GOTO = {"GOTOF", "GOTOB", "GOTO", "GOTOC"}
_KEYWORDS: dict[str, tuple[str, str | None] | None] = {
    "DIAMON": (base.DIAMETER, "diameter"), "DIAMOF": (base.DIAMETER, "radius"),
    "DIAM90": (base.DIAMETER, "diam90"),
    "SUPA": (base.MACHINE, None),
    "TRANS": (base.CONFLICT, None), "ATRANS": (base.CONFLICT, None),
    "CTRANS": (base.CONFLICT, None), "CFINE": (base.CONFLICT, None),
    "PRESETON": (base.OFFSET, "position"),
    "CALL": (base.CALL, None), "PCALL": (base.CALL, None), "MCALL": (base.CALL, None),
    "EXTCALL": (base.CALL, None),
    "CT": (base.MOTION, "arc"),
}
_KEYWORDS.update(dict.fromkeys(_FLOW, (base.FLOW, None)))
for _name, _why in {
    "CIP": "circle through an intermediate point: its I1/J1/K1 point is not shifted",
    "AP": "polar coordinates: X is no longer a position", "RP": "polar coordinates",
    "POS": "positioning axis move", "POSA": "positioning axis move",
    "ROT": "frame rotation mixes X with other axes", "AROT": "frame rotation",
    "ROTS": "frame rotation", "AROTS": "frame rotation", "CROT": "frame rotation",
    "CROTS": "frame rotation", "SCALE": "scaling", "ASCALE": "scaling", "CSCALE": "scaling",
    "MIRROR": "mirroring reverses X", "AMIRROR": "mirroring reverses X",
    "CMIRROR": "mirroring reverses X", "TOFRAME": "tool frame", "TOROT": "tool frame",
    "PAROT": "workpiece rotation frame", "MEAFRAME": "measured frame",
    "TRANSMIT": "kinematic transformation", "TRACYL": "kinematic transformation",
    "TRAORI": "kinematic transformation", "TRAANG": "kinematic transformation",
    "DIAMONA": "axis-specific diameter programming", "DIAMOFA": "axis-specific diameter",
    "DIAM90A": "axis-specific diameter", "DIAMCHANA": "axis-specific diameter",
    "DIAMCHAN": "axis-specific diameter", "DIACYCOFA": "axis-specific diameter",
    "PROC": "a subprogram definition in a main program",
}.items():
    _KEYWORDS[_name] = (base.REFUSE, _why)
_KEYWORDS.update(dict.fromkeys((
    "AND", "OR", "NOT", "XOR", "B_AND", "B_OR", "B_NOT", "B_XOR", "DIV", "MOD", "SIN", "COS",
    "TAN", "ASIN", "ACOS", "ATAN2", "SQRT", "POT", "ABS", "TRUNC", "ROUND", "ROUNDUP", "LN",
    "EXP", "MINVAL", "MAXVAL", "BOUND", "TRUE", "FALSE", "MSG", "SETAL", "STOPRE", "WAITM",
    "WAITE", "WAITS", "SOFT", "BRISK", "DRIVE", "FFWON", "FFWOF", "CFC", "CFTCP", "CFIN",
    "SPOS", "SPOSA", "LIMS", "SF", "ADIS", "ADISPOS", "OFFN", "CR", "AR", "TRAFOOF",
    "GWPSON", "GWPSOF", "FA", "FL", "ACC", "OVRA", "STAT", "TU", "RPL",
)))
_DECLARE = {"DEF"}
_FORMS = {"AC": "ac", "IC": "ic", "DAC": "dac", "RAC": "rac", "DIC": "dic", "RIC": "ric"}
_AXES = set("YZABCUVW")
_OTHER = set("DEFHIJKNPQRST")
_PLAIN_LETTERS = "ABCDFHIJKNSTUVWYZ"
# X values the fast path takes: X<number>, and X=AC(<number>)/X=IC(<number>) without spaces
_X_PLAIN = rf"(?:{X_ANY}|=[AI]C\({X_ANY}\))"


class Tok(NamedTuple):
    # "word" (X10), "ext" (R1=, X1=), "assign" (X=), "bare" (X), "name", "number", "op",
    # "string", "comment"
    kind: str
    text: str
    start: int
    end: int
    letter: str = ""
    value: str = ""


_TOKEN = re.compile(
    r"""(?P<ws>[ \t]+)
    |(?P<comment>;.*)
    |(?P<string>"[^"]*")
    |(?P<name>(?:[_$]|[A-Za-z](?=[A-Za-z_]))[A-Za-z0-9_]*)
    |(?P<ext>[A-Za-z]\d+)[ \t]*=(?!=)
    |(?P<assign>[A-Za-z][ \t]*=)(?!=)
    |(?P<word>[A-Za-z])(?P<value>[-+]?(?:\d+(?:\.\d*)?|\.\d+))
    |(?P<bare>[A-Za-z])
    |(?P<number>\d+(?:\.\d*)?|\.\d+)
    |(?P<op>==|<>|<=|>=|<<|[=+\-*/<>()\[\],:])""",
    re.X | re.ASCII,
)


def scan(text: str, lineno: int, source: str) -> list[Tok]:
    """Every character of the line in some token (one regex match per token)."""
    tokens: list[Tok] = []
    pos = _WS.match(text).end()
    if text.startswith("/", pos):
        pos += 2 if pos + 1 < len(text) and text[pos + 1] in "0123456789" else 1
    size = len(text)
    match_at = _TOKEN.match
    while pos < size:
        match = match_at(text, pos)
        if match is None:
            if text[pos] == '"':
                raise BadInput("string '\"' is not closed on its line", source=source,
                               line=lineno)
            raise BadInput(f"unexpected character '{text[pos]}'", source=source, line=lineno)
        kind = match.lastgroup
        end = match.end()
        if kind in ("word", "value"):
            letter = text[pos].upper()
            tokens.append(Tok("word", match.group(), pos, end, letter, match.group("value")))
        elif kind in ("ext", "assign", "bare"):
            tokens.append(Tok(kind, match.group(kind), pos, end, text[pos].upper()))
        elif kind != "ws":
            tokens.append(Tok(kind, match.group(), pos, end))
        pos = end
    return tokens


class Sinumerik(base.Dialect):
    name = "sinumerik"
    ignore_case = True
    comment_format = "; {}"
    start_patterns: ClassVar[tuple[re.Pattern[str], ...]] = (
        re.compile(r"%_N_\w+_(?:MPF|SPF)[ \t]*", re.I | re.ASCII),
        re.compile(r";\$PATH=.*", re.ASCII),
    )

    shift_line = re.compile(r"TRANS X([-+]?(?:\d+(?:\.\d*)?|\.\d+))", re.ASCII)
    signature = re.compile(
        r"%_N_\w+_(?:MPF|SPF)|;\$PATH=|\b[A-Z]=(?:AC|IC|DAC|DIC|RAC|RIC)\(|\bR\d+[ \t]*=|"
        r"\b(?:DIAMON|DIAMOF|DIAM90|SUPA|G153|TRANS|ATRANS|GOTOF|GOTOB|MSG|CYCLE\d+)\b|"
        r"\bDEF[ \t]+(?:REAL|INT|BOOL|STRING|AXIS|CHAR|FRAME)\b",
        re.I | re.ASCII,
    )

    def __init__(self, profile: Profile) -> None:
        super().__init__(profile)
        self.declared: set[str] = set()
        self.structure = plain_structure(
            _PLAIN_LETTERS, _X_PLAIN, comments=(rf";{comment_text('')}*(?=\r?\Z)",),
            ignore_case=True,
        )

    def shift_lines(self, value: str, modes: Modes) -> tuple[str, str]:
        return f"TRANS X{value}", "TRANS"

    def parse(self, content: str, lineno: int, source: str, modes: Modes) -> Block:
        block = Block(lineno)
        if self.start_patterns[0].fullmatch(content):
            return block  # %_N_NAME_MPF: the archive's program name line
        tokens = [t for t in scan(content, lineno, source) if t.kind != "comment"]
        tokens = self._strip_label(tokens)
        if tokens and tokens[0].kind == "name" and tokens[0].text.upper() in _DECLARE:
            self._declare(tokens, block, source)
            return block
        index = 0
        while index < len(tokens):
            index = self._item(tokens, index, block, source)
        if len(block.xs) > 1:
            raise BadInput("two X words in one block", source=source, line=lineno)
        if block.xs and any(t.kind == "word" and t.letter == "G"  # X=.. forms too
                            and t.value.lstrip("0") in ("4", "25", "26", "92") for t in tokens):
            block.add(base.REFUSE, "X in this block is not an end point", "G4/G25/G26/G92")
        return block

    @staticmethod
    def _strip_label(tokens: list[Tok]) -> list[Tok]:
        if tokens and tokens[0].kind == "word" and tokens[0].letter == "N":
            tokens = tokens[1:]
        elif len(tokens) > 1 and tokens[0].text == ":" and tokens[1].kind == "number":
            tokens = tokens[2:]
        if len(tokens) > 1 and tokens[0].kind in ("name", "word") and tokens[1].text == ":":
            tokens = tokens[2:]
        return tokens

    def _declare(self, tokens: list[Tok], block: Block, source: str) -> None:
        """`DEF REAL NAME1, NAME2=5`: the names become known variables."""
        for token in tokens[2:]:
            if token.kind == "name":
                self.declared.add(token.text.upper())
            elif token.kind in ("word", "ext", "assign", "bare") and token.letter == "X":
                raise BadInput("X as a variable name", source=source, line=block.lineno)

    def _item(self, tokens: list[Tok], index: int, block: Block, source: str) -> int:
        token = tokens[index]
        kind = token.kind
        if kind == "word":
            self._address(token, block, source)
        elif kind == "assign" and token.letter == "X":
            return self._x_assign(tokens, index, block)
        elif kind == "assign" and token.letter == "I":
            nxt = tokens[index + 1] if index + 1 < len(tokens) else None
            form = _FORMS.get(nxt.text.upper()) if nxt is not None else None
            if nxt is not None and nxt.kind == "name" and form not in (None, "ic"):
                block.add(base.REFUSE, "absolute arc centre is not shifted", token.text)
        elif kind == "ext" and token.letter == "X":
            block.add(base.REFUSE, "axis name (machine axis of X?) is not supported", token.text)
        elif kind == "ext" and token.letter in ("I", "J", "K"):
            block.add(base.REFUSE, "intermediate point of CIP is not shifted", token.text)
        elif kind == "bare" and token.letter == "X":
            raise BadInput("X without a value", source=source, line=block.lineno)
        elif kind == "name":
            return self._name(tokens, index, block, source)
        return index + 1

    def _address(self, token: Tok, block: Block, source: str) -> None:
        letter = token.letter
        if letter == "X":
            value_start = token.start + 1
            block.xs.append(XRef(value_start, token.end, token.value, "num"))
            block.axis_words = True
        elif letter == "G":
            base.table_effect(G_CODES, code_number(token.value),
                              token.text, block)
        elif letter == "M":
            base.table_effect(M_CODES, code_number(token.value), token.text, block, unknown=None)
        elif letter == "L":
            block.add(base.CALL, None, token.text)
        elif letter in _AXES:
            block.axis_words = True
        elif letter not in _OTHER:
            raise BadInput(f"address {letter} is not supported", source=source,
                           line=block.lineno)

    def _x_assign(self, tokens: list[Tok], index: int, block: Block) -> int:
        """`X=10`, `X=-10`, `X=AC(10)`, `X=IC(-2)`, `X=DAC(..)`...; else an expression."""
        block.axis_words = True
        rest = tokens[index + 1 : index + 6]
        texts = [t.text.upper() for t in rest]
        sign = 1 if texts[:1] in (["-"], ["+"]) else 0
        if len(rest) > sign and rest[sign].kind == "number":
            start = rest[0].start
            number = rest[sign]
            if self._ends_here(tokens, index + 2 + sign):
                text = "".join(t.text for t in rest[: sign + 1])
                block.xs.append(XRef(start, number.end, text, "num"))
                return index + 2 + sign
        form = _FORMS.get(texts[0]) if texts else None
        if form is not None and texts[1:2] == ["("]:
            inner = 3 if texts[2:3] in (["-"], ["+"]) else 2
            if (len(rest) > inner + 1 and rest[inner].kind == "number"
                    and rest[inner + 1].text == ")"):
                start = rest[2].start
                text = "".join(t.text for t in rest[2 : inner + 1])
                block.xs.append(XRef(start, rest[inner].end, text, form))
                return index + inner + 3
        block.xs.append(XRef(tokens[index].end, tokens[index].end, "".join(texts), "expr"))
        return self._skip_expression(tokens, index + 1)

    @staticmethod
    def _ends_here(tokens: list[Tok], index: int) -> bool:
        return index >= len(tokens) or tokens[index].kind not in ("op", "number") or \
            tokens[index].text in (")", "]", ",")

    @staticmethod
    def _skip_expression(tokens: list[Tok], index: int) -> int:
        """Past one expression: operands joined by operators, brackets balanced."""
        depth = 0
        operand = True
        while index < len(tokens):
            text = tokens[index].text
            if text in ("(", "["):
                depth += 1
                operand = True
            elif text in (")", "]"):
                depth -= 1
                operand = False
            elif depth > 0 or tokens[index].kind == "op":
                operand = operand or tokens[index].kind == "op"
            elif operand:
                operand = False
            else:
                break
            index += 1
        return index

    def _name(self, tokens: list[Tok], index: int, block: Block, source: str) -> int:
        token = tokens[index]
        name = token.text.upper()
        nxt = tokens[index + 1] if index + 1 < len(tokens) else None
        if name.startswith("$"):
            return self._system_variable(tokens, index, block)
        if name.startswith("CYCLE"):
            block.add(base.REFUSE, "cycle call: the cycle's X values are not shifted", token.text)
            return index + 1
        if name in _GOTO:
            block.add(base.FLOW, None, token.text)
            return index + 2  # the label
        if name in _KEYWORDS:
            entry = _KEYWORDS[name]
            if entry is not None and entry[0] == base.REFUSE:
                raise BadInput(f"{token.text}: {entry[1]}", source=source, line=block.lineno)
            if entry is not None:
                block.add(entry[0], entry[1], token.text)
        elif name not in self.declared and name not in _FORMS:
            raise BadInput(
                f"unknown name {token.text} (a subprogram call, or a variable without DEF?)",
                source=source, line=block.lineno,
            )
        if nxt is not None and nxt.text == "[":
            end = self._bracket_end(tokens, index + 1)
            has_x = any(t.kind == "bare" and t.letter == "X" for t in tokens[index + 2 : end])
            if has_x and name not in ("FA", "FL", "ACC", "OVRA"):
                block.add(base.REFUSE, "X as an axis argument is not supported", token.text)
            return end
        if nxt is not None and nxt.text == "(" and name in ("CTRANS", "CFINE"):
            return self._bracket_end(tokens, index + 1)
        return index + 1

    def _system_variable(self, tokens: list[Tok], index: int, block: Block) -> int:
        end = index + 1
        if end < len(tokens) and tokens[end].text == "[":
            end = self._bracket_end(tokens, end)
        if end < len(tokens) and tokens[end].text == "=":
            block.add(base.OFFSET, None, f"{tokens[index].text}=")
        return end

    @staticmethod
    def _bracket_end(tokens: list[Tok], index: int) -> int:
        opening = tokens[index].text
        closing = "]" if opening == "[" else ")"
        depth = 0
        for position in range(index, len(tokens)):
            text = tokens[position].text
            if text == opening:
                depth += 1
            elif text == closing:
                depth -= 1
                if depth == 0:
                    return position + 1
        return len(tokens)

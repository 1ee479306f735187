"""What every dialect handler gives the rewriter: a parsed block and the fast-path patterns.

A handler turns one line into a `Block`: where its X values are and in which form, and the
effects its codes have (`Effect`), named by kind. The rewriter (engine.py) applies the same
rules to every dialect, so a dialect module is only its syntax and its table of codes.

Dialects register themselves: every `Dialect` subclass with a `name` is known by that name once
its module is imported. The shipped ones are imported on first look-up (`_SHIPPED`); another
package adds one by declaring its module under the entry-point group `ncpost.dialects`. The
profile checks `nc.dialect` against this registry.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
from dataclasses import dataclass, field
from decimal import Decimal
from functools import cached_property
from typing import TYPE_CHECKING, ClassVar, NamedTuple

from ncpost.errors import BadInput

if TYPE_CHECKING:
    from ncpost.profile import Profile

_SHIPPED = ("ncpost.gcode.fanuc", "ncpost.gcode.linuxcnc", "ncpost.gcode.sinumerik")
ENTRY_POINTS = "ncpost.dialects"
_REGISTRY: dict[str, type[Dialect]] = {}
_loaded = False


@dataclass(frozen=True)
class Modes:
    """The modal state that decides what an X word means. `None` is "not known"."""

    distance: str | None = None  # "abs" (G90) or "inc" (G91)
    diameter: str = "radius"  # "radius", "diameter", or "diam90" (diameter under G90 only)
    arc: str = "inc"  # arc centre I: "inc" (G91.1, the default) or "abs" (G90.1)
    plane: str | None = None  # "xy", "zx", "yz" or "other"


# Effect kinds (Effect.kind) and what the rewriter does with them.
DISTANCE = "distance"  # value: "abs" | "inc"
ARC = "arc"  # value: "abs" | "inc"
DIAMETER = "diameter"  # value: "radius" | "diameter" | "diam90"
PLANE = "plane"  # value: "xy" | "zx" | "yz" | "other"
UNITS = "units"  # value: "mm" | "inch"
MACHINE = "machine"  # X in this block is in machine coordinates: never shifted
DWELL = "dwell"  # X in this block is a dwell time (FANUC G4), never a position
OFFSET = "offset"  # sets/changes an offset; value "position" if relative to where the axis is
HOME = "home"  # G28/G30: X is an intermediate point
CONFLICT = "conflict"  # sets the very shift the work-shift strategy uses (G52, TRANS, ...)
CANNED = "canned"  # a drilling-type canned cycle starts
CANNED_OFF = "canned-off"  # G80 or a motion code ends it
MOTION = "motion"  # value: "arc" for G2/G3, "line" otherwise
CALL = "call"  # a subprogram or macro call
FLOW = "flow"  # a jump, loop, conditional or subprogram definition
END = "end"  # end of program (M30, M2, ...)
PROGRAM = "program"  # a program number line starts a (new) program
CYCLE = "cycle"  # a cycle that moves from where the axis stands (FANUC lathe G70-G76)
REFUSE = "refuse"  # value: why

# What nc.startup_modes may state (G80 too: it changes none of them).
STARTUP_KINDS = frozenset({DISTANCE, ARC, DIAMETER, PLANE, UNITS, CANNED_OFF})
# G-codes, mode names
_STARTUP_WORD = re.compile(r"G\d+(?:\.\d+)?|[A-Z_]{2}[A-Z0-9_]*", re.I | re.ASCII)
_BLEND_TOLERANCE = re.compile(r"[PQ][-+]?(?:\d+(?:\.\d*)?|\.\d+)", re.I | re.ASCII)  # G64 P0.01


class Effect(NamedTuple):
    kind: str
    value: str | None
    label: str  # the code as written, for messages


class XRef(NamedTuple):
    """One X (or absolute-centre I) value in a line: `start:end` is the value text's span."""

    start: int
    end: int
    text: str
    # "num": read per G90/G91; "ac"/"ic": absolute/incremental whatever G90/G91 says;
    # "dac"/"rac": absolute diameter/radius; "dic"/"ric": incremental; "expr": not a number.
    form: str = "num"
    axis: str = "X"
    # How a value without decimal point is read (FANUC): "mm" or "increments".
    reading: str = "mm"


@dataclass
class Block:
    """One parsed line. Handlers fill it; the engine reads it."""

    lineno: int
    xs: list[XRef] = field(default_factory=list)
    centres: list[XRef] = field(default_factory=list)  # I words (arc centre in X)
    effects: list[Effect] = field(default_factory=list)
    axis_words: bool = False  # any axis word at all (work-shift needs the modes set first)
    subs_defined: tuple[str, ...] = ()
    subs_called: tuple[str, ...] = ()

    kinds: set[str] = field(default_factory=set)

    def add(self, kind: str, value: str | None, label: str) -> None:
        self.effects.append(Effect(kind, value, label))
        self.kinds.add(kind)

    def has(self, kind: str) -> bool:
        return kind in self.kinds

    def first(self, kind: str) -> Effect | None:
        return next((effect for effect in self.effects if effect.kind == kind), None)


class Dialect:
    """The interface of a dialect handler; subclasses give syntax and code tables."""

    name: ClassVar[str]
    # A shift amount written into the program needs a decimal point (FANUC reads `X1` as
    # increments on many controls).
    point_required: ClassVar[bool] = False
    ignore_case: ClassVar[bool] = False
    # Patterns for the optional lines that make up a program's start, in order.
    start_patterns: ClassVar[tuple[re.Pattern[str], ...]] = ()
    # Work-shift: the start line sets G90 (so the program must set its own mode first), and
    # whether the control is known to read the shift right in diameter programming.
    shift_sets_distance: ClassVar[bool] = False
    shift_diameter_safe: ClassVar[bool] = False
    # The work-shift start line as `shift_lines` writes it, its value as group 1.
    shift_line: ClassVar[re.Pattern[str]]
    # Fast path: the pattern a plain line's skeleton (digits as 9) must match, without LF.
    structure: re.Pattern[str] | None = None
    # Text that marks a line as this dialect's (a program number, a mode name, a form only it
    # has): a line another dialect cannot read is said to look like this one.
    signature: ClassVar[re.Pattern[str] | None] = None

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            register(cls)

    def __init__(self, profile: Profile) -> None:
        self.profile = profile

    @cached_property
    def startup(self) -> dict[str, str]:
        """The control's power-up modes (`nc.startup_modes`) by effect kind; {}: not stated."""
        text = self.profile.nc.startup_modes
        return startup_effects(self, text) if text else {}

    def initial_modes(self) -> Modes:
        startup = self.startup
        diameter = "diameter" if self.profile.nc.diameter_mode else "radius"
        return Modes(distance=startup.get(DISTANCE), diameter=startup.get(DIAMETER, diameter),
                     arc=startup.get(ARC, "inc"), plane=startup.get(PLANE))

    def initial_units(self) -> str | None:
        """The unit in force before the program sets one; None: not known."""
        return self.startup.get(UNITS)

    def parse(self, content: str, lineno: int, source: str, modes: Modes) -> Block:
        raise NotImplementedError

    comment_format: ClassVar[str] = "({})"  # how ncpost writes a comment
    other_comment_formats: ClassVar[tuple[str, ...]] = ()  # what else is a comment line

    @classmethod
    def comment(cls, text: str) -> str:
        return cls.comment_format.format(text)


    def shift_lines(self, value: str, modes: Modes) -> tuple[str, str]:
        """The work-shift strategy's (start, cancel) lines for a physical shift `value`."""
        raise NotImplementedError

    def shift_value(self, offset: Decimal, modes: Modes) -> Decimal:
        """The number the work-shift start line carries for a physical shift `offset`."""
        return offset

    def parse_shift_line(self, content: str) -> Decimal | None:
        """The value of a work-shift start line this handler writes, or None (measure_shift)."""
        match = self.shift_line.fullmatch(content)
        return Decimal(match.group(1)) if match else None


CodeTable = dict[str, "tuple[str, str | None] | None"]
HARMLESS = None  # a table entry: the code is known not to move X in an unexpected way

# G-codes that mean the same on every shipped control; dialect tables start from this one (or
# from wordaddr.ISO_G_CODES) and override or add. A code in no table is refused.
CORE_M_CODES: CodeTable = {"2": (END, None), "30": (END, None)}  # program end
CORE_G_CODES: CodeTable = {
    "0": (MOTION, "line"), "1": (MOTION, "line"), "2": (MOTION, "arc"), "3": (MOTION, "arc"),
    "33": (MOTION, "line"),  # thread cutting: X is an end point
    "17": (PLANE, "xy"), "18": (PLANE, "zx"), "19": (PLANE, "yz"),
    "40": HARMLESS, "41": HARMLESS, "42": HARMLESS,  # cutter / nose radius compensation
    "53": (MACHINE, None),
    "54": HARMLESS, "55": HARMLESS, "56": HARMLESS, "57": HARMLESS,  # work offsets in force
    "64": HARMLESS,  # continuous-path mode
    "90": (DISTANCE, "abs"), "91": (DISTANCE, "inc"),
    "94": HARMLESS, "95": HARMLESS, "96": HARMLESS, "97": HARMLESS,  # feed and speed modes
}


UNKNOWN_G = (REFUSE, "G-code not supported (not known to be safe)")
UNKNOWN_M = (REFUSE, "M-code not supported (not known to be safe)")


def table_effect(table: CodeTable, code: str, label: str, block: Block,
                 unknown: tuple[str, str | None] | None = UNKNOWN_G) -> None:
    """Add a code's effect from a dialect's table; a code not in it has the effect `unknown`
    (refused as not known to be safe, unless the dialect says otherwise)."""
    entry = table.get(code, unknown)
    if entry is not None:
        block.add(entry[0], entry[1], label)


def register(cls: type[Dialect]) -> type[Dialect]:
    """Make a dialect known by its name (done for every named subclass of `Dialect`)."""
    known = _REGISTRY.get(cls.name)
    if known is not None and known.__qualname__ != cls.__qualname__:
        raise ValueError(f"NC dialect {cls.name!r} is registered twice ({known}, {cls})")
    _REGISTRY[cls.name] = cls
    return cls


def _load() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in _SHIPPED:
        importlib.import_module(module)
    for entry in importlib.metadata.entry_points(group=ENTRY_POINTS):
        entry.load()


def dialect_names() -> tuple[str, ...]:
    """The names of every registered dialect, sorted."""
    _load()
    return tuple(sorted(_REGISTRY))


def unknown_dialect(name: object) -> str:
    return f"unknown NC dialect {name!r} (known: {', '.join(dialect_names())})"


def handler_class(name: str) -> type[Dialect]:
    """The handler registered under a dialect name."""
    _load()
    handler = _REGISTRY.get(name)
    if handler is None:
        raise BadInput(unknown_dialect(name), key="nc.dialect")
    return handler


def startup_effects(dialect: Dialect, text: str) -> dict[str, str]:
    """The modes a start-up code sets, by effect kind; ValueError says what is wrong with it.

    Only G-codes (and SINUMERIK's mode names) that set a mode the rewriter tracks, or that the
    dialect's table knows to change nothing that matters, may stand there; LinuxCNC's
    `G64 P<tolerance>` too, so its RS274NGC_STARTUP_CODE can be copied as it is."""
    items = text.split()
    if not items:
        raise ValueError("names no mode code")
    for index, item in enumerate(items):
        blend = index and items[index - 1].upper() == "G64" and _BLEND_TOLERANCE.fullmatch(item)
        if not (_STARTUP_WORD.fullmatch(item) or blend):
            raise ValueError(f"{item} is not a mode code")
    try:
        block = dialect.parse(" ".join(items), 1, "nc.startup_modes", Modes())
    except BadInput as exc:
        raise ValueError(exc.problem) from None
    if block.xs or block.centres or block.axis_words:
        raise ValueError("axis words are no modes")
    found: dict[str, Effect] = {}
    for effect in block.effects:
        if effect.kind == REFUSE:
            raise ValueError(f"{effect.label}: {effect.value}")
        if effect.kind not in STARTUP_KINDS:
            raise ValueError(
                f"{effect.label} is not a mode ncpost takes at start-up (distance, unit, plane, "
                "arc-centre and diameter modes, and codes that change none of them)"
            )
        other = found.setdefault(effect.kind, effect)
        if other.value != effect.value:
            raise ValueError(f"{other.label} and {effect.label} contradict each other")
    return {kind: effect.value for kind, effect in found.items()
            if kind != CANNED_OFF and effect.value is not None}


def startup_problem(nc: object, text: str) -> str | None:
    """What is wrong with `text` as `nc.startup_modes` of the profile section `nc`, or None."""
    from ncpost.profile import Profile  # the dialect reads its settings from a profile

    dialect = handler_class(nc.dialect)(Profile.model_construct(nc=nc))
    try:
        modes = startup_effects(dialect, text)
    except ValueError as exc:
        return str(exc)
    if nc.diameter_mode and modes.get(DIAMETER, "diameter") != "diameter":
        return "states radius programming, but nc.diameter_mode is true"
    return None


def looks_like(content: str, expected: str) -> list[str]:
    """The other dialects whose signature this line has (none if the expected one's too)."""
    own = handler_class(expected).signature
    if own is not None and own.search(content):
        return []
    return [name for name in dialect_names() if name != expected
            and (pattern := _REGISTRY[name].signature) is not None and pattern.search(content)]


def load_dialect(profile: Profile) -> Dialect:
    return handler_class(profile.nc.dialect)(profile)


def refuse(source: str, lineno: int | None, problem: str) -> BadInput:
    return BadInput(problem, source=source, line=lineno)

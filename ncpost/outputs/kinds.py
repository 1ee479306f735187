"""The shipped output kinds and their keys (docs/interface.md, "Feature outputs")."""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal

from ncpost.outputs.forms import TYPE_NAMES, OffsetControl, OffsetForm, form_for, type_names
from ncpost.outputs.keys import Choice, Exact, Seconds, Text, Whole, key
from ncpost.outputs.registry import OutputConfig, OutputKind, register

# A file name in the job folder: no path, no leading dot.
FILE_NAME = Text(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}",
                 "a file name (letters, digits, '_', '-', '.'; no path; at most 64)")
# A path to a LinuxCNC INI file; relative to the profile's folder.
INI_PATH = Text(r"[^\x00-\x1f]{1,4096}", "a path to the LinuxCNC INI file")


@register
@dataclass(frozen=True, kw_only=True)
class ProgramOutput(OutputConfig):
    kind = OutputKind.PROGRAM
    help = "the master program with the feature's X words shifted, dropped into the job folder"


@register
@dataclass(frozen=True, kw_only=True)
class LinuxCNCOutput(OutputConfig):
    kind = OutputKind.LINUXCNC
    help = "the tool's X offset in a running LinuxCNC's tool table kept at base + offset"

    tool: int = key(Whole(ge=1), "the LinuxCNC tool number whose X offset ncpost keeps")
    ini: str | None = key(INI_PATH, "the running LinuxCNC's INI file (its [EMC] NML_FILE "
                                    "reaches it; relative: to the profile's folder); none: "
                                    "LinuxCNC's default NML file", None)
    idle_timeout: float = key(Seconds(), "how long a write waits for the interpreter to be "
                                         "idle before it alarms", 60.0)


@register
@dataclass(frozen=True, kw_only=True)
class OffsetProgramOutput(OutputConfig):
    kind = OutputKind.OFFSET_PROGRAM
    help = "a short program that sets the tool's offset to base + offset, dropped into the " \
           "job folder, called at each cycle start"

    control: str = key(Choice(tuple(c.value for c in OffsetControl)),
                       "the control that runs the program")
    type: str = key(Choice(TYPE_NAMES, "a type of the control in the table below"),
                       "the offset the program sets")
    number: int = key(Whole(ge=1, le=9999), "FANUC: the offset number (G10 P); SINUMERIK: "
                                            "the tool number t of $TC_DP..[t,d]")
    edge: int | None = key(Whole(ge=1, le=32000), "SINUMERIK: the cutting edge d (D number); "
                                                  "none: 1", None)
    base: Decimal = key(Exact(), "the offset's value without correction (the released "
                                 "one): the program sets base + offset", Decimal(0))
    file: str = key(FILE_NAME, "the program's file name in the job folder (FANUC: "
                               "O<number> and an extension, e.g. O9001.nc)")

    @property
    def form(self) -> OffsetForm:
        form = form_for(self.control, self.type)
        assert form is not None, "checked by problem()"
        return form

    @property
    def cutting_edge(self) -> int:
        return 1 if self.edge is None else self.edge

    def problem(self) -> tuple[str, str] | None:
        if form_for(self.control, self.type) is None:
            names = ", ".join(type_names(self.control))
            return "type", f"is no {self.control} offset type ({self.control}: {names})"
        if self.control == OffsetControl.FANUC and self.edge is not None:
            return "edge", "is for SINUMERIK only (FANUC offsets have no cutting edge)"
        if self.control == OffsetControl.FANUC and not fanuc_program_number(self.file):
            return "file", "must be O<1-8 digits> with an extension for FANUC (e.g. O9001.nc)"
        return None


def fanuc_program_number(file: str) -> str | None:
    """`O9001` for `O9001.nc`: the program number line a FANUC file starts with."""
    stem, dot, extension = file.partition(".")
    if (dot and extension and len(stem) >= 2 and stem[0] in "Oo" and stem[1:].isdigit()
            and len(stem) <= 9 and stem[1:].isascii()):
        return "O" + stem[1:]
    return None

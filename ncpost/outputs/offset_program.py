"""The offset program: a short FANUC or SINUMERIK subprogram that sets one tool offset to the
absolute value base + offset, for a feature whose output is `offset-program`.

The cell's main program calls it at each cycle start (FANUC `M98 P9001`, SINUMERIK the
subprogram's name) before the T/D selection that activates the offset. Absolute, never
incremental (no `U`, no `G91`): running it twice, or a re-dropped copy, sets the same value, so
a crash or a repeated drop can never stack a correction (docs/outputs.md).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_bytes
from ncpost.gcode.numbers import EXACT, places_needed
from ncpost.outputs.forms import OffsetControl
from ncpost.outputs.kinds import OffsetProgramOutput, fanuc_program_number

NEWLINE = "\n"
# The program end each control reads as the end of a subprogram (ncpost.gcode.program_end).
SUBPROGRAM_END = {OffsetControl.FANUC: "M99", OffsetControl.SINUMERIK: "M17"}


def offset_places(resolution: Decimal) -> int:
    """The decimals every offset value is written with: those of `axis.resolution`."""
    return places_needed(Decimal(resolution))


def offset_value(output: OffsetProgramOutput, offset: Decimal, resolution: Decimal) -> Decimal:
    """base + offset, exact at the resolution's decimals; BadInput if `base` or `offset` has
    more decimals than the resolution (the control would be set to a rounded value)."""
    places = offset_places(resolution)
    value = EXACT.add(output.base, Decimal(offset))
    if places_needed(value) > places:
        raise BadInput(f"base {output.base} + offset {offset} = {value} has more decimals "
                       f"than axis.resolution {resolution} allows ({places})",
                       key="output.base")
    return value.quantize(Decimal(1).scaleb(-places), context=EXACT)


def render_offset_program(output: OffsetProgramOutput, offset: Decimal, resolution: Decimal,
                          header: str) -> bytes:
    """The program's bytes: the program start, `header` (the NCPOST comment line in the
    control's comment syntax, as a rewritten program has it), the one block that sets the
    offset to base + offset, and the subprogram end."""
    if "\n" in header or "\r" in header:
        raise ValueError("the header must be a single line without line ending")
    control = OffsetControl(output.control)
    text = format(offset_value(output, offset, resolution), "f")
    block = output.form.block(output.number, output.cutting_edge, text)
    lines = [header, block, SUBPROGRAM_END[control]]
    if control is OffsetControl.FANUC:
        number = fanuc_program_number(output.file)
        assert number is not None, "checked by load_output"
        # tape format: `%`, the program number, the blocks, the end, `%` (end of record)
        lines = ["%", number, *lines, "%"]
    return NEWLINE.join(lines).encode("ascii") + NEWLINE.encode("ascii")


@dataclass(frozen=True)
class Dropped:
    name: str
    sha256: str


class OffsetProgramDrop:
    """One feature's `offset-program` output: the program for a decision, into the job folder
    atomically (a temp file renamed over it: the control never reads half a program)."""

    def __init__(self, output: OffsetProgramOutput, resolution: Decimal, jobs: Path) -> None:
        self.output = output
        self.resolution = Decimal(resolution)
        self.jobs = Path(jobs)

    def render(self, offset: Decimal, header: str) -> bytes:
        return render_offset_program(self.output, offset, self.resolution, header)

    def apply(self, offset: Decimal, header: str) -> Dropped:
        """Drop the program setting base + `offset`; the same decision drops the same bytes."""
        data = self.render(offset, header)
        atomic_write_bytes(self.jobs / self.output.file, data)
        return Dropped(self.output.file, hashlib.sha256(data).hexdigest())

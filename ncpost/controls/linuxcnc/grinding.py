"""LinuxCNC in the demo's loop: the X shift of a program as LinuxCNC really executes it.

LinuxCNC runs the program (the job folder's, or the master for the first parts) to its end;
the part's size follows from where the X axis stood on the finishing pass: read while LinuxCNC
dwells in the spark-out (`G4`) after it, X at rest there by LinuxCNC's own sequencing, minus
the same position for the master.
"""

from __future__ import annotations

import re
import time
from decimal import Decimal
from pathlib import Path

from ncpost.controls.linuxcnc.link import LinuxCNCLink

# LinuxCNC's task must take each command (mode, open, run) within this: a task that does not
# answer a command for a minute is stuck, not slow (the program's own run has no such bound)
COMMAND_TIMEOUT = 60.0
# the program run fails only when LinuxCNC's status has not changed at all for this long
# (no move, no dwell counting down, no next block): however slowly a starved sim runs
STALL = 60.0
DWELL = re.compile(r"^\s*(?:N\d+\s*)?G0*4(?!\d)", re.IGNORECASE)


def finish_pass_line(text: str) -> int:
    """The 1-based number of the line before the program's first dwell (the spark-out)."""
    for index, line in enumerate(text.splitlines()):
        if DWELL.match(line):
            if index == 0:
                break
            return index  # 0-based index of the dwell = 1-based number of the line before
    raise ValueError("the program has no spark-out dwell (G4) after its finishing pass")


class LinuxCNCGrinding:
    """`shift_of(text)` for the simulated grinder, measured by running the program in LinuxCNC."""

    def __init__(self, link: LinuxCNCLink, master: Path, program: Path, resolution: Decimal):
        self.link = link
        self.master = Path(master)
        self.program = Path(program)
        self.resolution = Decimal(resolution)
        self.master_text = self.master.read_text(encoding="utf-8")
        self.seconds: list[float] = []  # wall time of each LinuxCNC run
        self._master_x: Decimal | None = None

    def _finish_x(self, path: Path, text: str) -> Decimal:
        started = time.monotonic()
        x, _ = self.link.run_and_sample(path, finish_pass_line(text), stall=STALL,
                                        timeout=COMMAND_TIMEOUT)
        self.seconds.append(time.monotonic() - started)
        if x is None:
            raise RuntimeError(f"LinuxCNC never showed X at rest in the spark-out dwell of "
                               f"{path}")
        return x.quantize(self.resolution)

    def shift_of(self, text: str) -> Decimal:
        path = self.master if text == self.master_text else self.program
        if path.read_text(encoding="utf-8") != text:
            raise RuntimeError(f"{path} changed before LinuxCNC could run it")
        if self._master_x is None and path != self.master:  # a part before it: never so far
            self._master_x = self._finish_x(self.master, self.master_text)
        x = self._finish_x(path, text)
        if self._master_x is None:  # the first part ground with the master is the reference
            self._master_x = x
        return x - self._master_x

"""Keep a tool's X offset in LinuxCNC's tool table at base + offset, idempotently.

base is the tool's X offset when ncpost first took the tool over. The state file records base,
the offset last written and the value written, and - before each write - the value about to be
written (`pending`). Every write is absolute (base + offset, never "add the change"), so
repeating it is harmless, and a crash between the write and the state commit leaves a table
value the state still knows as ncpost's own: nothing stacks on restart.

Any other value in the table is an operator's edit: ncpost refuses to overwrite it until
`adopt()` (the operator's value becomes base + the last offset, so the next write moves the
tool by the change of the offset only).
"""

from __future__ import annotations

import contextlib
import enum
import json
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from decimal import Decimal
from pathlib import Path

from ncpost.controls.linuxcnc.link import (
    ControlRefused,
    ControlStatus,
    ControlUnavailable,
    LinuxCNCLink,
)
from ncpost.fsutil import atomic_writer

STATE_VERSION = 1


class OffsetFault(enum.Enum):
    """Why a write did not happen; each is an alarm for the caller, who retries later."""

    UNAVAILABLE = "linuxcnc-unavailable"  # not running, not reachable, another machine's INI
    BUSY = "linuxcnc-busy"  # a program ran for the whole bounded wait, or the control refused
    OPERATOR_EDIT = "tool-table-edited"  # the table shows a value ncpost did not write
    MISMATCH = "write-mismatch"  # the read-back (stat channel or .tbl file) is not the value
    NO_TOOL = "tool-not-in-table"


class ToolOffsetError(RuntimeError):
    def __init__(self, fault: OffsetFault, message: str):
        super().__init__(message)
        self.fault = fault


@dataclass(frozen=True)
class ToolState:
    """What ncpost knows of one tool; all values in the table's units (mm), at resolution."""

    base: Decimal
    offset: Decimal
    written: Decimal  # the table value ncpost last confirmed (base + offset)
    pending: Decimal | None = None  # the value being written, until read back and committed
    part: int | None = None  # the part the written value is for (the NCPOST header's PART)

    def ours(self) -> set[Decimal]:
        return {self.written} | ({self.pending} if self.pending is not None else set())


@dataclass(frozen=True)
class WriteResult:
    tool: int
    base: Decimal
    offset: Decimal
    value: Decimal  # base + offset, now in the table
    wrote: bool  # False: the table already held the value (a repeat, or recovery)


def load_state(path: Path) -> dict[int, ToolState]:
    if not path.exists():
        return {}
    raw = json.loads(path.read_text(encoding="utf-8"))
    return {int(tool): _tool_state(fields) for tool, fields in raw["tools"].items()}


def _tool_state(fields: dict) -> ToolState:
    part = fields.get("part")
    values = {key: None if value is None else Decimal(value)
              for key, value in fields.items() if key != "part"}
    return ToolState(**values, part=None if part is None else int(part))


def save_state(path: Path, tools: dict[int, ToolState]) -> None:
    document = {
        "version": STATE_VERSION,
        "tools": {str(tool): {key: value if value is None or key == "part" else str(value)
                              for key, value in asdict(entry).items()}
                  for tool, entry in sorted(tools.items())},
    }
    with atomic_writer(path, mode="w") as handle:
        handle.write(json.dumps(document, indent=1) + "\n")


TOOL_LINE = re.compile(r"^\s*T(?P<tool>\d+)\b(?P<words>[^;]*)")


def tool_x_in_file(path: Path, tool: int) -> Decimal | None:
    """The X word of tool `tool` in a LinuxCNC .tbl file (None: no such tool or no X word)."""
    for line in path.read_text(encoding="utf-8").splitlines():
        match = TOOL_LINE.match(line)
        if match and int(match["tool"]) == tool:
            x = re.search(r"\bX([-+]?[\d.]+)", match["words"], re.IGNORECASE)
            return Decimal(x[1]) if x else Decimal(0)
    return None


# the writer's own bounded waits (s): a status without the tool read again, reads until
# three agree with the file, the .tbl file rewritten in place, the MDI of the write itself
READ_AGAIN = 3.0
SETTLE_READS = 10.0
FILE_REWRITE = 5.0
MDI_TIMEOUT = 10.0


def longest_write(idle_timeout: float, reply_timeout: float) -> float:
    """How long one `ToolOffsetWriter.write` may take at most: the sum of its bounded waits
    (the idle wait, the MDI, the read-backs) and the bridge's reply time around each. A caller
    waiting for a write to be done waits this long, never less."""
    return (idle_timeout + MDI_TIMEOUT + READ_AGAIN + FILE_REWRITE + SETTLE_READS
            + 3 * reply_timeout)


class ToolOffsetWriter:
    """Writes base + offset of a tool's X into LinuxCNC through `link`, state in `state_path`."""

    def __init__(self, link: LinuxCNCLink, state_path: Path, resolution: Decimal, *,
                 idle_timeout: float = 60.0,
                 after_control_write: Callable[[int, Decimal], None] | None = None):
        self.link = link
        self.state_path = Path(state_path)
        self.resolution = Decimal(resolution)
        self.idle_timeout = idle_timeout
        self._after_control_write = after_control_write  # the crash tests kill here

    @property
    def longest_write(self) -> float:
        return longest_write(self.idle_timeout, self.link.reply_timeout)

    def _at_resolution(self, value: Decimal) -> Decimal:
        return Decimal(value).quantize(self.resolution)

    def _idle_status(self, deadline: float) -> ControlStatus:
        try:
            return self.link.wait_idle(max(0.0, deadline - time.monotonic()))
        except ControlUnavailable as error:
            raise ToolOffsetError(OffsetFault.UNAVAILABLE, str(error)) from error
        except ControlRefused as error:
            raise ToolOffsetError(OffsetFault.BUSY, str(error)) from error

    def _table_x(self, status: ControlStatus, tool: int,
                 timeout: float = READ_AGAIN) -> Decimal:
        """The tool's X in `status`; a status without the tool is read again (bounded).

        Seen under load, in a stat channel attached just after a G10 L1: an empty tool table
        (and X 0 for a tool). A tool really missing stays missing, in the .tbl file too."""
        deadline = time.monotonic() + timeout
        while tool not in status.tool_x:
            if time.monotonic() > deadline:
                raise ToolOffsetError(OffsetFault.NO_TOOL, f"tool T{tool} is not in "
                                      f"LinuxCNC's tool table {status.tool_table_file}")
            time.sleep(0.05)
            self.link.close()  # a new bridge: its own, fresh view of the tool data
            try:
                status = self.link.status()
            except ControlUnavailable as error:
                raise ToolOffsetError(OffsetFault.UNAVAILABLE, str(error)) from error
        return self._at_resolution(status.tool_x[tool])

    def _known(self, tools: dict[int, ToolState], tool: int, current: Decimal) -> ToolState:
        """The tool's state, taking it over (base = the table's value) on first use."""
        if tool not in tools:
            tools[tool] = ToolState(base=current, offset=Decimal(0) * self.resolution,
                                    written=current)
            save_state(self.state_path, tools)
        entry = tools[tool]
        if current not in entry.ours():
            current = self._settled_table_x(tool)
        if current not in entry.ours():
            raise ToolOffsetError(
                OffsetFault.OPERATOR_EDIT,
                f"T{tool} X offset in LinuxCNC is {current}, ncpost wrote {entry.written}: "
                f"an operator edited the tool table; not overwritten until adopted "
                f"(ncpost adopts it as base {current - entry.offset} + offset {entry.offset})")
        return entry

    def _settled_table_x(self, tool: int, reads: int = 3,
                         timeout: float = SETTLE_READS) -> Decimal:
        """The table value as `reads` consecutive stat reads and the .tbl file agree on it.

        Seen under load: a stat read showing 0 for a tool whose table and file held ncpost's
        value; and, after LinuxCNC restarted, a bridge that attached while it came up reading
        0 for good (the module maps the tool data once per process). So a read that
        disagrees with the file is taken again by a new bridge process; an operator's edit is
        stable, in the file too, a glitch is not."""
        deadline = time.monotonic() + timeout
        values: list[Decimal] = []
        while True:
            try:
                status = self.link.status()
            except ControlUnavailable as error:
                raise ToolOffsetError(OffsetFault.UNAVAILABLE, str(error)) from error
            values = [*values[-(reads - 1):], self._table_x(status, tool)]
            in_file = (tool_x_in_file(status.tool_table_file, tool)
                       if status.tool_table_file else values[-1])
            if (len(values) == reads and len(set(values)) == 1 and in_file is not None
                    and self._at_resolution(in_file) == values[-1]):
                return values[-1]
            if time.monotonic() > deadline:
                raise ToolOffsetError(
                    OffsetFault.MISMATCH,
                    f"T{tool}: LinuxCNC's stat channel reads {[str(v) for v in values]}, its "
                    f"tool table file {status.tool_table_file} has {in_file}: not settled")
            if in_file is not None and self._at_resolution(in_file) != values[-1]:
                self.link.close()  # the next read from a new bridge, with fresh mappings
            time.sleep(0.05)

    def write(self, tool: int, offset: Decimal, part: int | None = None) -> WriteResult:
        """Make the table's X of `tool` base + offset; waits (bounded) for an idle interpreter.
        `part`: the part the value is for, kept in the state with it (a monitor's "done").

        Raises ToolOffsetError (with its fault) instead of writing when it cannot be done
        safely; the state is then unchanged except for a harmless `pending`."""
        offset = self._at_resolution(offset)
        deadline = time.monotonic() + self.idle_timeout
        tools = load_state(self.state_path)
        while True:
            status = self._idle_status(deadline)
            current = self._table_x(status, tool)
            entry = self._known(tools, tool, current)
            target = entry.base + offset
            if current == target:
                return self._commit(tools, tool, entry, offset, target, part, wrote=False)
            tools[tool] = replace(entry, pending=target)
            save_state(self.state_path, tools)  # before the write: a crash leaves it "ours"
            try:
                status = self.link.set_tool_x(tool, target, timeout=MDI_TIMEOUT)
            except ControlUnavailable as error:
                raise ToolOffsetError(OffsetFault.UNAVAILABLE, str(error)) from error
            except ControlRefused as error:
                if time.monotonic() > deadline:
                    raise ToolOffsetError(OffsetFault.BUSY, str(error)) from error
                continue  # a program started between the idle check and the write
            if self._after_control_write is not None:
                self._after_control_write(tool, target)
            self._check_read_back(status, tool, target)
            return self._commit(tools, tool, entry, offset, target, part, wrote=True)

    def _file_x(self, path: Path | None, tool: int, target: Decimal,
                timeout: float = FILE_REWRITE) -> Decimal | None:
        """The .tbl file's value; LinuxCNC rewrites the file in place, so a read may briefly
        see an old or a partial file: re-read (bounded) until it shows the target."""
        if path is None:
            return target
        deadline = time.monotonic() + timeout
        while True:
            in_file = tool_x_in_file(path, tool)
            if (in_file is not None and self._at_resolution(in_file) == target) or (
                    time.monotonic() > deadline):
                return in_file
            time.sleep(0.02)

    def _check_read_back(self, status: ControlStatus, tool: int, target: Decimal) -> None:
        read_back = self._table_x(status, tool)
        in_file = self._file_x(status.tool_table_file, tool, target)
        if read_back != target and in_file is not None and self._at_resolution(
                in_file) == target:
            # one stat read against the file: settle it before calling it a mismatch
            with contextlib.suppress(ToolOffsetError):
                read_back = self._settled_table_x(tool)
        if read_back != target or in_file is None or self._at_resolution(in_file) != target:
            raise ToolOffsetError(
                OffsetFault.MISMATCH,
                f"T{tool}: wrote X offset {target}, LinuxCNC reads back {read_back}, "
                f"its tool table file {status.tool_table_file} has {in_file}")

    def _commit(self, tools, tool, entry, offset, target, part, *, wrote) -> WriteResult:
        tools[tool] = ToolState(base=entry.base, offset=offset, written=target, part=part)
        save_state(self.state_path, tools)
        return WriteResult(tool=tool, base=entry.base, offset=offset, value=target, wrote=wrote)

    def adopt(self, tool: int) -> ToolState:
        """Accept the operator's table value: base becomes it minus the last offset."""
        tools = load_state(self.state_path)
        status = self._idle_status(time.monotonic() + self.idle_timeout)
        current = self._table_x(status, tool)
        last = tools[tool].offset if tool in tools else Decimal(0) * self.resolution
        part = tools[tool].part if tool in tools else None
        tools[tool] = ToolState(base=current - last, offset=last, written=current, part=part)
        save_state(self.state_path, tools)
        return tools[tool]

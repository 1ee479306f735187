"""The `linuxcnc` output: a feature's tool X offset in a running LinuxCNC's tool table, kept at
base + offset through `ToolOffsetWriter` (idle-wait, read-back, operator edits refused, state
committed around every write: docs/linuxcnc.md).

`apply` is all a sink calls: a fault is a `ToolOffsetError` whose `OffsetFault` says whether
it passes by itself (LinuxCNC down or busy: try again later) or needs the operator (an edited
tool table, a refused write, a missing tool: hold until resumed, then `adopt`).
"""

from __future__ import annotations

from collections.abc import Callable
from decimal import Decimal
from pathlib import Path

from ncpost.controls.linuxcnc.link import LinuxCNCLink
from ncpost.controls.linuxcnc.offsets import (
    OffsetFault,
    ToolOffsetWriter,
    ToolState,
    WriteResult,
    load_state,
)
from ncpost.outputs.kinds import LinuxCNCOutput

# Faults that only the operator can end: compensation holds until `ncpost resume`.
HOLDING_FAULTS = frozenset({OffsetFault.OPERATOR_EDIT, OffsetFault.MISMATCH,
                            OffsetFault.NO_TOOL})


def state_file(state_folder: Path, feature: str) -> Path:
    """Where the output of `feature` keeps base, offset and the value written."""
    return Path(state_folder) / f"linuxcnc-{feature}.json"


class ToolOffsetOutput:
    """One feature's `linuxcnc` output."""

    def __init__(self, config: LinuxCNCOutput, resolution: Decimal, state_path: Path, *,
                 profile_folder: Path | None = None, link: LinuxCNCLink | None = None,
                 after_control_write: Callable[[int, Decimal], None] | None = None) -> None:
        self.config = config
        ini = None
        if config.ini is not None:
            ini = Path(config.ini)
            if not ini.is_absolute() and profile_folder is not None:
                ini = Path(profile_folder) / ini
        self.link = link if link is not None else LinuxCNCLink(ini=ini)
        self.state_path = Path(state_path)
        self.writer = ToolOffsetWriter(self.link, self.state_path, Decimal(resolution),
                                       idle_timeout=config.idle_timeout,
                                       after_control_write=after_control_write)

    @property
    def tool(self) -> int:
        return self.config.tool

    def apply(self, part: int, offset: Decimal) -> WriteResult:
        """The tool's X offset = base + `offset` for `part` (the part it will grind), read back
        and committed; ToolOffsetError when it could not be done safely."""
        return self.writer.write(self.tool, offset, part=part)

    def adopt(self) -> ToolState:
        """The operator's tool-table value becomes base + the last offset (after a resume)."""
        return self.writer.adopt(self.tool)

    def state(self) -> ToolState | None:
        return load_state(self.state_path).get(self.tool)

    def close(self) -> None:
        self.link.close()

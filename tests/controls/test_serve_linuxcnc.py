"""`ncpost serve` with a linuxcnc output, against a real headless LinuxCNC and a real serve
subprocess: the tool table follows base + offset part by part, a SIGKILL between the control
write and the commit does not stack the correction, and LinuxCNC stopped is an alarm after
which the loop goes on by itself once LinuxCNC is back."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from decimal import Decimal
from pathlib import Path

import pytest
from support.outputs import output_profile
from support.service import (
    Serve,
    history,
    record_text,
    uncompensated,
    wait_until,
    write_record,
)

from ncpost.controls.linuxcnc.link import ControlUnavailable, LinuxCNCLink
from ncpost.controls.linuxcnc.offsets import load_state, tool_x_in_file
from ncpost.controls.linuxcnc.sim import HeadlessSim
from ncpost.outputs.sinks import CONTROL_ALARMS

pytestmark = pytest.mark.slow
RESOLUTION = Decimal("0.0001")
TOOL = 3
# A real serve process that SIGKILLs itself right after LinuxCNC took the write of the part
# named by NCPOST_TEST_KILL_PART, before the read-back, the state file and the store commit.
KILLER = """
import os, signal, sys
from ncpost.controls.linuxcnc import offsets
write, kill_part = offsets.ToolOffsetWriter.write, int(os.environ["NCPOST_TEST_KILL_PART"])
def write_then_die(self, tool, offset, part=None):
    if part == kill_part:
        self._after_control_write = lambda *_: os.kill(os.getpid(), signal.SIGKILL)
    return write(self, tool, offset, part)
offsets.ToolOffsetWriter.write = write_then_die
from ncpost.cli import main
sys.argv = ["ncpost", *sys.argv[1:]]
main()
"""


def linuxcnc_output(ini: Path, tool: int = TOOL) -> dict:
    return {"kind": "linuxcnc", "tool": tool, "ini": str(ini), "idle_timeout": 30}


def write_profile(folder: Path, ini: Path) -> Path:
    return output_profile(folder, {"flank": linuxcnc_output(ini)})


def file_x(sim: HeadlessSim, tool: int = TOOL) -> Decimal:
    """The tool's X offset in the .tbl file LinuxCNC rewrites after each G10 L1."""
    return tool_x_in_file(sim.tool_table, tool).quantize(RESOLUTION)


def stat_x(sim: HeadlessSim, value: Decimal) -> Decimal | None:
    """Tool TOOL's X offset through a new stat channel, once it shows `value` (within 10 s).

    Read once per test, not per part: a stat channel attached by another process right after
    a G10 L1 has seen an empty tool table, and LinuxCNC then took 10 s for the next MDI
    command (docs/linuxcnc.md). ncpost's own writer reads back through its bridge."""
    seen: list[Decimal | None] = []

    def shows() -> bool:
        try:
            with LinuxCNCLink(ini=sim.ini) as link:
                x = link.status().tool_x.get(TOOL)
        except ControlUnavailable:
            x = None
        seen.append(None if x is None else x.quantize(RESOLUTION))
        return seen[-1] == value

    with contextlib.suppress(AssertionError):
        wait_until(shows, timeout=10)
    return seen[-1]


def last_offset(root: Path, feature: str = "flank") -> Decimal:
    decided = [h for h in history(root / "state") if h["feature"] == feature]
    return Decimal(str(decided[-1]["offset_next"])).quantize(RESOLUTION)


def offsets_written(serve: Serve, feature: str = "flank") -> dict[int, dict]:
    return {e["part"]: e for e in serve.events("tool_offset", all_runs=True)
            if e["feature"] == feature}


def feed(serve: Serve, root: Path, part: int, dimension: Decimal,
         feature: str = "flank") -> dict:
    write_record(root / "inbox", f"{part:06d}-{feature}.json",
                 record_text(part, dimension, feature=feature))
    return wait_until(lambda: offsets_written(serve, feature).get(part), timeout=60,
                      what=f"{feature}'s tool offset for part {part}")


def test_the_tool_table_follows_base_plus_offset_part_by_part(sim, tmp_path) -> None:
    profile = write_profile(tmp_path, sim.ini)
    base = file_x(sim)
    # a wheel wearing 0.3 um per part and noise: the law has to move the tool again and again
    values = [v + Decimal("0.0003") * k - Decimal("0.0035")
              for k, v in enumerate(uncompensated(40, seed=15))]
    com = Decimal(0)  # what the part is ground with: the compensation in force
    with Serve(profile) as serve:
        for part, raw in enumerate(values, start=1):
            written = feed(serve, tmp_path, part, raw + com)
            decided = history(tmp_path / "state")[-1]
            offset = last_offset(tmp_path)
            assert Decimal(written["value"]) == base + offset
            assert file_x(sim) == base + offset  # the writer read it back before the event
            com = Decimal(str(decided["compensation_next"]))
    assert stat_x(sim, base + offset) == base + offset
    moved = {str(h["offset_next"]) for h in history(tmp_path / "state")}
    assert len(moved) > 3  # the law really moved the tool, not one value forty times
    assert load_state(tmp_path / "state" / "linuxcnc-flank.json")[TOOL].part == 41


def test_sigkill_between_the_write_and_the_commit_does_not_stack(sim, tmp_path) -> None:
    profile = write_profile(tmp_path, sim.ini)
    base = file_x(sim)
    values = uncompensated(3, seed=3)
    with Serve(profile) as serve:
        feed(serve, tmp_path, 1, values[0])
    killer = tmp_path / "kill_after_write.py"
    killer.write_text(KILLER)
    err = (tmp_path / "killed.stderr").open("wb")
    dying = subprocess.Popen([sys.executable, str(killer), "serve", "--profile", str(profile)],
                             cwd=Path.cwd(), stderr=err, env={**os.environ,
                                                              "NCPOST_TEST_KILL_PART": "3"})
    write_record(tmp_path / "inbox", "000002.json", record_text(2, values[1]))
    assert dying.wait(60) == -signal.SIGKILL
    err.close()
    state = load_state(tmp_path / "state" / "linuxcnc-flank.json")[TOOL]
    assert state.pending is not None and state.part == 2  # written, never committed
    assert file_x(sim) == state.pending
    with Serve(profile) as serve:  # the decision is still pending in the store: done again
        wait_until(lambda: offsets_written(serve).get(2), timeout=60, what="the redo")
        redo = offsets_written(serve)[2]
    offset = last_offset(tmp_path)
    assert redo["wrote"] is False  # found in the table: not written a second time
    assert file_x(sim) == base + offset  # once, not base + 2 x offset
    assert stat_x(sim, base + offset) == base + offset
    assert [h["part"] for h in history(tmp_path / "state")] == [1, 2]


def test_linuxcnc_stopped_is_an_alarm_and_the_loop_resumes_when_it_is_back(sim, tmp_path
                                                                           ) -> None:
    profile = write_profile(tmp_path, sim.ini)
    values = uncompensated(4, seed=8)
    with Serve(profile) as serve:
        feed(serve, tmp_path, 1, values[0])
        base = Decimal(offsets_written(serve)[1]["base"])
        sim.stop()
        try:
            write_record(tmp_path / "inbox", "000002.json", record_text(2, values[1]))
            alarm = wait_until(lambda: serve.events("alarm"), timeout=60,
                               what="an alarm")[0]
            assert alarm["kind"] == "control_unavailable"
            assert serve.proc.poll() is None  # serve goes on
            write_record(tmp_path / "inbox", "000003.json", record_text(3, values[2]))
            wait_until(lambda: len(history(tmp_path / "state")) == 3, what="part 3 decided")
            assert 2 not in offsets_written(serve) and 3 not in offsets_written(serve)
        finally:
            sim.start()
        wait_until(lambda: offsets_written(serve).get(3), timeout=60,
                   what="the newest offset once LinuxCNC is back")
        cleared = wait_until(lambda: serve.events("alarm_cleared"), what="the alarm cleared")
        assert cleared[0]["kind"] == "control_unavailable"
        offset = last_offset(tmp_path)
        assert file_x(sim) == base + offset
        feed(serve, tmp_path, 4, values[3])  # and the loop goes on


def test_two_features_keep_two_tools_each_at_its_own_base_plus_offset(sim, tmp_path) -> None:
    """od1 on tool 3, od2 on tool 4 of the same LinuxCNC: each tool follows its own feature."""
    tools = {"od1": 3, "od2": 4}
    profile = output_profile(tmp_path, {f: linuxcnc_output(sim.ini, t) for f, t in tools.items()})
    bases = {f: file_x(sim, t) for f, t in tools.items()}
    # od1 grinds big, od2 small: their offsets move in opposite directions
    drift = {"od1": Decimal("0.0060"), "od2": Decimal("-0.0060")}
    with Serve(profile) as serve:
        for part in (1, 2, 3):
            for feature, tool in tools.items():
                written = feed(serve, tmp_path, part, Decimal("9.435") + drift[feature], feature)
                offset = last_offset(tmp_path, feature)
                assert (written["tool"], Decimal(written["value"])) == (
                    tool, bases[feature] + offset)
                assert file_x(sim, tool) == bases[feature] + offset
        assert control_alarms(serve) == []
    offsets = {f: last_offset(tmp_path, f) for f in tools}
    assert offsets["od1"] < 0 < offsets["od2"]
    for feature, tool in tools.items():
        assert file_x(sim, tool) == bases[feature] + offsets[feature]
        state = load_state(tmp_path / "state" / f"linuxcnc-{feature}.json")
        assert list(state) == [tool] and state[tool].part == 4


def test_an_edit_resumed_while_serve_was_down_needs_one_resume(sim, tmp_path) -> None:
    profile = write_profile(tmp_path, sim.ini)
    values = uncompensated(3, seed=4)
    with Serve(profile) as serve:
        base = Decimal(feed(serve, tmp_path, 1, values[0])["base"])
        with LinuxCNCLink(ini=sim.ini) as operator:  # the operator's own G10, by MDI
            operator.wait_idle(60)
            operator.mdi(f"G10 L1 P{TOOL} X{base + Decimal('0.0500')}")
        write_record(tmp_path / "inbox", "000002.json", record_text(2, values[1]))
        held = wait_until(lambda: serve.events("alarm"), timeout=60, what="the hold")
        assert [a["kind"] for a in held] == ["tool_table_edited"]
    resumed = subprocess.run([sys.executable, "-m", "ncpost", "resume", "--state",
                              str(tmp_path / "state")], capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    with Serve(profile) as serve:  # one resume, given while serve was down, is enough
        wait_until(lambda: serve.events("tool_offset_adopted"), timeout=60, what="adoption")
        feed(serve, tmp_path, 3, values[2])
        assert control_alarms(serve) == []
    assert file_x(sim) == base + Decimal("0.0500") - offsets_before(tmp_path, 1) + last_offset(
        tmp_path)


def control_alarms(serve: Serve) -> list[dict]:
    return [a for a in serve.events("alarm") if a["kind"] in CONTROL_ALARMS]


def offsets_before(root: Path, part: int) -> Decimal:
    """The offset in force after `part` was decided."""
    row = next(h for h in history(root / "state") if h["part"] == part)
    return Decimal(str(row["offset_next"])).quantize(RESOLUTION)

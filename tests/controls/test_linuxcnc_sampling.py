"""Where LinuxCNC put X on the finishing pass, read while it dwells in the spark-out, stays
exact when the sim is starved of CPU.

The sim's servo thread and task are stopped and continued on a fixed schedule (SIGSTOP 40 ms,
SIGCONT 4 ms), as a loaded machine starves a non-realtime sim, but every run the same way.
Starved, the servo thread catches up in bursts and its status fields (`motion_line`,
`queue`, `current_vel`) lag or jump: the old sampling (the last status at the finishing
block with velocity 0 and an empty queue) then read nothing in most runs, and X after the
back-off (0.5 mm off) in one of fifteen."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from decimal import Decimal
from pathlib import Path

import pytest

from ncpost.controls.linuxcnc.grinding import finish_pass_line
from ncpost.controls.linuxcnc.link import LinuxCNCLink

pytestmark = pytest.mark.slow
# the shipped master's finishing pass end and spark-out, back-off and retract, shortened
PROGRAM = """%
G21 G90 G17 G40 G80 G94
G0 X20.0 C0
G1 X14.7779 F120
G1 X14.7631 C2.5
G1 X14.7579 C5.0
G4 P0.5 (spark out)
G91 G1 X0.5 F60 (back off, incremental)
G90 G0 X20
M2
%
"""
RUNS = 5


@contextmanager
def starved(stop_s: float = 0.040, run_s: float = 0.004) -> Iterator[None]:
    """LinuxCNC's servo process and task, stopped `stop_s` and run `run_s` in turn."""
    found = subprocess.run(["pidof", "rtapi_app", "milltask"], capture_output=True, text=True)
    pids = [int(p) for p in found.stdout.split()]
    assert len(pids) == 2, found.stdout
    done = threading.Event()

    def cycle() -> None:
        while not done.is_set():
            for pid in pids:
                os.kill(pid, signal.SIGSTOP)
            time.sleep(stop_s)
            for pid in pids:
                os.kill(pid, signal.SIGCONT)
            time.sleep(run_s)

    thread = threading.Thread(target=cycle, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        for pid in pids:
            os.kill(pid, signal.SIGCONT)


def test_x_in_the_spark_out_is_exact_when_the_sim_is_starved(sim, tmp_path: Path) -> None:
    program = tmp_path / "finish.ngc"
    program.write_text(PROGRAM)
    line = finish_pass_line(PROGRAM)
    with LinuxCNCLink(ini=sim.ini) as link:
        link.wait_idle(60)
        link.feed_override(100.0)
        link.mdi("G49")  # no tool offset (another test may have mounted a tool with G43)
        reference, _ = link.run_and_sample(program, line)  # fed: the servo thread keeps time
        assert reference is not None
        assert reference.quantize(Decimal("0.0001")) == Decimal("14.7579")
        with starved():
            xs = [link.run_and_sample(program, line)[0] for _ in range(RUNS)]
    assert xs == [reference] * RUNS


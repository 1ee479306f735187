"""ncpost's side of the LinuxCNC bridge: a /usr/bin/python3 child speaking JSON lines.

Every call answers within a bounded time or raises: `ControlUnavailable` when LinuxCNC (or the
bridge) is not there, `ControlRefused` when it is up but will not do it now. A dead or hung
bridge is restarted on the next call, so the link recovers by itself when LinuxCNC is back.
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import time
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

SYSTEM_PYTHON = "/usr/bin/python3"  # the only Python that has LinuxCNC's `linuxcnc` module
BRIDGE = Path(__file__).with_name("bridge.py")
REPLY_TIMEOUT = 30.0  # s for the bridge to answer, beyond a request's own bounded waits


class ControlUnavailable(RuntimeError):
    """LinuxCNC is not running or not reachable: the caller alarms and retries later."""


class ControlRefused(RuntimeError):
    """LinuxCNC is up but refused or did not finish the request (busy, not homed, timeout)."""


@dataclass(frozen=True)
class ControlStatus:
    """One snapshot of LinuxCNC's stat channel; numbers exactly as the control's doubles."""

    interp: str  # idle | reading | paused | waiting
    mode: str  # manual | auto | mdi
    on: bool
    homed: bool
    tool_x: dict[int, Decimal]
    x: Decimal
    line: int
    file: str
    tool_table_file: Path | None

    @property
    def idle(self) -> bool:
        return self.interp == "idle"

    @classmethod
    def from_answer(cls, answer: dict) -> ControlStatus:
        table = answer.get("tool_table_file")
        return cls(
            interp=answer["interp"], mode=answer["mode"], on=answer["on"],
            homed=answer["homed"],
            tool_x={int(tool): Decimal(x) for tool, x in answer["tools"].items()},
            x=Decimal(answer["x"]), line=answer["line"], file=answer["file"],
            tool_table_file=Path(table) if table else None,
        )


def running_linuxcnc_home(proc: Path = Path("/proc")) -> str | None:
    """HOME of the running LinuxCNC's task (`milltask`), None when none runs or it cannot be
    read.

    LinuxCNC 2.9 keeps the tool table the stat channel shows in `$HOME/.tool.mmap`, a file
    every process of that HOME maps; the bridge must map the running LinuxCNC's. (Another
    program linked with LinuxCNC's tool data, `rs274` say, run with the same HOME, writes its
    own table into that file: the headless sim has a HOME of its own.)"""
    for entry in proc.glob("[0-9]*"):
        try:
            if (entry / "comm").read_text().strip() != "milltask":
                continue
            environ = (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        for item in environ:
            if item.startswith(b"HOME="):
                return item[5:].decode(errors="surrogateescape")
    return None


class LinuxCNCLink:
    """Talks to the LinuxCNC whose INI is `ini` (for its NML file), or to the default one."""

    def __init__(self, ini: Path | None = None, *, reply_timeout: float = REPLY_TIMEOUT):
        self.ini = Path(ini) if ini else None
        self.reply_timeout = reply_timeout
        self._bridge: subprocess.Popen | None = None

    def _start_bridge(self) -> subprocess.Popen:
        if not os.access(SYSTEM_PYTHON, os.X_OK):
            raise ControlUnavailable(f"{SYSTEM_PYTHON} not found (LinuxCNC's Python)")
        env = dict(os.environ)
        env.pop("PYTHONPATH", None)  # the venv's paths must not shadow Debian's modules
        home = running_linuxcnc_home()
        if home is not None:  # where the running LinuxCNC keeps its tool data (.tool.mmap)
            env["HOME"] = home
        if self.ini:
            env["NCPOST_LINUXCNC_INI"] = str(self.ini.resolve())
        return subprocess.Popen(
            [SYSTEM_PYTHON, str(BRIDGE)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True, bufsize=1, env=env,
        )

    def request(self, op: str, timeout: float | None = None, **fields) -> dict:
        """One request; the bridge's answer as a dict (ok) or an exception (not ok).

        The wait for it is the request's own bounded waits (`timeout`, `stall`) plus the
        bridge's reply time, counted again from each progress line of a long request."""
        if self._bridge is None or self._bridge.poll() is not None:
            self._bridge = self._start_bridge()
        message = {"op": op, **fields}
        if timeout is not None:
            message["timeout"] = timeout
        wait = self.reply_timeout + (timeout or 0) + fields.get("stall", 0)
        try:
            self._bridge.stdin.write(json.dumps(message) + "\n")
            self._bridge.stdin.flush()
            line = self._read_line(wait)
            while line.startswith('{"progress"'):
                line = self._read_line(wait)
        except (OSError, TimeoutError) as error:
            self.close()
            raise ControlUnavailable(f"LinuxCNC bridge failed: {error}") from error
        try:
            answer = json.loads(line)
        except json.JSONDecodeError:
            self.close()  # not an answer: the bridge's channel is not to be trusted
            raise ControlUnavailable(f"LinuxCNC bridge sent {line.strip()!r}") from None
        if answer["ok"]:
            return answer
        if answer["kind"] == "unavailable":
            self.close()  # the bridge exits after this answer; the next call starts a new one
            raise ControlUnavailable(answer["error"])
        raise ControlRefused(answer["error"])

    def _read_line(self, timeout: float) -> str:
        with selectors.DefaultSelector() as selector:
            selector.register(self._bridge.stdout, selectors.EVENT_READ)
            if not selector.select(timeout):
                raise TimeoutError(f"no answer within {timeout} s")
        line = self._bridge.stdout.readline()
        if not line:
            raise OSError("the bridge exited")
        return line

    def status(self) -> ControlStatus:
        return ControlStatus.from_answer(self.request("status"))

    def set_tool_x(self, tool: int, x: Decimal, timeout: float = 10.0) -> ControlStatus:
        """G10 L1 P<tool> X<x> by MDI, only if the interpreter is idle; the status after it."""
        return ControlStatus.from_answer(
            self.request("set_tool_x", tool=tool, x=str(x), timeout=timeout))

    def mdi(self, line: str, timeout: float = 10.0) -> ControlStatus:
        return ControlStatus.from_answer(self.request("mdi", line=line, timeout=timeout))

    def run_program(self, path: Path, timeout: float = 10.0) -> ControlStatus:
        """Open and start a program in AUTO mode; returns once it started."""
        return ControlStatus.from_answer(
            self.request("run", path=str(Path(path).resolve()), timeout=timeout))

    def run_and_sample(self, path: Path, line: int, stall: float = 60.0,
                       timeout: float = 10.0) -> tuple[Decimal | None, ControlStatus]:
        """Run a program to its end; the X position while LinuxCNC dwelt after the move of
        `line` (the 1-based line of a block followed by a dwell: at rest there, by LinuxCNC's
        own sequencing), and the status at the end. As long as the program makes progress,
        however slowly; ControlRefused after `stall` s without any."""
        answer = self.request("run_and_sample", path=str(Path(path).resolve()), line=line,
                              stall=stall, timeout=timeout)
        sampled = answer["sampled_x"]
        return (None if sampled is None else Decimal(sampled)), ControlStatus.from_answer(answer)

    def feed_override(self, scale: float) -> ControlStatus:
        return ControlStatus.from_answer(self.request("feed_override", scale=scale))

    def wait_idle(self, timeout: float, poll: float = 0.02) -> ControlStatus:
        """The first status with an idle interpreter; ControlRefused after `timeout` s."""
        deadline = time.monotonic() + timeout
        while True:
            state = self.status()
            if state.idle:
                return state
            if time.monotonic() > deadline:
                raise ControlRefused(f"busy: the interpreter is still {state.interp} "
                                     f"after {timeout} s")
            time.sleep(poll)

    def close(self) -> None:
        if self._bridge is not None:
            bridge, self._bridge = self._bridge, None
            bridge.kill()
            bridge.wait()
            for stream in (bridge.stdin, bridge.stdout):
                stream.close()

    def __enter__(self) -> LinuxCNCLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

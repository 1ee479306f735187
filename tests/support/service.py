"""Helpers for the service tests: `ncpost serve` as a real subprocess, record files, a profile."""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any, Literal

from ncpost.loop.archive import QUARANTINE
from ncpost.loop.config import resolve_config
from ncpost.loop.log import EventLog
from ncpost.loop.service import Service
from ncpost.loop.store import Store
from ncpost.profile import load_profile

# A small periphery pass in FANUC syntax: X words with decimal points, under G90.
MASTER = """%
O1234 (INSERT 35DEG PERIPHERY)
G90 G21 G40
G0 X20.0 Z2.0
G1 X9.4175 F0.05
G1 Z-5.0
G1 X9.41 Z-6.0
G0 X20.0
M30
%
"""

X_WORD = re.compile(r"X(-?\d+\.\d*)")
HEADER = re.compile(r"NCPOST PART=(\d+) COM=(\S+) OFFSET=(\S+) LAW=(\w+)")


def write_profile(folder: Path, *, service: dict[str, Any] | None = None,
                  process: dict[str, Any] | None = None, law: str = "smtilc",
                  law_params: dict[str, Any] | None = None,
                  gauge: dict[str, Any] | None = None) -> Path:
    """A profile beside its master program; paths in it are relative to it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "master.nc").write_text(MASTER)
    sections = {
        "process": {"desired": 9.435, "tolerance": 0.005, "queue": 0, **(process or {})},
        "law": {"name": law, **(law_params or {})},
        "nc": {"dialect": "fanuc", "master": "master.nc", "program_name": "O1234",
               "extension": ".nc"},
        "service": {"inbox": "inbox", "jobs": "jobs", "state": "state", "settle": 0.3,
                    "master_settle": 0.0,  # tests of the settling set their own
                    "drop_retry_min": 0.1, "drop_retry_max": 0.4, **(service or {})},
        **({"gauge": gauge} if gauge else {}),
    }
    lines = []
    for name, values in sections.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    path = folder / "profile.toml"
    path.write_text("\n".join(lines) + "\n")
    for sub in ("inbox", "jobs", "state"):
        (folder / sub).mkdir(exist_ok=True)
    return path


def record_text(part: int, dimension: Decimal | str, *, measured_at: str | None = None,
                feature: str | None = None) -> str:
    dim = Decimal(dimension)
    stamp = measured_at or f"2026-12-14T10:{part // 60 % 60:02d}:{part % 60:02d}.000Z"
    return json.dumps({"part": part, "dimension": float(dim), "unit": "mm", "gauge": "MT60K-1",
                       "measured_at": stamp, "raw": f"+{str(dim):>10}  =A",
                       **({"feature": feature} if feature else {})})


def rejected_text(part: int, *, measured_at: str, raw: str = "+      9.4362 ? A",
                  why: str = "fault: the counter sent a '?' fault record") -> str:
    """What the listener writes into inbox/rejected/ for a line it refused (a fault record)."""
    return json.dumps({"part": part, "dimension": None, "unit": "mm", "gauge": "MT60K-1",
                       "measured_at": measured_at, "raw": raw, "rejected": why})


def write_record(folder: Path, name: str, text: str) -> Path:
    """Atomically, as the listener does: temp file in the folder, then rename."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{name}.tmp"
    tmp.write_text(text)
    os.replace(tmp, folder / name)
    return folder / name


def wait_until(condition: Callable[[], Any], timeout: float = 10.0, what: str = "") -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what or condition}")
        time.sleep(0.005)


def uncompensated(n: int, seed: int) -> list[Decimal]:
    """A drifting, noisy process off target, at the gauge's 0.1 um resolution."""
    rng = random.Random(seed)
    return [Decimal(f"{9.4385 + 0.00004 * k + rng.gauss(0, 0.0007):.4f}") for k in range(n)]


def write_series(path: Path, values: Sequence[Decimal | str]) -> Path:
    """A replay series (and the emulator's source): `part,dimension`, parts from 1."""
    path.write_text("part,dimension\n" + "".join(f"{k},{v}\n" for k, v in
                                                 enumerate(values, start=1)))
    return path


@contextlib.contextmanager
def emulated_gauge(series: Path, *args: str) -> Iterator[str]:
    """`ncpost gauge emulate --series SERIES ARGS` in a subprocess, on its own pseudo-terminal;
    yields the device to give `ncpost serve --port`."""
    emulate = subprocess.Popen(
        [sys.executable, "-m", "ncpost", "gauge", "emulate", "--series", str(series), *args],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert emulate.stdout is not None
        port = emulate.stdout.readline().strip()
        assert port.startswith("/dev/"), port
        yield port
    finally:
        emulate.kill()
        emulate.wait(10)


# How a part's reading can go missing: the listener rejected its line (a record of its own in
# inbox/rejected/), the service finds it implausible, or no record came at all.
Missing = Literal["rejected", "implausible", "lost"]


@dataclass
class Ground:
    programs: dict[int, str] = field(default_factory=dict)  # by the part each was dropped for
    com: dict[int, Decimal] = field(default_factory=dict)  # what each part was ground with


def grind(root: Path, values: list[Decimal], queue: int, *,
          missing: Mapping[int, Missing] | None = None,
          after: Callable[[int], None] | None = None) -> Ground:
    """Play the grinder: `queue` parts wait between grinder and gauge; each part is ground with
    the program in the job folder at that time (the COM of its header), and that program is
    labelled with its part. A part in `missing` gives no usable reading, so no program follows
    it; `after(k)` runs once part k's reading was taken."""
    done = Ground()
    job = root / "jobs" / "O1234.nc"
    ground = {k: values[k - 1] for k in range(1, min(queue + 1, len(values)) + 1)}
    done.com = dict.fromkeys(ground, Decimal(0))
    for k in range(1, len(values) + 1):
        nxt = k + 1 + queue
        dimension = ground.pop(k)
        how = (missing or {}).get(k)
        if how is None:
            write_record(root / "inbox", f"{k:06d}.json", record_text(k, dimension))
            header = wait_until(lambda n=nxt: (h := program_header(job)) and h[0] >= n and h,
                                what=f"program for part {nxt}")
            assert header[0] == nxt  # one program per decision, none skipped
            done.programs[nxt] = job.read_text()
        else:
            if how != "lost":
                folder = root / "inbox" / ("rejected" if how == "rejected" else "")
                stamp = f"2026-12-14T10:{k // 60 % 60:02d}:{k % 60:02d}.000Z"
                text = (rejected_text(k, measured_at=stamp) if how == "rejected"
                        else record_text(k, "9.9990", measured_at=stamp))
                path = write_record(folder, f"{k:06d}.json", text)
                wait_until(lambda p=path: not p.exists(), what=f"part {k}'s record stored")
            header = program_header(job)  # no new program: the machine keeps the last one
            assert header is None or header[0] == nxt - 1, header
        if nxt <= len(values):
            com = Decimal(0) if header is None else header[1]
            ground[nxt] = values[nxt - 1] + com
            done.com[nxt] = com
        if after is not None:
            after(k)
    return done


class Serve:
    """`python -m ncpost serve` in a subprocess, its stderr (JSON lines) in a file."""

    def __init__(self, profile: Path, *args: str, wrapper: tuple[str, ...] = ()) -> None:
        self.profile = profile
        self.args = args
        self.wrapper = wrapper
        self.proc: subprocess.Popen[bytes] | None = None
        self.log_path = profile.parent / "serve.stderr"
        self.runs = 0

    def start(self, *, wait: bool = True) -> Serve:
        self.runs += 1
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        err = open(self.log_path, "ab")  # noqa: SIM115
        self._offset = self.log_path.stat().st_size
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [*self.wrapper, sys.executable, "-m", "ncpost", "serve", "--profile",
             str(self.profile), *self.args], stdout=subprocess.DEVNULL, stderr=err,
            stdin=subprocess.DEVNULL, env=env, cwd=self.profile.parent)
        err.close()
        if wait:
            wait_until(lambda: self.events("start") or self.proc.poll() is not None,
                       what="serve to start")
            assert self.proc.poll() is None, self.log_path.read_text()
        return self

    def events(self, kind: str | None = None, *, all_runs: bool = False) -> list[dict]:
        text = self.log_path.read_text() if self.log_path.exists() else ""
        if not all_runs:
            text = text.encode()[self._offset:].decode(errors="replace")
        found = []
        # only whole lines: the service may be writing the last one as we read (a read of a
        # regular file can see half of a write in progress: the crash test's one failure)
        for line in text.split("\n")[:-1]:
            if line.startswith("{"):
                event = json.loads(line)
                if kind is None or event["event"] == kind:
                    found.append(event)
        return found

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        assert self.proc is not None
        self.proc.send_signal(sig)
        return self.proc.wait(timeout)

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(10)

    def __enter__(self) -> Serve:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.kill()


def feed_killing(serve: Serve, pending: list[Any], put: Callable[[Any], None],
                 rng: random.Random, min_kills: int) -> int:
    """Start `serve`, `put` a few items, SIGKILL it at a random moment, again and again until
    every item is in and it was killed at least `min_kills` times (sometimes while starting
    up; items arrive while it is down too); then start it once more. Returns the kills."""
    kills = 0
    while pending or kills < min_kills:
        serve.start(wait=rng.random() < 0.8)  # sometimes killed while starting up
        for _ in range(rng.randint(1, 12)):
            if pending:
                put(pending.pop(0))
                time.sleep(rng.random() * 0.004)
        time.sleep(rng.random() * 0.05)
        serve.kill()
        kills += 1
        if pending and rng.random() < 0.4:  # records arriving while the service is down
            for _ in range(rng.randint(1, 6)):
                if pending:
                    put(pending.pop(0))
    serve.start()
    return kills


def ncpost(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ncpost", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=60)


def history(state: Path) -> list[dict]:
    """What `ncpost history --state STATE --json` prints, read in this process (a Python
    start-up per call was most of a LinuxCNC serve test's time)."""
    with Store(state, create=False, check=True) as store:
        return json.loads(json.dumps(store.history()))


def alarm_list(state: Path, *, show_all: bool = False) -> list[dict]:
    """What `ncpost alarm list --state STATE --json [--all]` prints, read in this process."""
    with Store(state, create=False, check=True) as store:
        return json.loads(json.dumps([a.to_dict() for a in store.alarms(open_only=not show_all)]))


def program_header(path: Path) -> tuple[int, Decimal, Decimal, str] | None:
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    found = HEADER.search(text)
    if not found:
        return None
    part, com, offset, law = found.groups()
    return int(part), Decimal(com), Decimal(offset), law


def x_values(text: str) -> list[Decimal]:
    return [Decimal(v) for v in X_WORD.findall(text)]


class InProcessService:
    """A Service on a thread in this process (real store, real watcher, real files), stopped
    like SIGTERM stops it; its JSON log lines are kept for the test to read."""

    def __init__(self, root: Path, *, law: str = "smtilc", remeasure: Any = None,
                 service: dict[str, Any] | None = None) -> None:
        profile = load_profile(write_profile(root, law=law, service=service))
        self.config = resolve_config(profile)
        self.out = io.StringIO()
        self.service = Service(self.config, EventLog(stream=self.out), remeasure)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.service.run, args=(self.stop,))

    def events(self, kind: str) -> list[dict]:
        lines = [json.loads(line) for line in self.out.getvalue().splitlines()]
        return [e for e in lines if e["event"] == kind]

    def __enter__(self) -> InProcessService:
        self.thread.start()
        wait_until(lambda: self.events("start"), what="start")
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        # the loop waits on its watcher for up to half a second between turns: wake it now
        # (a signal handler cannot; this test thread holds no lock the loop's thread needs)
        self.service.watcher.wake.set()
        self.thread.join(10)
        assert not self.thread.is_alive()


# --- the service in-process, driven by hand ----------------------------------------------------
@dataclass
class Intake:
    """A Service on a temp shop folder, driven by hand: `run()` is one turn of its loop."""

    root: Path
    service: Service
    out: io.StringIO

    @property
    def inbox(self) -> Path:
        return self.root / "inbox"

    @property
    def state(self) -> Path:
        return self.root / "state"

    def run(self, timeout: float = 10.0) -> None:
        """Rescan the inbox and take everything, in a thread: a hang fails, never blocks."""
        self.service.watcher.request_rescan()
        failed: list[BaseException] = []

        def turn() -> None:
            try:
                self.service.process_ready()
            except BaseException as exc:  # noqa: BLE001  (handed to the test)
                failed.append(exc)

        thread = threading.Thread(target=turn, daemon=True)
        thread.start()
        thread.join(timeout)
        assert not thread.is_alive(), f"the intake hung for {timeout} s"
        if failed:
            raise failed[0]

    def events(self, kind: str) -> list[dict]:
        lines = [json.loads(line) for line in self.out.getvalue().splitlines()]
        return [e for e in lines if e["event"] == kind]

    def restart(self) -> Intake:
        self.close()
        return start_intake(self.root)

    def close(self) -> None:
        self.service.watcher.stop()
        self.service.close()

    def decisions(self) -> list[tuple[int, float, str, float]]:
        with Store(self.state, create=False) as store:
            return [(d.part, d.measured, d.action, d.compensation_next)
                    for d in store.final_decisions()]

    def alarms(self, kind: str) -> list[str]:
        with Store(self.state, create=False) as store:
            return [a.message for a in store.alarms() if a.kind == kind]

    def left_in_inbox(self) -> list[str]:
        return sorted(p.name for p in [*self.inbox.iterdir(), *(self.inbox / "rejected")
                                       .iterdir()] if p.name.endswith(".json"))

    def moved_aside(self) -> list[str]:
        """The names of the entries in the archive and the quarantine (never descended into)."""
        archive = self.state / "archive"
        names = []
        for top in (archive, archive / "bad", archive / "rejected", self.inbox / QUARANTINE):
            if top.is_dir():
                names += [p.name for p in top.iterdir()
                          if not (top == archive and p.name in ("bad", "rejected"))]
        return names


def start_intake(root: Path, clock: Callable[[], float] = time.monotonic,
                 outputs: Sequence[Any] = ()) -> Intake:
    """A Service on `root`'s profile (written with `settle = 0` if there is none), with
    `outputs` as more sinks."""
    profile = root / "profile.toml"
    if not profile.exists():
        write_profile(root, service={"settle": 0, "hold_on": []})
    out = io.StringIO()
    config = resolve_config(load_profile(profile))
    service = Service(config, EventLog(stream=out), clock=clock, outputs=outputs)
    service.watcher.start()  # the real observer; `run()` rescans as well, to be deterministic
    return Intake(root, service, out)



__all__ = ["HEADER", "MASTER", "X_WORD", "Ground", "InProcessService", "Intake", "Missing",
           "alarm_list",
           "Serve", "emulated_gauge", "feed_killing", "grind", "history", "ncpost",
           "program_header",
           "record_text", "rejected_text", "start_intake", "uncompensated", "wait_until",
           "write_profile", "write_record", "write_series", "x_values"]

"""`ncpost demo`: the whole loop on a simulated grinder, no hardware, nothing to prepare.

The simulated grinder grinds part k with the program that is in the job folder at that moment
and hands the part to the gauge emulator, which sends it over a pseudo-terminal like the real
counter: its size plus the scenario's gauge error (a chip on the part) first, its true size when
the service asks for a re-measure. `ncpost serve` (a real subprocess, the shop-floor code) reads
the gauge, decides, and drops the next program. The grinder and the service share nothing but
the files.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path
from typing import Any

from ncpost.errors import BadInput
from ncpost.laws.base import dec
from ncpost.process_events import EventKind, ProcessEvent, write_event
from ncpost.profile import (
    DEFAULT_PROFILE_NAME,
    PROFILE_DIR,
    Profile,
    load_profile,
    profile_from_dict,
    profile_relative,
)
from ncpost.sim.capability import Capability, capability
from ncpost.sim.grinder import SimulatedGrinder, program_part
from ncpost.sim.report import write_report
from ncpost.sim.series import (
    load_feature_series,
    load_series,
    series_features,
    write_feature_series,
    write_series,
)

DATA = Path(__file__).resolve().parent.parent / "data"
CYCLE_SECONDS = 0.15  # one simulated grinding cycle at --speed 1
UNCOMPENSATED_FILE = "uncompensated.csv"  # sidecar in the state folder that `report` draws
# the profile each control's demo runs: the same process, the program in the control's dialect
CONTROL_PROFILES = {"simulated": DEFAULT_PROFILE_NAME, "linuxcnc": "insert_grinder_linuxcnc"}
FEATURES_PROFILE = "stepped_shaft_fanuc"  # a scenario of several features: its machine
# Where the service puts each correction (--output): a rewritten program in the job folder, or
# the wheel's X offset in LinuxCNC's tool table while LinuxCNC runs the released master as is.
DEMO_OUTPUTS = ("program", "tool-offset")
TOOL_OFFSET_MASTER = "insert_35deg_linuxcnc_tool.ngc"  # the released master: T1 M6 G43
DEMO_TOOL = 1
DEMO_FEATURE = "main"
MASTER_READY = b'"event": "master_ready"'  # the service's log line: programs can be made
# One turn of the service's loop on a loaded machine: the reading taken, decided, the program
# rewritten and written (CPU and local files only). The demo's waits for the service add it
# to the service's own bounded waits, read from the profile (DemoWaits).
SERVICE_TURN = 30.0
# drop failures that hold until an operator acts: the demo stops at once with the reason
HOLDING_DROP_FAILURES = frozenset({"tool_table_edited", "control_refused", "master_refused"})


def scenario_path(name: str) -> Path:
    """A scenario by file path, or by name among the shipped series."""
    path = Path(name)
    if path.suffix == ".csv" and path.exists():
        return path
    for folder in (DATA / "scenarios", DATA / "feature_scenarios", DATA):
        candidate = folder / f"{name}.csv"
        if candidate.exists():
            return candidate
    if name == "table2":
        return DATA / "table2_baseline.csv"
    known = sorted({p.stem for p in (DATA / "scenarios").glob("*.csv")} | {"table2"}
                   | {p.stem for p in (DATA / "feature_scenarios").glob("*.csv")})
    raise BadInput(f"unknown scenario '{name}' (known: {', '.join(known)})", key="--scenario")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table ([[feature]] as `feature = [{...}]`)
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()
                               if v is not None) + "}"
    return json.dumps(str(value))


def dump_toml(data: dict[str, Any]) -> str:
    """Enough TOML for a profile: tables of scalars and arrays (of scalars or inline tables),
    nested."""
    lines: list[str] = []

    def tables(value: Any) -> bool:  # an array of tables ([[feature]])
        return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)

    def table(prefix: str, body: dict[str, Any], array: bool = False) -> None:
        scalars = {k: v for k, v in body.items() if not isinstance(v, dict) and not tables(v)}
        if prefix:
            lines.append(f"[[{prefix}]]" if array else f"[{prefix}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items() if v is not None)
        for key, sub in body.items():
            name = f"{prefix}.{key}" if prefix else key
            if isinstance(sub, dict):
                table(name, sub)
            elif tables(sub):
                for item in sub:
                    table(name, item, array=True)

    table("", data)
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class DemoResult:
    without: Capability
    with_compensation: Capability
    chart: Path
    folder: Path
    law: str
    scenario: str
    gain: float = 1.0
    queue: int = 0
    # the paper's "maximum error" leaves the first part out (it is ground before any reading)
    max_error_after_first: tuple[float, float] | None = None
    remeasured: tuple[int, ...] = ()  # parts the law had the gauge read again
    control: str = "simulated"  # or "linuxcnc": each part ground by a headless LinuxCNC
    seconds_per_part: float | None = None  # LinuxCNC: mean wall time of one program run
    # a scenario of several features: each feature's own result (this one is the first's)
    features: dict[str, DemoResult] = field(default_factory=dict)
    output: str = "program"  # or "tool-offset" (DEMO_OUTPUTS)

    def to_dict(self) -> dict[str, Any]:
        return {
            "law": self.law, "scenario": self.scenario, "gain": self.gain, "queue": self.queue,
            "chart": str(self.chart),
            "folder": str(self.folder), "without": self.without.to_dict(),
            "with": self.with_compensation.to_dict(),
            "max_abs_error_after_first": self.max_error_after_first,
            "remeasured": list(self.remeasured),
            "control": self.control, "seconds_per_part": self.seconds_per_part,
            **({"features": {name: r.to_dict() for name, r in self.features.items()}}
               if self.features else {}),
            "output": self.output,
        }


def check_chart_path(chart: Path) -> None:
    """Refuse a chart the report could not write, before the demo runs (not after it)."""
    if chart.suffix.lower() not in (".png", ".html", ".htm"):
        raise BadInput("the chart must end in .png or .html", source=chart, key="--chart")
    folder = chart.parent if str(chart.parent) else Path(".")
    if not folder.is_dir():
        raise BadInput(f"no such folder {folder}", source=chart, key="--chart")
    if chart.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise BadInput("cannot be written", source=chart, key="--chart")


class Demo:
    """Folders, emulator, service and grinder for one demo run. Every input is checked before
    a folder is made or a process started; the folders go on any failure unless kept."""

    def __init__(self, *, scenario: str, law: str, parts: int | None, speed: float,
                 noise: float, seed: int, keep: bool, chart: Path,
                 http: str | None = None, control: str = "simulated",
                 output: str = "program") -> None:
        if not speed > 0 or speed == float("inf"):
            raise BadInput("--speed must be a number > 0", key="--speed")
        if not noise >= 0 or noise == float("inf"):
            raise BadInput("--noise must be a number >= 0", key="--noise")
        check_chart_path(chart)
        if control not in CONTROL_PROFILES:
            raise BadInput(f"--control must be one of {', '.join(CONTROL_PROFILES)} "
                           f"(got {control!r})", key="--control")
        if output not in DEMO_OUTPUTS:
            raise BadInput(f"--output must be one of {', '.join(DEMO_OUTPUTS)} "
                           f"(got {output!r})", key="--output")
        if output == "tool-offset" and control != "linuxcnc":
            raise BadInput("--output tool-offset needs --control linuxcnc (the tool table is "
                           "LinuxCNC's)", key="--output")
        self.control, self.output = control, output
        self._log_read = 0  # how far the service's log has been read for drop failures
        self._drop_failures: list[str] = []
        from ncpost.laws import make_law
        from ncpost.sim.bench import plant_of

        self.series_path = scenario_path(scenario)
        names = series_features(self.series_path.read_text(encoding="utf-8"),
                                str(self.series_path))
        # a scenario of several features: the stepped shaft, each feature its own law
        self.features = load_feature_series(self.series_path) if names else {}
        if self.features and control != "simulated":
            raise BadInput("a scenario of several features runs on the simulated grinder",
                           key="--control")
        series = next(iter(self.features.values())) if self.features \
            else load_series(self.series_path)
        # a scenario's plant (gain, parts in the queue) comes from its file name, as in the bench
        plant = plant_of(self.series_path)
        self.gain, self.queue = float(plant["gain"]), int(plant["queue"])
        if parts is not None:
            if parts < 1:
                raise BadInput("--parts must be >= 1", key="--parts")
            series = series.head(parts)
            self.features = {name: s.head(parts) for name, s in self.features.items()}
        self.series = series
        self.scenario = scenario
        self.law = law
        self.cycle = CYCLE_SECONDS / speed
        self.noise, self.seed, self.keep, self.chart = noise, seed, keep, chart
        self.http = http  # the operator page of the demo's service, HOST:PORT
        shipped = PROFILE_DIR / f"{FEATURES_PROFILE if self.features else CONTROL_PROFILES[self.control]}.toml"  # noqa: E501
        data, shipped_master = self._profile_data(shipped)
        try:
            make_law(profile_from_dict(data, source=shipped))  # an unknown law stops here
        except BadInput as exc:
            raise BadInput(exc.problem, key="--law") from None
        self.folder = Path(tempfile.mkdtemp(prefix="ncpost-demo-"))
        try:
            for sub in ("inbox", "jobs", "state"):
                (self.folder / sub).mkdir()
            shutil.copy(shipped_master, self.folder / shipped_master.name)
            self.profile_path = self.folder / "profile.toml"
            self.profile_path.write_text(dump_toml(data), encoding="utf-8")
            self.profile: Profile = load_profile(self.profile_path)
            self.master = profile_relative(self.profile, self.profile.nc.master)
        except BaseException:
            self.cleanup()
            raise

    def _profile_data(self, shipped: Path) -> tuple[dict[str, Any], Path]:
        """The shipped profile changed for the demo, and the master it names."""
        data = tomllib.loads(shipped.read_text(encoding="utf-8"))
        if self.features:  # each feature's own law; the counter sends one line per trigger,
            # a feature whose gauge misreads last: the one the counter still shows when the
            # service asks to measure it again
            order = sorted(self.features, key=lambda f: any(self.features[f].gauge_error))
            data["gauge"].update(per_trigger="one-feature", feature_order=order)
        else:
            data["law"]["name"] = self.law
            if self.law != "smtilc":
                data["law"].pop("params", None)
        master = (shipped.parent / data["nc"]["master"]).resolve()
        data["nc"]["master"] = master.name
        data["gauge"]["mode"] = "free"  # the grinder triggers each reading, as the machine does
        data["gauge"].pop("trigger", None)  # request mode's trigger (the LinuxCNC profile's)
        # master_settle 0: the master is the demo's own copy, whole before the service starts;
        # with the shipped 2 s the demo waited that long for master_ready before part 1
        data["service"].update(inbox="inbox", jobs="jobs", state="state", master_settle=0.0)
        data["process"]["queue"] = self.queue
        if self.output == "tool-offset":
            master = master.with_name(TOOL_OFFSET_MASTER)
            data["nc"]["master"] = master.name
            data["feature"] = [{
                "name": DEMO_FEATURE, "desired": data["process"]["desired"],
                # the demo's sim, beside the profile (HeadlessSim(folder / "linuxcnc"))
                "output": {"kind": "linuxcnc", "tool": DEMO_TOOL, "ini": "linuxcnc/sim.ini"}}]
        return data, master

    def run(self, progress: Any = None) -> DemoResult:
        from ncpost.gcode import program_filename

        program = self.folder / "jobs" / program_filename(self.profile)
        if self.features:
            return self._run_features(program, progress)
        grinder = SimulatedGrinder(self.profile, self.master, program, self.series,
                                   self.noise, self.seed, self.gain)
        with self._control(grinder, program) as machine:
            return self._run(grinder, program, machine, progress)

    @contextlib.contextmanager
    def _control(self, grinder: SimulatedGrinder, program: Path) -> Iterator[Any]:
        """The simulated grinder alone, or with a headless LinuxCNC executing each program."""
        if self.control == "simulated":
            yield None
            return
        from ncpost.controls.linuxcnc.grinding import LinuxCNCGrinding
        from ncpost.controls.linuxcnc.link import LinuxCNCLink
        from ncpost.controls.linuxcnc.sim import HeadlessSim, SimError

        # a terminated demo still stops its LinuxCNC (it runs in its own session): `ncpost
        # demo` makes SIGTERM unwind like Ctrl-C, through the `closing(sim)` below
        sim = HeadlessSim(self.folder / "linuxcnc")
        try:
            sim.start()
        except SimError as error:  # not installed, or another LinuxCNC runs: the user can fix
            raise BadInput(f"--control linuxcnc: {error}", key="--control") from error
        with contextlib.closing(sim), LinuxCNCLink(ini=sim.ini) as link:
            link.feed_override(100.0)  # the sim's MAX_FEED_OVERRIDE: the dwell stays real
            if self.output == "tool-offset":
                link.mdi(f"T{DEMO_TOOL} M6 G43")  # the wheel is mounted before the batch
            machine = LinuxCNCGrinding(link, self.master, program,
                                       Decimal(str(self.profile.axis.resolution)))
            grinder.shift_measure = machine.shift_of
            yield machine

    @contextlib.contextmanager
    def _loop(self, values: queue.Queue[Any]) -> Iterator[subprocess.Popen]:
        """The emulated counter on its pty sending `values`, and `ncpost serve` reading it;
        both stopped on the way out, whatever happened."""
        from ncpost.gauge.emulator import Emulator

        stop = threading.Event()
        emulator = Emulator(values, profile=self.profile, interval=0.0)
        port = emulator.open()
        gauge_thread = threading.Thread(target=emulator.run, args=(stop,), daemon=True)
        gauge_thread.start()
        log = open(self.folder / "state" / "serve.log", "w", encoding="utf-8")  # noqa: SIM115
        service = subprocess.Popen(
            [sys.executable, "-m", "ncpost", "serve", "--profile", str(self.profile_path),
             "--port", port, *(["--http", self.http] if self.http else [])],
            stdout=log, stderr=subprocess.STDOUT)
        try:
            if self.output == "program":
                self._wait_master_ready(service)
            yield service
        finally:
            if service.poll() is None:
                service.send_signal(signal.SIGTERM)
                try:
                    service.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    service.kill()
            stop.set()
            gauge_thread.join(timeout=5)
            emulator.close()
            log.close()

    def _run(self, grinder: SimulatedGrinder, program: Path, machine: Any,
             progress: Any) -> DemoResult:
        from ncpost.gauge.emulator import Part

        values: queue.Queue[Part] = queue.Queue()
        write_series(self.folder / "state" / UNCOMPENSATED_FILE, grinder.real)
        with self._loop(values) as service:
            n, q = len(self.series), self.queue
            in_queue: deque[Part] = deque()  # ground, not yet at the gauge
            ground: list[float] = []  # what each part really is, whatever the gauge read
            for index in range(n):
                self._check_alive(service)
                part = index + 1
                kind = self.series.event(index)
                if kind is not None:  # the machine says so before it grinds the part
                    self._tell(kind, part, service)
                # the first q+1 parts are ground before any reading can have changed the program
                text = (grinder.master_text if part <= q + 1
                        else self._wait_decided(program, part, service))
                if machine is None:  # LinuxCNC's own cycle takes the place of the wait
                    time.sleep(self.cycle)
                size = grinder.grind(index, text)
                ground.append(float(size))
                in_queue.append(Part.of(size, grinder.real.gauge_error[index]))
                if len(in_queue) > q:
                    values.put(in_queue.popleft())
                if progress is not None:
                    progress(part, n)
            # the last q parts, one by one as in the loop: each only once the one before it is
            # decided (its program dropped), so a re-measure never meets the next part's line
            for part, reading in enumerate(in_queue, start=n - len(in_queue) + 1):
                if part > 1:
                    self._wait_decided(program, part + q, service)
                values.put(reading)
            self._wait_decided(program, n + 1 + q, service)
        result = self._result(ground)
        if machine is None:
            return result
        return replace(result, control=self.control, output=self.output,
                       seconds_per_part=sum(machine.seconds) / len(machine.seconds))

    def _run_features(self, program: Path, progress: Any) -> DemoResult:
        """Several features per part: each part's features ground with the program in the job
        folder (each section's shift), their lines sent in the gauge's order, and the next part
        only once every feature of this one is decided."""
        from ncpost.gauge.emulator import Part
        from ncpost.sim.grinder import feature_shifts, with_noise

        master_text = self.master.read_text(encoding="utf-8")
        real = {name: with_noise(s, self.noise, self.seed + i)
                for i, (name, s) in enumerate(self.features.items())}
        write_feature_series(self.folder / "state" / UNCOMPENSATED_FILE, real)
        order = self.profile.gauge_order
        values: queue.Queue[Part] = queue.Queue()
        ground: dict[str, list[float]] = {name: [] for name in self.features}
        with self._loop(values) as service:
            n = len(self.series)
            for index in range(n):
                part = index + 1
                shifts = {name: Decimal(0) for name in self.features}
                if part > 1:
                    text = self._wait_features(program, part, service)
                    shifts = {name: shift for name, (_, shift)
                              in feature_shifts(master_text, text, self.profile).items()}
                time.sleep(self.cycle)
                for name in order:
                    axis = dec(self.profile.feature_named(name).axis_per_dimension)
                    size = dec(real[name].dimension[index]) + dec(self.gain) * shifts[name] / axis
                    ground[name].append(float(size))
                    values.put(Part.of(size, real[name].gauge_error[index]))
                if progress is not None:
                    progress(part, n)
            self._wait_features(program, n + 1, service)
        return self._feature_results(real, ground)

    def _wait_features(self, program: Path, part: int, service: subprocess.Popen) -> str:
        """The program once every feature's header line is for `part` or later."""
        from ncpost.sim.grinder import FEATURE_HEADER

        deadline = time.monotonic() + self._decision_bound()
        while time.monotonic() < deadline:
            self._check_alive(service)
            try:
                text = program.read_text(encoding="utf-8")
            except FileNotFoundError:
                text = ""
            parts = {name: int(part) for part, _, name in FEATURE_HEADER.findall(text[:8192])}
            if set(parts) == set(self.features) and min(parts.values()) >= part:
                return text
            time.sleep(0.005)
        raise TimeoutError(f"the service did not decide every feature of part {part - 1} "
                           "in time")

    def _feature_results(self, real: dict[str, Any], ground: dict[str, list[float]]
                         ) -> DemoResult:
        from ncpost.sim.report import runs_from_state

        runs = runs_from_state(self.folder / "state", self.profile)
        title = f"ncpost demo: {self.scenario}, {len(self.series)} parts"
        runs = [replace(r, title=f"{title}: {r.feature}, law "
                                 f"{self.profile.feature_named(r.feature).law.name}")
                for r in runs]
        write_report(runs, self.chart)
        results = {}
        for run in runs:
            f = self.profile.feature_named(run.feature)
            dims, made = real[run.feature].dimension, ground[run.feature]
            after = None
            if len(made) > 1:
                after = (capability(dims[1:], f.desired, f.tolerance).max_abs_error,
                         capability(made[1:], f.desired, f.tolerance).max_abs_error)
            results[run.feature] = DemoResult(
                capability(dims, f.desired, f.tolerance), capability(made, f.desired,
                                                                     f.tolerance),
                self.chart.resolve(), self.folder, f.law.name, self.scenario, self.gain,
                self.queue, after, tuple(p for p, _ in run.remeasured))
        first = next(iter(results.values()))
        return replace(first, law="per feature", features=results)

    def _tell(self, kind: EventKind, part: int, service: subprocess.Popen) -> None:
        """An event record into the inbox, and wait until the service has applied it."""
        record = write_event(self.folder / "inbox",
                             ProcessEvent(kind, datetime.now(UTC), part))
        deadline = time.monotonic() + self._decision_bound()
        while record.exists():
            self._check_alive(service)
            if time.monotonic() > deadline:
                raise TimeoutError(f"the service did not take the {kind} event in time")
            time.sleep(0.01)

    def _wait_master_ready(self, service: subprocess.Popen) -> None:
        """Until the service says the master is ready (`master_ready`): the demo has just
        copied it into its folder, and a first reading before `service.master_settle` has
        passed would meet a master that may still be being written (a `master_changing`
        alarm, right for a real copy, false for the demo's own)."""
        log = self.folder / "state" / "serve.log"
        deadline = time.monotonic() + self.profile.service.master_settle + 30
        while MASTER_READY not in log.read_bytes():
            self._check_alive(service)
            if time.monotonic() > deadline:
                raise TimeoutError("the service did not find the master ready in time")
            time.sleep(0.02)

    def _check_alive(self, service: subprocess.Popen) -> None:
        if service.poll() is not None:
            tail = (self.folder / "state" / "serve.log").read_text(errors="replace")[-2000:]
            raise RuntimeError(f"ncpost serve stopped (exit {service.returncode}):\n{tail}")

    def _wait_decided(self, program: Path, part: int, service: subprocess.Popen) -> str:
        """The program for `part` once the service has dropped it; stops if the service does.
        With the tool-offset output: the master, once the tool table holds `part`'s value."""
        if self.output == "tool-offset":
            return self._wait_tool_offset(part, service)
        deadline = time.monotonic() + self._decision_bound()
        while time.monotonic() < deadline:
            self._check_alive(service)
            self._check_not_held(part)
            try:
                text = program.read_text(encoding="utf-8")
                if (program_part(text) or 0) >= part:
                    return text
            except FileNotFoundError:
                pass
            time.sleep(0.005)
        raise TimeoutError(f"the service did not drop the program for part {part} in time")

    def _wait_tool_offset(self, part: int, service: subprocess.Popen) -> str:
        from ncpost.controls.linuxcnc.offsets import load_state
        from ncpost.outputs.linuxcnc import state_file

        path = state_file(self.folder / "state", DEMO_FEATURE)
        # the writer's own worst case (its idle wait, the MDI, the read-backs) on top
        deadline = time.monotonic() + self._decision_bound() + self._longest_write()
        while time.monotonic() < deadline:
            self._check_alive(service)
            self._check_not_held(part)
            with contextlib.suppress(FileNotFoundError, ValueError):
                entry = load_state(path).get(DEMO_TOOL)
                if entry is not None and entry.pending is None and (entry.part or 0) >= part:
                    return self.master.read_text(encoding="utf-8")
            time.sleep(0.005)
        raise TimeoutError(f"the service did not write tool T{DEMO_TOOL}'s offset for part "
                           f"{part} in time")

    def _decision_bound(self) -> float:
        """How long the service may take from a reading to its program in the job folder:
        the gauge's settle, the master's settle, one drop retry, a loop turn."""
        service = self.profile.service
        return service.settle + service.master_settle + service.drop_retry_max + SERVICE_TURN

    def _longest_write(self) -> float:
        from ncpost.controls.linuxcnc.link import REPLY_TIMEOUT
        from ncpost.controls.linuxcnc.offsets import longest_write
        from ncpost.outputs.kinds import LinuxCNCOutput

        output = self.profile.feature_named(DEMO_FEATURE).output
        assert isinstance(output, LinuxCNCOutput)
        return longest_write(output.idle_timeout, REPLY_TIMEOUT)

    def _check_not_held(self, part: int) -> None:
        """A drop for `part` that failed in a way only an operator can end: stop now, with
        the service's reason, instead of waiting out the bound."""
        decided = part - 1 - self.queue
        try:
            with open(self.folder / "state" / "serve.log", "rb") as log:
                log.seek(self._log_read)
                new = log.read()
        except FileNotFoundError:
            return
        complete = new[:new.rfind(b"\n") + 1]  # a line being written is read next time
        self._log_read += len(complete)
        self._drop_failures += [line for line in complete.decode(errors="replace").splitlines()
                                if '"drop_failed"' in line]
        for line in self._drop_failures:
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                if event.get("part") == decided and event.get("kind") in HOLDING_DROP_FAILURES:
                    raise RuntimeError(f"ncpost serve could not drop part {part}'s correction "
                                       f"({event['kind']}): {event.get('detail')}")

    def _result(self, ground: list[float]) -> DemoResult:
        """The summary of the parts as they really are (as the replay counts), the chart of what
        the service saw (a first reading off by a chip stays there unless it was re-measured)."""
        from ncpost.sim.report import run_from_state

        run = replace(run_from_state(self.folder / "state", self.profile),
                      title=f"ncpost demo: {self.scenario}, law {self.law}, "
                            f"{len(self.series)} parts")
        p = self.profile.process
        real = load_series(self.folder / "state" / UNCOMPENSATED_FILE)
        without = capability(real.dimension, p.desired, p.tolerance)
        with_comp = capability(ground, p.desired, p.tolerance)
        write_report(run, self.chart)
        remeasured = tuple(part for part, _ in run.remeasured)
        after = None
        if len(ground) > 1:
            after = (capability(real.dimension[1:], p.desired, p.tolerance).max_abs_error,
                     capability(ground[1:], p.desired, p.tolerance).max_abs_error)
        return DemoResult(without, with_comp, self.chart.resolve(), self.folder, self.law,
                          self.scenario, self.gain, self.queue, after, remeasured)

    def cleanup(self) -> None:
        if not self.keep:
            shutil.rmtree(self.folder, ignore_errors=True)


def summary_table(result: DemoResult, paper: bool) -> list[tuple[str, str, str]]:
    """Rows like the summary under the paper's Table 2."""
    def fmt(value: float | None, digits: int) -> str:
        return "n/a" if value is None else f"{value:.{digits}f}"

    a, b = result.without, result.with_compensation
    rows = [
        ("parts in tolerance", f"{a.in_tolerance}/{a.parts} ({a.share_in_tolerance:.1%})",
         f"{b.in_tolerance}/{b.parts} ({b.share_in_tolerance:.1%})"),
        ("largest error (mm)", fmt(a.max_abs_error, 4), fmt(b.max_abs_error, 4)),
    ]
    if result.max_error_after_first is not None:
        first_out = result.max_error_after_first
        rows.append(("largest error after part 1", fmt(first_out[0], 4), fmt(first_out[1], 4)))
    rows += [
        ("mean (mm)", fmt(a.mean, 5), fmt(b.mean, 5)),
        ("sigma (mm)", fmt(a.sigma, 5), fmt(b.sigma, 5)),
        ("Cpk", fmt(a.cpk, 2), fmt(b.cpk, 2)),
    ]
    if result.remeasured:  # a reading far from the law's prediction, read again
        parts = ", ".join(map(str, result.remeasured))
        rows.append(("parts re-measured", "", f"{len(result.remeasured)}: {parts}"))
    if paper:
        # The paper prints 33 for its baseline; its own column gives 29 by the strict count.
        rows.append(("paper's Table 2", "33/68 printed (29 by its data), max 0.019",
                     "65/68, max after part 1 0.007 (a second physical run)"))
    return rows


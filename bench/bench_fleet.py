"""A fleet on one broker: N real `ncpost serve`, a real Mosquitto restarted in the middle.

Each machine is a real `ncpost serve --profile <its own>` with [mqtt] pointing at a Mosquitto
on loopback, fed by the demo's simulated grinder (ncpost.sim.grinder: each part ground with the
program really in the machine's job folder, its reading written into the inbox as the gauge
listener writes it) at one part per `--interval` seconds. A subscriber with a persistent session
takes every decision message; halfway the broker is stopped and started again.

Printed: every decision of every machine received or not (none lost: the check), the end-to-end
latency from the decision's commit (its `decided_at` in the store) to the message received,
p50/p99 (all, and outside the outage), and the CPU time and peak memory of one ncpost serve.

    .venv/bin/python bench/bench_fleet.py [--machines 20] [--parts 40] [--interval 1.0]
        [--outage 3.0] [--plant HOST:PORT]   # --plant: also run `ncpost plant` and check it
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ncpost.gauge.listener import write_record  # noqa: E402
from ncpost.gauge.records import MeasurementRecord  # noqa: E402
from ncpost.plant.mosquitto import Mosquitto  # noqa: E402
from ncpost.profile import load_profile  # noqa: E402
from ncpost.sim.grinder import SimulatedGrinder  # noqa: E402
from ncpost.sim.series import load_series  # noqa: E402

SCENARIO = ROOT / "ncpost" / "data" / "scenarios" / "table2_baseline.csv"


def machine_profile(folder: Path, url: str, name: str) -> Path:
    """The shipped paper profile (FANUC master), with this machine's folders and broker."""
    shipped = (ROOT / "machine_profiles" / "paper_insert_grinder.toml").read_text()
    master = load_profile().nc.master
    assert master is not None
    master_path = (ROOT / "machine_profiles" / master).resolve()
    for sub in ("inbox", "jobs", "state"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    text = shipped.replace(f'master = "{master}"', f'master = "{master_path}"')
    text += (f'\n[mqtt]\nurl = "{url}"\nmachine = "{name}"\n')
    if "[service]" in text:
        text = text.replace("[service]", '[service]\ninbox = "inbox"\njobs = "jobs"\n'
                            'state = "state"', 1)
    else:
        text += '\n[service]\ninbox = "inbox"\njobs = "jobs"\nstate = "state"\n'
    path = folder / "profile.toml"
    path.write_text(text)
    return path


class Collector:
    """Every decision message, with the wall-clock time it arrived."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as mqtt

        self.got: dict[tuple[str, int], float] = {}
        self.duplicates = 0
        self.lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-fleet",
                                  protocol=mqtt.MQTTv311, clean_session=False)
        self.client.reconnect_delay_set(1, 2)
        self.ready = threading.Event()
        self.client.on_connect = lambda c, *_: c.subscribe("ncpost/+/+/decision", qos=1)
        self.client.on_subscribe = lambda *_: self.ready.set()
        self.client.on_message = self.message
        self.client.connect("127.0.0.1", port, 30)
        self.client.loop_start()

    def message(self, client: object, userdata: object, msg: object) -> None:
        now = time.time()
        body = json.loads(msg.payload)  # type: ignore[attr-defined]
        key = (body["machine"], body["id"])
        with self.lock:
            if key in self.got:
                self.duplicates += 1
            else:
                self.got[key] = now

    def count(self) -> int:
        with self.lock:
            return len(self.got)


def grind_machine(folder: Path, profile_path: Path, parts: int, interval: float,
                  start: float, stop: threading.Event) -> None:
    """The simulated grinder of one machine: one part per interval, with the program in force."""
    profile = load_profile(profile_path)
    master = Path(profile.nc.master or "")
    program = folder / "jobs" / f"{profile.nc.program_name}{profile.nc.extension}"
    grinder = SimulatedGrinder(profile, master, program, load_series(SCENARIO))
    for k in range(1, parts + 1):
        wait = start + (k - 1) * interval - time.monotonic()
        if wait > 0 and stop.wait(wait):
            return
        text = program.read_text() if program.exists() else master.read_text()
        size = grinder.grind((k - 1) % len(grinder.real), text)
        record = MeasurementRecord(k, size, "mm", "MT60K-1", datetime.now(UTC),
                                   f"+{size:>12}  =A")
        write_record(folder / "inbox", record, k)


def committed(state: Path) -> dict[int, tuple[float, float]]:
    """id -> (commit time, drop time) of every decision in a state (UTC wall clock; a decision
    that dropped no program: its commit time twice). A decision is published once its drop is
    settled, so the second is when it could go out at the earliest."""
    db = sqlite3.connect(f"file:{state / 'ncpost.db'}?mode=ro", uri=True)
    try:
        rows = db.execute("SELECT id, decided_at, COALESCE(dropped_at, decided_at) FROM "
                          "decisions").fetchall()
    finally:
        db.close()
    return {i: (datetime.fromisoformat(t).timestamp(), datetime.fromisoformat(d).timestamp())
            for i, t, d in rows}


def proc_usage(pid: int) -> tuple[float, int]:
    """(CPU seconds, peak resident KiB) of a live process, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu = (int(fields[11]) + int(fields[12])) / ticks
    peak = next(int(line.split()[1]) for line in Path(f"/proc/{pid}/status").read_text()
                .splitlines() if line.startswith("VmHWM:"))
    return cpu, peak


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def figures(values: list[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    return {"n": len(values), "p50": round(statistics.median(values), 1),
            "p99": round(percentile(values, 0.99), 1), "max": round(max(values), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=20)
    ap.add_argument("--parts", type=int, default=40)
    ap.add_argument("--interval", type=float, default=1.0)
    ap.add_argument("--outage", type=float, default=3.0, help="seconds the broker is down")
    ap.add_argument("--plant", help="HOST:PORT: also run `ncpost plant` there and check it "
                    "shows every machine")
    ap.add_argument("--keep", action="store_true", help="keep the folders")
    args = ap.parse_args()
    top = Path(tempfile.mkdtemp(prefix="ncpost-fleet-"))
    broker = Mosquitto(top / "broker").start()
    collector = Collector(broker.port)
    assert collector.ready.wait(10), "the subscriber did not subscribe"
    names = [f"g{n:02d}" for n in range(1, args.machines + 1)]
    serves: dict[str, subprocess.Popen[bytes]] = {}
    plant = None
    if args.plant:
        plant = subprocess.Popen([sys.executable, "-m", "ncpost", "plant", "--mqtt", broker.url,
                                  "--http", args.plant], stderr=open(top / "plant.log", "ab"))  # noqa: SIM115
    for name in names:
        folder = top / name
        profile = machine_profile(folder, broker.url, name)
        serves[name] = subprocess.Popen(
            [sys.executable, "-m", "ncpost", "serve", "--profile", str(profile)],
            stdout=subprocess.DEVNULL, stderr=open(folder / "serve.log", "ab"),  # noqa: SIM115
            stdin=subprocess.DEVNULL, cwd=folder)
    # every service up and on the broker before the first part (a loaded machine: 10 s or more)
    deadline = time.monotonic() + 120
    waiting = set(names)
    while waiting and time.monotonic() < deadline:
        waiting = {n for n in waiting if serves[n].poll() is None and
                   '"event": "mqtt_up"' not in (top / n / "serve.log").read_text()}
        time.sleep(0.2)
    dead = [n for n, proc in serves.items() if proc.poll() is not None] or sorted(waiting)
    if dead:
        for proc in serves.values():
            proc.kill()
        broker.stop()
        log = (top / dead[0] / "serve.log").read_text()[-2000:]
        sys.exit(f"ncpost serve of {', '.join(dead)} did not come up:\n{log}")
    stop = threading.Event()
    started = time.monotonic()  # of the run, for the CPU share (one serve's start is not in it)
    cpu_before, _ = proc_usage(serves[names[0]].pid)
    start = time.monotonic() + 0.5
    grinders = [threading.Thread(target=grind_machine, args=(
        top / name, top / name / "profile.toml", args.parts, args.interval,
        start + i * args.interval / len(names), stop), daemon=True)
        for i, name in enumerate(names)]
    for thread in grinders:
        thread.start()
    half = start + args.parts * args.interval / 2 - time.monotonic()
    time.sleep(max(0.0, half))
    down_from = time.time()
    broker.stop()
    time.sleep(args.outage)
    broker.start()
    down_to = time.time()
    for thread in grinders:
        thread.join()
    expected = args.machines * args.parts
    deadline = time.monotonic() + 60
    while collector.count() < expected and time.monotonic() < deadline:
        time.sleep(0.2)
    first = serves[names[0]]
    cpu, peak = proc_usage(first.pid)
    cpu -= cpu_before
    for proc in serves.values():
        proc.terminate()
    for proc in serves.values():
        proc.wait(20)
    latencies, steady, dropping, sending = [], [], [], []
    missing = 0
    decided = 0
    for name in names:
        for row_id, (at, dropped) in committed(top / name / "state").items():
            decided += 1
            got = collector.got.get((name, row_id))
            if got is None:
                missing += 1
                continue
            latencies.append(1000 * (got - at))
            if not down_from - 1 <= at <= down_to + 6:  # outage + paho's reconnect delay
                steady.append(1000 * (got - at))
                dropping.append(1000 * (dropped - at))
                sending.append(1000 * (got - dropped))
    collector.client.loop_stop()
    shown = None
    if plant is not None:  # the page shows every machine, each at its last part
        import urllib.request

        time.sleep(1.0)
        with urllib.request.urlopen(f"http://{args.plant}/api/fleet", timeout=10) as answer:
            fleet = json.loads(answer.read())
        shown = {"machines": len(fleet["machines"]), "at_last_part": sum(
            m["features"][0]["last_part"] == args.parts for m in fleet["machines"]),
            "counts": fleet["counts"]}
        plant.terminate()
        plant.wait(10)
    broker.stop()
    result = {
        "machines": args.machines, "parts_each": args.parts, "interval_s": args.interval,
        "broker_outage_s": args.outage, "decisions": decided, "received": len(latencies),
        "lost": missing, "duplicates": collector.duplicates,
        "latency_ms_all": figures(latencies),
        "latency_ms_outside_outage": figures(steady),
        "of_which_commit_to_drop_ms": figures(dropping),
        "of_which_drop_to_message_ms": figures(sending),
        "one_serve": {"cpu_s": round(cpu, 2), "cpu_percent": round(
            100 * cpu / (time.monotonic() - started), 1), "peak_rss_mib": round(
            peak / 1024, 1)},
        "plant_page": shown,
        "folder": str(top),
    }
    print(json.dumps(result, indent=2))
    if not args.keep:
        subprocess.run(["rm", "-rf", str(top)], check=False)
    sys.exit(0 if missing == 0 and decided == expected else 1)


if __name__ == "__main__":
    main()

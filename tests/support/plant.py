"""Helpers for the plant tests: a real Mosquitto, a subscriber with a session of its own, a
profile with an [mqtt] section."""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from ncpost.plant.mosquitto import Mosquitto, mosquitto_path
from support.service import record_text, wait_until, write_profile, write_record

# The polling observer (watchdog's too): the plant tests do not need an inotify instance each,
# which a machine shared by many test runs may have run out of.
POLLING = {"observer": "polling", "poll_interval": 0.05}


def require_mosquitto() -> None:
    if mosquitto_path() is None:
        if os.environ.get("NCPOST_REQUIRE_ORACLES") == "1":
            pytest.fail("mosquitto is required in CI but not installed")
        pytest.skip("mosquitto not installed (run tools/setup as root)")


def broker_in(folder: Path, **kw: Any) -> Mosquitto:
    require_mosquitto()
    return Mosquitto(folder, **kw)


def plant_profile(root: Path, url: str, machine: str = "g1", **mqtt: Any) -> Path:
    path = write_profile(root, service=POLLING)
    lines = ["[mqtt]", f"url = {json.dumps(url)}", f"machine = {json.dumps(machine)}"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in mqtt.items()]
    with path.open("a") as out:
        out.write("\n".join(lines) + "\n")
    return path


@dataclass(frozen=True)
class Received:
    topic: str
    payload: bytes
    retain: bool

    @property
    def json(self) -> Any:
        return json.loads(self.payload)


class Subscriber:
    """Everything under ncpost/#, QoS 1, with a persistent session: a broker that restarts
    keeps what was published for it meanwhile."""

    def __init__(self, port: int, client_id: str = "test-subscriber",
                 auth: tuple[str, str] | None = None) -> None:
        import paho.mqtt.client as mqtt

        self.messages: list[Received] = []
        self._lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id,
                                  protocol=mqtt.MQTTv311, clean_session=False)
        self.client.reconnect_delay_set(min_delay=1, max_delay=2)
        if auth is not None:
            self.client.username_pw_set(*auth)
        self.subscribed = threading.Event()
        self.client.on_connect = lambda c, *_: c.subscribe("ncpost/#", qos=1)
        self.client.on_subscribe = lambda *_: self.subscribed.set()
        self.client.on_message = self._message
        self.client.connect("127.0.0.1", port, keepalive=10)
        self.client.loop_start()

    def _message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self._lock:
            self.messages.append(Received(msg.topic, bytes(msg.payload), bool(msg.retain)))

    def on(self, topic: str) -> list[Received]:
        with self._lock:
            return [m for m in self.messages if m.topic == topic]

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def distinct(messages: list[Received]) -> list[Received]:
    """First arrival of each payload id (of an alarm: id and count, each input of a counted
    alarm's run is a message): what a subscriber keeps after deduplicating."""
    seen: dict[tuple[int, int], Received] = {}
    for m in messages:
        key = (m.json["id"], m.json.get("count", 1))
        if key in seen:
            assert seen[key].payload == m.payload, "a duplicate with other bytes"
        else:
            seen[key] = m
    return list(seen.values())


SIZES = ("9.4372", "9.4312", "9.4355", "9.4401")  # the last one out of tolerance


def feed(root: Path, parts: range, sizes: tuple[str, ...] = SIZES) -> None:
    """One record at a time, each decided (and its program dropped) before the next: a record
    leaves the inbox after that."""
    for k in parts:
        path = write_record(root / "inbox", f"{k:06d}.json",
                            record_text(k, sizes[k % len(sizes)]))
        wait_until(lambda p=path: not p.exists(), what=f"part {k} decided")

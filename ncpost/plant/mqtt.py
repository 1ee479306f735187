"""MQTT: every decision and alarm to the plant's broker, QoS 1, stored and forwarded.

Topics: `ncpost/<machine>/<feature>/decision` (its `ncpost history --json` object plus
"machine", "feature" and "id", the decision's number in the store), `ncpost/<machine>/alarm`
(each alarm as it is raised, and each further input of a counted alarm's run, with its
`count`), `ncpost/<machine>/status` (retained: `online`; `offline` is the
last will and the clean stop), `ncpost/<machine>/alarms` (retained: the open alarms now),
`ncpost/<machine>/summary` (retained: what the plant page shows of the machine).

Store and forward without a queue of its own: the messages are the committed decision and alarm
rows themselves, and what the broker acknowledged is a cursor in the store's meta table
(`mqtt.published`), moved only over acknowledged messages (PUBACK; up to 16 in flight). So a
crash, a broker away or a bad URL only delays a message, never loses or reorders one; after a
crash the messages that were in flight may come twice, with the same bytes. A decision goes out
once its drop is settled (its program is in the job folder, or never will be: superseded,
held), so its object is final.

The link never stops the loop: it runs on its own thread with its own connection to the store,
and a broker it cannot reach is one log line and a `plant_link` alarm, cleared when it is back.
"""

from __future__ import annotations

import json
import ssl
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from ncpost.errors import BadInput
from ncpost.loop.alarms import AlarmKind
from ncpost.loop.store import Store
from ncpost.plant.features import MAIN
from ncpost.profile import Mqtt, Profile, profile_relative

CURSOR_KEY = "mqtt.published"
LINK_ALARM = AlarmKind.PLANT_LINK
UNSETTLED = ("pending", "refused")  # drop states that may still change the history object
POLL = 0.02  # seconds between looks at the store for new rows (PRAGMA data_version: cheap)
RECENT = 60  # readings of each feature in the retained summary (the plant page's sparkline)
WINDOW = 16  # messages in flight at once
RESEND_AFTER = 30.0  # seconds connected without a PUBACK before the message is sent again

Log = Callable[..., None]


@dataclass(frozen=True)
class Broker:
    host: str
    port: int
    tls: bool

    def __str__(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"


def parse_url(url: str) -> Broker:
    """`mqtt://HOST[:PORT]` (1883) or `mqtts://HOST[:PORT]` (8883, TLS)."""
    parts = urlsplit(url.strip())
    if parts.scheme not in ("mqtt", "mqtts"):
        raise BadInput(f"'{url}' is not mqtt://HOST:PORT or mqtts://HOST:PORT", key="mqtt.url")
    try:
        port = parts.port
    except ValueError:
        raise BadInput(f"'{url}': the port is not a number from 1 to 65535",
                       key="mqtt.url") from None
    if not parts.hostname or parts.path not in ("", "/") or parts.query or parts.username:
        raise BadInput(f"'{url}' is not mqtt://HOST:PORT (no path, query or user in it; "
                       "give username/password as their own keys)", key="mqtt.url")
    tls = parts.scheme == "mqtts"
    return Broker(parts.hostname, port or (8883 if tls else 1883), tls)


@dataclass(frozen=True)
class Message:
    stream: str  # "decision" or "alarm": each has its own cursor
    row_id: int
    topic: str
    payload: bytes


def _payload(obj: dict[str, Any]) -> bytes:
    """The same row gives the same bytes, so a duplicate after a crash is the same message."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode("utf-8")


class Outbox:
    """The committed rows not yet acknowledged by the broker, in order, and the cursor."""

    def __init__(self, store: Store, machine: str) -> None:
        self.store = store
        self.machine = machine
        self.cursor = {"decision": 0, "alarm": 0, **(store.meta(CURSOR_KEY) or {})}

    def next(self, stream: str, after: int | None = None) -> Message | None:
        """The first message of `stream` after row `after` (default: the cursor)."""
        after = self.cursor[stream] if after is None else after
        if stream == "decision":
            rows = self.store.history_after(after, limit=1)
            if not rows or rows[0][1] in UNSETTLED:
                return None
            row_id, _, obj = rows[0]
            feature = obj.get("feature") or MAIN
            topic = f"ncpost/{self.machine}/{feature}/decision"
            body = {**obj, "machine": self.machine, "feature": feature, "id": row_id}
            return Message(stream, row_id, topic, _payload(body))
        # every input of an alarm: its raising (count 1) and each further one of a counted
        # alarm's run (bad records in a row), which the retained `alarms` only sums up
        row = self.store.db.execute(
            "SELECT i.id, i.alarm_id, a.kind, i.part, i.message, a.stops, a.raised_at, i.times"
            " FROM alarm_inputs i JOIN alarms a ON a.id = i.alarm_id WHERE i.id > ?"
            " ORDER BY i.id LIMIT 1", (after,)).fetchone()
        if row is None:
            return None
        row_id, alarm_id, kind, part, text, stops, raised_at, times = row
        body = {"id": alarm_id, "kind": kind, "part": part, "message": text,
                "stops_compensation": bool(stops), "raised_at": raised_at, "count": times,
                "machine": self.machine}
        return Message(stream, row_id, f"ncpost/{self.machine}/alarm", _payload(body))

    def done(self, *messages: Message) -> None:
        """The broker has them (each stream's in order): durably past them, in one commit."""
        for message in messages:
            self.cursor[message.stream] = message.row_id
        with self.store.transaction():
            self.store.set_meta(CURSOR_KEY, self.cursor)

    def summary(self, profile: Profile, page_url: str | None) -> bytes:
        """What the plant page shows of this machine, from the store (retained, so a page
        started later sees every machine at once): per feature (the profile's, in its order)
        its law, size and tolerance, the last part, the in-tolerance count, the offset, the
        last RECENT readings. The top-level law, desired and tolerance are the first
        feature's (the law: "per feature" when the features' laws differ)."""
        found = {f.name: self._feature_summary(profile, f.name) for f in profile.features}
        laws = {f["law"] for f in found.values()}
        first = next(iter(found.values()))
        opened = self.store.alarms(open_only=True)
        standing = [a for a in opened if a.holding or a.cleared_at is None]
        return _payload({
            "machine": self.machine, "page": page_url,
            "law": first["law"] if len(laws) == 1 else "per feature",
            "unit": profile.process.unit, "desired": first["desired"],
            "tolerance": first["tolerance"], "features": found,
            "open_alarms": len(standing), "holding": any(a.holding for a in opened)})

    def _feature_summary(self, profile: Profile, name: str) -> dict[str, Any]:
        db = self.store.db
        total, good = db.execute("SELECT COUNT(*), COALESCE(SUM(oot_run = 0), 0) FROM decisions"
                                 " WHERE seq IS NOT NULL AND feature = ?", (name,)).fetchone()
        recent = db.execute("SELECT part, measured, oot_run = 0 FROM decisions WHERE seq IS NOT"
                            " NULL AND feature = ? ORDER BY seq DESC LIMIT ?",
                            (name, RECENT)).fetchall()[::-1]
        last = self.store.latest_decision(final=True, feature=name)
        own = profile.for_feature(name)
        feature: dict[str, Any] = {
            "law": last.law_state.get("law", own.law.name) if last else own.law.name,
            "desired": own.process.desired, "tolerance": own.process.tolerance,
            "parts": total, "in_tolerance": good,
            "recent": [[part, measured, bool(ok)] for part, measured, ok in recent],
            "last_part": None, "measured": None, "offset_next": None,
            "compensation_next": None, "action": None}
        if last is not None:
            feature.update({"last_part": last.part, "measured": last.measured,
                            "offset_next": float(last.offset_next),
                            "compensation_next": last.compensation_next,
                            "action": last.action})
        return feature

    def open_alarms(self) -> bytes:
        return _payload({"machine": self.machine, "alarms": [
            {"id": a.id, "kind": a.kind, "part": a.part, "message": a.message,
             "stops_compensation": a.stops, "holding": a.holding, "raised_at": a.raised_at,
             "cleared": a.cleared_at is not None, "count": a.count}
            for a in self.store.alarms(open_only=True)]})


def _password(config: Mqtt, profile: Profile) -> str | None:
    if config.password_file is None:
        return config.password
    path = profile_relative(profile, config.password_file)
    assert path is not None
    try:
        return path.read_text(encoding="utf-8").splitlines()[0]
    except (OSError, IndexError, UnicodeDecodeError) as exc:
        raise BadInput(f"cannot read the password: {exc}", source=path,
                       key="mqtt.password_file") from None


def make_client(broker: Broker, client_id: str, *, username: str | None = None,
                password: str | None = None, ca_file: Path | None = None,
                cert_file: Path | None = None, key_file: Path | None = None,
                clean_session: bool = True) -> Any:
    """A paho 2 client for `broker` (MQTT 3.1.1), with its user and TLS set up."""
    import paho.mqtt.client as mqtt

    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id,
                         protocol=mqtt.MQTTv311, clean_session=clean_session)
    client.reconnect_delay_set(min_delay=1, max_delay=5)
    if username is not None:
        client.username_pw_set(username, password)
    if broker.tls:
        def text(path: Path | None) -> str | None:
            return None if path is None else str(path)

        client.tls_set(ca_certs=text(ca_file), certfile=text(cert_file),
                       keyfile=text(key_file), cert_reqs=ssl.CERT_REQUIRED)
    return client


class Link:
    """A paho client that reconnects by itself; says when it is up and what was acknowledged."""

    def __init__(self, broker: Broker, config: Mqtt, profile: Profile, machine: str,
                 on_up: Callable[[], None], on_down: Callable[[str], None]) -> None:
        self.status_topic = f"ncpost/{machine}/status"
        self.client = make_client(
            broker, f"ncpost-{machine}", username=config.username,
            password=_password(config, profile) if config.username is not None else None,
            ca_file=profile_relative(profile, config.ca_file),
            cert_file=profile_relative(profile, config.cert_file),
            key_file=profile_relative(profile, config.key_file))
        self.client.will_set(self.status_topic, "offline", qos=1, retain=True)
        self.broker = broker
        self.keepalive = config.keepalive
        self.up = threading.Event()
        self._changed = threading.Condition()
        self._on_up, self._on_down = on_up, on_down
        self.client.on_connect = self._connected
        self.client.on_connect_fail = self._failed
        self.client.on_disconnect = self._disconnected
        self.client.on_publish = self._published

    def start(self) -> None:
        self.client.connect_async(self.broker.host, self.broker.port, self.keepalive)
        self.client.loop_start()

    def stop(self) -> None:
        """`offline`, then a clean disconnect; if the broker does not acknowledge the offline,
        no clean disconnect (which would cancel the will): the socket closes with the process
        and the broker publishes the last will, `offline` all the same."""
        said = False
        if self.up.is_set():
            info = self.client.publish(self.status_topic, "offline", qos=1, retain=True)
            deadline = time.monotonic() + 2.0
            while not (said := self.delivered(info)) and time.monotonic() < deadline:
                self.wait_change(0.05)
        if said:
            self.client.disconnect()
        self.client.loop_stop()

    def _connected(self, client: Any, userdata: Any, flags: Any, reason: Any,
                   properties: Any) -> None:
        if reason.is_failure:
            self._on_down(f"the broker refused the connection: {reason}")
            return
        client.publish(self.status_topic, "online", qos=1, retain=True)
        self.up.set()
        self._on_up()

    def _failed(self, client: Any, userdata: Any) -> None:
        self._on_down("cannot connect (is the broker running, and the host and port right?)")

    def _disconnected(self, client: Any, userdata: Any, flags: Any, reason: Any,
                      properties: Any) -> None:
        was_up = self.up.is_set()
        self.up.clear()
        with self._changed:
            self._changed.notify_all()
        if was_up:
            self._on_down(f"connection lost: {reason}")

    def _published(self, client: Any, userdata: Any, mid: int, reason: Any,
                   properties: Any) -> None:
        with self._changed:
            self._changed.notify_all()

    def publish(self, message: Message) -> Any:
        """paho's MessageInfo of the message, QoS 1."""
        return self.client.publish(message.topic, message.payload, qos=1)

    def publish_retained(self, topic: str, payload: bytes) -> None:
        self.client.publish(topic, payload, qos=1, retain=True)

    @staticmethod
    def delivered(info: Any) -> bool:
        """The broker acknowledged it. A message published in the instant the link went down
        says so with an error here even once paho has sent it after the reconnect: it goes
        again after RESEND_AFTER (a duplicate, never a loss)."""
        try:
            return bool(info.is_published())
        except (RuntimeError, ValueError):
            return False

    def wait_change(self, timeout: float) -> None:
        """Until an acknowledgement comes, the link goes down, or `timeout`."""
        with self._changed:
            self._changed.wait(timeout)


class Publisher:
    """`ncpost serve`'s MQTT thread: rows from the store to the broker, in order."""

    def __init__(self, profile: Profile, state: Path, log: Log) -> None:
        self.profile = profile
        self.config = profile.mqtt
        self.state = state
        self.log = log
        self.machine = self.config.machine or ""
        self._down_since: str | None = None
        self._logged_up = False
        self._store: Store | None = None
        self._alarm_lock = threading.Lock()
        self._pending_down: list[str] = []
        self._was_up = threading.Event()

    # --- the link's state as alarms -----------------------------------------------------------
    def _down(self, why: str) -> None:
        """Called from paho's thread: noted, and alarmed by the publisher's own thread."""
        with self._alarm_lock:
            self._pending_down.append(why)

    def _up(self) -> None:
        self._was_up.set()

    def _sync_link_alarm(self, store: Store, broker: str, up: bool) -> None:
        from ncpost.loop.alarms import sync_alarm_files
        from ncpost.loop.store import NewAlarm

        with self._alarm_lock:
            reasons, self._pending_down = self._pending_down, []
        if up and not self._logged_up:
            self._logged_up, self._down_since = True, None
            self.log("mqtt_up", broker=broker)
            with store.transaction():
                cleared = store.clear(LINK_ALARM)
            if cleared:
                sync_alarm_files(store)
        elif reasons and not up and self._down_since is None:
            self._logged_up, self._down_since = False, reasons[-1]
            self.log("mqtt_down", broker=broker, detail=reasons[-1])
            with store.transaction():
                if store.uncleared(LINK_ALARM) is None:
                    store.add_alarm(NewAlarm(LINK_ALARM, f"MQTT {broker}: {reasons[-1]}; "
                                             "messages wait in the state and go out when "
                                             "it is back"))
            sync_alarm_files(store)
        elif not up and self._logged_up:
            self._logged_up = False  # lost, its reason comes with the next look

    def _config_failed(self, store: Store, why: str) -> None:
        from ncpost.loop.alarms import sync_alarm_files
        from ncpost.loop.store import NewAlarm

        self.log("mqtt_down", broker=self.config.url, detail=why)
        with store.transaction():
            if store.uncleared(LINK_ALARM) is None:
                store.add_alarm(NewAlarm(LINK_ALARM, f"MQTT: {why}; not publishing until the "
                                         "profile is fixed and serve restarted"))
        sync_alarm_files(store)

    # --- the thread ---------------------------------------------------------------------------
    @staticmethod
    def _fill(outbox: Outbox, link: Link, inflight: list[list[Any]]) -> None:
        """Publish the next messages of each stream, after those already in flight."""
        while len(inflight) < WINDOW:
            last = {m.stream: m.row_id for m, _, _ in inflight}
            message = (outbox.next("alarm", last.get("alarm"))
                       or outbox.next("decision", last.get("decision")))
            if message is None:
                return
            inflight.append([message, link.publish(message), time.monotonic()])

    def run(self, stop: threading.Event) -> None:
        store = Store(self.state)
        # The cursor may fall back after a power loss (never after a crash of the process):
        # then a message goes twice, never not at all. So no fsync for each one.
        store.db.execute("PRAGMA synchronous=NORMAL")
        try:
            self._run(store, stop)
        finally:
            store.close()

    def _run(self, store: Store, stop: threading.Event) -> None:
        try:
            broker = parse_url(self.config.url or "")
            link = Link(broker, self.config, self.profile, self.machine, self._up, self._down)
        except BadInput as exc:
            self._config_failed(store, exc.one_line())
            return
        except (ValueError, OSError, ssl.SSLError) as exc:  # paho's TLS set-up: bad files
            self._config_failed(store, f"TLS set-up: {exc}")
            return
        outbox = Outbox(store, self.machine)
        self.log("mqtt_start", broker=str(broker), machine=self.machine,
                 published=outbox.cursor)
        link.start()
        alarms_sent: bytes | None = None
        summary_sent: bytes | None = None
        version = -1
        # Published, not yet acknowledged, in publish order: [message, info, since]. Up to
        # WINDOW at a time (a backlog drains in round trips of WINDOW, not of one); the cursor
        # moves over the acknowledged front only, so a crash repeats, never skips.
        inflight: list[list[Any]] = []
        try:
            while not stop.is_set():
                self._sync_link_alarm(store, str(broker), link.up.is_set())
                if not link.up.wait(POLL):
                    alarms_sent = summary_sent = None  # retained: again after the reconnect
                    continue
                if self._was_up.is_set():  # a new connection: paho resends what is in flight
                    self._was_up.clear()
                    for entry in inflight:
                        entry[2] = time.monotonic()
                now_version = store.db.execute("PRAGMA data_version").fetchone()[0]
                changed = now_version != version
                if changed:
                    version = now_version
                    opened = outbox.open_alarms()
                    if opened != alarms_sent:
                        link.publish_retained(f"ncpost/{self.machine}/alarms", opened)
                        alarms_sent = opened
                    summary = outbox.summary(self.profile, self.config.page_url)
                    if summary != summary_sent:
                        link.publish_retained(f"ncpost/{self.machine}/summary", summary)
                        summary_sent = summary
                acked = []
                while inflight and link.delivered(inflight[0][1]):
                    acked.append(inflight.pop(0)[0])
                if acked:
                    outbox.done(*acked)
                if changed or acked:  # nothing new to send otherwise
                    self._fill(outbox, link, inflight)
                if inflight and time.monotonic() - inflight[0][2] > RESEND_AFTER:
                    for entry in inflight:  # no acknowledgement for long: send them again
                        entry[1:] = [link.publish(entry[0]), time.monotonic()]
                if not acked:
                    link.wait_change(POLL)
        finally:
            link.stop()

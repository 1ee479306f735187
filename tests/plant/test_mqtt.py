"""MQTT with a real Mosquitto and a real `ncpost serve`: broker down at start, down in the
middle, restarted, the service killed with SIGKILL: every decision arrives, in order."""

from __future__ import annotations

import json
import signal
from decimal import Decimal
from pathlib import Path

import pytest
from support.plant import Subscriber, broker_in, distinct, feed, plant_profile
from support.service import (
    Serve,
    alarm_list,
    history,
    record_text,
    wait_until,
    write_record,
)

from ncpost.errors import BadInput
from ncpost.plant.mqtt import Broker, parse_url


@pytest.mark.parametrize(("url", "broker"), [
    ("mqtt://127.0.0.1:1884", Broker("127.0.0.1", 1884, False)),
    ("mqtt://broker.plant", Broker("broker.plant", 1883, False)),
    ("mqtts://broker.plant", Broker("broker.plant", 8883, True)),
    (" mqtts://10.0.0.5:8884/ ", Broker("10.0.0.5", 8884, True)),
])
def test_parse_url(url, broker):
    assert parse_url(url) == broker


@pytest.mark.parametrize(("url", "why"), [
    ("http://broker:1883", "is not mqtt://HOST:PORT or mqtts://HOST:PORT"),
    ("mqtt//broker:1883", "is not mqtt://HOST:PORT or mqtts://HOST:PORT"),
    ("mqtt://broker:port", "the port is not a number"),
    ("mqtt://broker:70000", "the port is not a number"),
    ("mqtt://:1883", "is not mqtt://HOST:PORT (no path"),
    ("mqtt://user:pw@broker:1883", "give username/password as their own keys"),
    ("mqtt://broker:1883/topic", "no path"),
])
def test_bad_urls_are_named(url, why):
    with pytest.raises(BadInput, match="key 'mqtt.url'") as caught:
        parse_url(url)
    assert why in str(caught.value)


def decisions_on(sub: Subscriber, machine: str = "g1") -> list[dict]:
    return [m.json for m in distinct(sub.on(f"ncpost/{machine}/main/decision"))]


def expected_messages(state: Path, machine: str = "g1") -> list[dict]:
    """The history objects plus what the message adds; ids are 1.. as the store numbers them."""
    return [{**h, "machine": machine, "feature": "main", "id": n}
            for n, h in enumerate(history(state), start=1)]


def alarms(state: Path, *flags: str) -> list[dict]:
    return alarm_list(state, show_all="--all" in flags)


@pytest.mark.slow
def test_broker_down_at_start_and_in_the_middle_nothing_lost(tmp_path):
    broker = broker_in(tmp_path / "broker")
    broker.start()
    sub = Subscriber(broker.port)  # its session (and subscription) outlives the restarts
    assert sub.subscribed.wait(5)
    broker.stop()
    profile = plant_profile(tmp_path, broker.url)
    state = tmp_path / "state"
    try:
        with Serve(profile) as serve:
            # down at start: one line, an alarm, and the loop compensates anyway
            wait_until(lambda: serve.events("mqtt_down"), what="the mqtt_down line")
            feed(tmp_path, range(1, 6))
            (down,) = serve.events("mqtt_down")
            assert "cannot connect" in down["detail"] and down["broker"] == broker.url
            assert [a["kind"] for a in alarms(state)] == ["plant_link"]
            broker.start()
            wait_until(lambda: len(decisions_on(sub)) == 5, timeout=20, what="the backlog")
            # the publisher logs mqtt_up on its own next turn: it may come after the backlog
            wait_until(lambda: serve.events("mqtt_up"), what="the mqtt_up line")
            feed(tmp_path, range(6, 11))
            wait_until(lambda: len(decisions_on(sub)) == 10, what="live messages")
            broker.stop()  # down in the middle
            feed(tmp_path, range(11, 16))
            broker.start()
            wait_until(lambda: len(decisions_on(sub)) == 15, timeout=20, what="after restart")
            assert serve.stop() == 0
        wait_until(lambda: [m.payload for m in sub.on("ncpost/g1/status")][-1:] == [b"offline"],
                   what="offline on a clean stop")
        assert decisions_on(sub) == expected_messages(state)
        assert [h["program"] for h in history(state)] == ["O1234.nc"] * 15
        # each episode of the link down was one alarm, raised and cleared, and published
        link = [a for a in alarms(state, "--all") if a["kind"] == "plant_link"]
        assert len(link) == 2 and all(a["cleared_at"] for a in link)
        published = [m.json for m in distinct(sub.on("ncpost/g1/alarm"))]
        assert [(a["id"], a["kind"]) for a in published] == [(a["id"], "plant_link")
                                                             for a in link]
        # the retained summary the plant page reads: the whole state, not only what it saw
        summary = sub.on("ncpost/g1/summary")[-1].json
        hist = [h for h in history(state) if h["action"] != "remeasure"]
        good = [abs(Decimal("9.435") - Decimal(repr(h["measured"]))) < Decimal("0.005")
                for h in hist]
        main = summary["features"]["main"]
        assert (main["parts"], main["in_tolerance"], main["last_part"]) == (15, sum(good), 15)
        assert main["recent"] == [[h["part"], h["measured"], ok] for h, ok in
                                  zip(hist, good, strict=True)]
        assert main["offset_next"] == hist[-1]["offset_next"] and summary["law"] == "smtilc"
        statuses = [m.payload for m in sub.on("ncpost/g1/status")]
        assert b"online" in statuses and statuses[-1] == b"offline"
    finally:
        sub.close()
        broker.stop()


@pytest.mark.slow
def test_serve_killed_mid_stream_loses_nothing(tmp_path):
    broker = broker_in(tmp_path / "broker").start()
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(5)
    profile = plant_profile(tmp_path, broker.url)
    state = tmp_path / "state"
    try:
        serve = Serve(profile).start()
        for k in range(1, 41):  # a stream: records faster than one per decision
            write_record(tmp_path / "inbox", f"{k:06d}.json", record_text(k, "9.4372"))
            if k == 12:
                wait_until(lambda: len(decisions_on(sub)) >= 3, what="the stream")
                serve.stop(signal.SIGKILL)
        # the will: the broker says offline for the killed service
        wait_until(lambda: sub.on("ncpost/g1/status")[-1:] and
                   sub.on("ncpost/g1/status")[-1].payload == b"offline", what="last will")
        with Serve(profile) as again:
            wait_until(lambda: len(history(state)) == 40 and
                       len(decisions_on(sub)) == 40, timeout=30, what="everything")
            assert again.stop() == 0
        got = decisions_on(sub)
        assert got == expected_messages(state)  # complete, in order, duplicates identical
        assert [m["part"] for m in got] == list(range(1, 41))
    finally:
        sub.close()
        broker.stop()


@pytest.mark.slow
@pytest.mark.parametrize("problem", ["bad_url", "bad_password"])
def test_a_bad_url_or_password_alarms_and_the_loop_goes_on(tmp_path, problem):
    broker = broker_in(tmp_path / "broker", users={"ncpost": "right"}).start()
    try:
        if problem == "bad_url":
            profile = plant_profile(tmp_path, f"mqtt//127.0.0.1:{broker.port}")
            why = "is not mqtt://HOST:PORT"
        else:
            profile = plant_profile(tmp_path, broker.url, username="ncpost", password="wrong")
            why = "the broker refused the connection: Not authorized"
        with Serve(profile) as serve:
            wait_until(lambda: serve.events("mqtt_down"), what="the mqtt_down line")
            feed(tmp_path, range(1, 4))
            (down,) = serve.events("mqtt_down")
            assert why in down["detail"]
            (alarm,) = alarms(tmp_path / "state")
            assert alarm["kind"] == "plant_link" and why in alarm["message"]
            assert not alarm["stops_compensation"]
            assert serve.stop() == 0
        assert [h["part"] for h in history(tmp_path / "state")] == [1, 2, 3]
    finally:
        broker.stop()


@pytest.mark.slow
def test_username_and_password_from_a_file(tmp_path):
    broker = broker_in(tmp_path / "broker", users={"ncpost": "s3cret", "mes": "x"}).start()
    sub = Subscriber(broker.port, auth=("mes", "x"))
    assert sub.subscribed.wait(5)
    (tmp_path / "mqtt-password").write_text("s3cret\n")
    profile = plant_profile(tmp_path, broker.url, username="ncpost",
                            password_file="mqtt-password")
    try:
        with Serve(profile) as serve:
            feed(tmp_path, range(1, 3))
            wait_until(lambda: len(decisions_on(sub)) == 2, what="two decisions")
            wait_until(lambda: serve.events("mqtt_up"), what="the mqtt_up line")  # its own turn
            assert not serve.events("mqtt_down")
            assert serve.stop() == 0
    finally:
        sub.close()
        broker.stop()


@pytest.mark.slow
def test_the_retained_summary_has_one_entry_per_feature(tmp_path):
    """A stepped shaft (od1 smtilc, od2 robust, od3 ewma) through `ncpost serve` and the real
    Mosquitto: the plant page's retained summary has each feature, in the profile's order, with
    its own law, size, tolerance, parts, last part, offset and recent readings, as the store."""
    from support.features import record, shaft_profile

    broker = broker_in(tmp_path / "broker").start()
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(5)
    profile = shaft_profile(tmp_path)
    with profile.open("a") as out:
        out.write(f'\n[mqtt]\nurl = "{broker.url}"\nmachine = "shaft-1"\n')
    sizes = {"od1": Decimal("20.0021"), "od2": Decimal("24.9968"), "od3": Decimal("30.0049")}
    parts = 6
    try:
        with Serve(profile) as serve:
            for part in range(1, parts + 1):
                for name, size in sizes.items():
                    if (name, part) == ("od3", parts):
                        continue  # od3's last reading not in yet: its own last part
                    write_record(tmp_path / "inbox", f"{part:06d}-{name}.json",
                                 record(part, name, size + Decimal("0.0003") * part))
                wait_until(lambda: not list((tmp_path / "inbox").glob("*.json")),
                           what=f"part {part} decided")
            wait_until(lambda: any(m.json["features"].get("od2", {}).get("last_part") == parts
                                   for m in sub.on("ncpost/shaft-1/summary")),
                       timeout=20, what="the summary of the last part")
            assert serve.stop() == 0
        summary = sub.on("ncpost/shaft-1/summary")[-1].json
        hist = history(tmp_path / "state")
    finally:
        sub.close()
        broker.stop()
    assert list(summary["features"]) == ["od1", "od2", "od3"]
    assert summary["law"] == "per feature" and summary["desired"] == 20.0
    for name, law, desired, tolerance in [("od1", "smtilc", 20.0, 0.005),
                                          ("od2", "robust", 25.0, 0.005),
                                          ("od3", "ewma", 30.0, 0.008)]:
        mine = [h for h in hist if h["feature"] == name and h["action"] != "remeasure"]
        entry = summary["features"][name]
        assert (entry["law"], entry["desired"], entry["tolerance"]) == (law, desired, tolerance)
        assert entry["parts"] == len(mine) == (parts - 1 if name == "od3" else parts)
        assert entry["last_part"] == mine[-1]["part"]
        assert entry["offset_next"] == mine[-1]["offset_next"]
        assert entry["measured"] == mine[-1]["measured"]
        assert [r[:2] for r in entry["recent"]] == [[h["part"], h["measured"]] for h in mine]


def test_every_input_of_a_counted_alarm_is_an_alarm_message(tmp_path):
    """A run of bad records is one alarm that counts them; the alarm topic has a message for
    each (count 1, 2, 3 with that input's text), in order, the same bytes when read again,
    and another alarm's in between where it came."""
    from ncpost.loop.alarms import raise_alarm
    from ncpost.loop.store import NewAlarm, Store
    from ncpost.plant.mqtt import Outbox

    inputs = [NewAlarm("bad_record", "a.json: not valid JSON"),
              NewAlarm("bad_record", "b.json: key 'part': missing key"),
              NewAlarm("jobs_unwritable", "jobs: full", part=4),
              NewAlarm("bad_record", "c.json: key 'unit': missing key", part=5)]
    with Store(tmp_path) as store:
        for alarm in inputs:
            with store.transaction():
                raise_alarm(store, alarm)
        outbox = Outbox(store, "g1")
        sent, after = [], None
        while (message := outbox.next("alarm", after)) is not None:
            sent.append(message)
            after = message.row_id
        again = [outbox.next("alarm", m.row_id - 1) for m in sent]
    bodies = [json.loads(m.payload) for m in sent]
    assert [(b["id"], b["kind"], b["count"], b["part"]) for b in bodies] == [
        (1, "bad_record", 1, None), (1, "bad_record", 2, None), (2, "jobs_unwritable", 1, 4),
        (1, "bad_record", 3, 5)]
    assert bodies[0]["message"] == "a.json: not valid JSON"
    assert bodies[1]["message"].endswith(": b.json: key 'part': missing key")
    assert bodies[3]["message"].startswith("the latest of 3 since ")
    assert {m.topic for m in sent} == {"ncpost/g1/alarm"}
    assert [m.payload for m in again] == [m.payload for m in sent]


def test_an_older_states_published_alarms_are_not_sent_again(tmp_path):
    """A state of schema 5 whose alarms the broker already had (the cursor at alarm 2): after
    the migration the cursor still points past them, and a new input is the next message."""
    import sqlite3

    from ncpost.loop.alarms import raise_alarm
    from ncpost.loop.store import DB_NAME, MIGRATIONS, NewAlarm, Store
    from ncpost.plant.mqtt import CURSOR_KEY, Outbox

    db = sqlite3.connect(tmp_path / DB_NAME)
    for step in MIGRATIONS[:5]:
        db.executescript(step)
    db.executescript(
        "INSERT INTO alarms(id, kind, message, stops, raised_at, times) VALUES"
        " (1, 'bad_record', 'the latest of 2 since t: b.json', 0, 't', 2),"
        " (2, 'plant_link', 'MQTT down', 0, 't2', 1);"
        f" INSERT INTO meta VALUES('{CURSOR_KEY}', '{{\"alarm\": 2, \"decision\": 0}}');"
        " PRAGMA user_version=5;")
    db.close()
    with Store(tmp_path) as store:
        outbox = Outbox(store, "g1")
        assert outbox.next("alarm") is None
        with store.transaction():
            raise_alarm(store, NewAlarm("bad_record", "c.json: not valid JSON"))
        body = json.loads(outbox.next("alarm").payload)
    assert (body["id"], body["count"]) == (1, 3)
    assert body["message"].endswith(": c.json: not valid JSON")


@pytest.mark.slow
def test_bad_records_in_a_row_each_reach_the_alarm_topic(tmp_path):
    """Through `ncpost serve` and the real Mosquitto: three bad records, one alarm counting
    them, three messages on ncpost/<machine>/alarm, the last naming the third file."""
    broker = broker_in(tmp_path / "broker").start()
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(5)
    profile = plant_profile(tmp_path, broker.url)
    try:
        with Serve(profile) as serve:
            for name in ("a", "b", "c"):
                path = write_record(tmp_path / "inbox", f"{name}.json", f"{{not json {name}")
                wait_until(lambda p=path: not p.exists(), what=f"{name}.json taken")
            wait_until(lambda: len(distinct(sub.on("ncpost/g1/alarm"))) == 3,
                       timeout=20, what="three alarm messages")
            assert serve.stop() == 0
        got = [m.json for m in distinct(sub.on("ncpost/g1/alarm"))]
        (alarm,) = alarms(tmp_path / "state")
    finally:
        sub.close()
        broker.stop()
    assert [(m["id"], m["kind"], m["count"]) for m in got] == [
        (alarm["id"], "bad_record", n) for n in (1, 2, 3)]
    assert got[0]["message"].startswith("a.json") and "c.json" in got[2]["message"]
    assert got[2]["message"] == alarm["message"] and alarm["count"] == 3

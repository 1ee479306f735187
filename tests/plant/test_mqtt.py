"""MQTT with a real Mosquitto and a real `ncpost serve`: broker down at start, down in the
middle, restarted, the service killed with SIGKILL: every decision arrives, in order."""

from __future__ import annotations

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

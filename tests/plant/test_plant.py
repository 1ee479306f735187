"""`ncpost plant`: the fleet from the broker's retained messages, and the page in a real
Chromium with three real `ncpost serve` on a real Mosquitto: one online, one holding, one
killed (offline by its last will)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
from support.plant import broker_in, feed, plant_profile
from support.service import Serve, history, wait_until

from ncpost.plant.mosquitto import free_port
from ncpost.plant.page import Fleet, machine_view

SUMMARY = {"law": "smtilc", "unit": "mm", "desired": 9.435, "tolerance": 0.005,
           "page": None, "holding": False,
           "features": {"main": {"parts": 4, "in_tolerance": 3, "last_part": 4,
                                 "offset_next": 0.0012, "recent": []}}}
HOLDING = {"id": 3, "kind": "out_of_tolerance", "part": 4, "message": "m", "holding": True}
OPEN = {"id": 2, "kind": "implausible", "part": 2, "message": "m", "holding": False}
CLEARED = {**OPEN, "cleared": True}  # its condition went away, not acknowledged yet


@pytest.mark.parametrize(("status", "alarms", "state"), [
    ("online", [], "online"),
    ("online", [OPEN], "alarm"),
    ("online", [CLEARED], "online"),
    ("online", [CLEARED, {**HOLDING, "cleared": True}], "holding"),
    ("online", [OPEN, HOLDING], "holding"),
    ("offline", [HOLDING], "offline"),  # its last will: whatever it said before
    (None, [], "offline"),  # a summary, but never a status: not known to be up
])
def test_the_state_of_a_machine(status, alarms, state):
    view = machine_view("g1", status, SUMMARY, alarms)
    assert view["state"] == state
    (main,) = view["features"]
    assert (main["last_part"], main["rate"], main["offset"]) == (4, 0.75, 0.0012)


def test_the_fleet_takes_only_its_own_messages():
    fleet = Fleet()
    assert fleet.take("ncpost/g1/status", b"online")
    assert fleet.take("ncpost/g1/summary", json.dumps(SUMMARY).encode())
    assert fleet.take("ncpost/g1/alarms", json.dumps({"alarms": [OPEN]}).encode())
    for topic, payload in [("other/g1/status", b"online"), ("ncpost/g1/summary", b"{nope"),
                           ("ncpost/g1/main/decision", b"{}"), ("ncpost/g1/summary", b"[1]"),
                           ("ncpost/g2/status", b"\xff")]:
        assert not fleet.take(topic, payload), topic
    snap = fleet.snapshot()
    assert [m["machine"] for m in snap["machines"]] == ["g1"]
    assert snap["counts"] == {"online": 0, "holding": 0, "alarm": 1, "offline": 0}
    assert fleet.version == 3


def fleet_json(url: str) -> dict:
    with urllib.request.urlopen(url + "api/fleet", timeout=5) as answer:
        return json.loads(answer.read())


@pytest.mark.slow
def test_the_plant_page_in_chromium(tmp_path, chromium):
    from playwright.sync_api import expect

    broker = broker_in(tmp_path / "broker").start()
    roots = {name: tmp_path / name for name in ("g1", "g2", "g3")}
    profiles = {
        "g1": plant_profile(roots["g1"], broker.url, "g1", page_url="http://g1.example:8080/"),
        "g2": plant_profile(roots["g2"], broker.url, "g2"),
        "g3": plant_profile(roots["g3"], broker.url, "g3"),
    }
    serves = {name: Serve(path).start() for name, path in profiles.items()}
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    plant = subprocess.Popen([sys.executable, "-m", "ncpost", "plant", "--mqtt", broker.url,
                              "--http", f"127.0.0.1:{port}"], stderr=subprocess.PIPE,
                             text=True)
    try:
        feed(roots["g1"], range(1, 9))
        feed(roots["g2"], range(1, 5), sizes=("9.4410",))  # out of tolerance, 4 in a row
        feed(roots["g3"], range(1, 4))
        serves["g3"].stop(signal.SIGKILL)
        assert plant.stderr is not None
        assert plant.stderr.readline().startswith(f"plant page: {url} (broker {broker.url})")

        def states() -> dict[str, str]:
            return {m["machine"]: m["state"] for m in fleet_json(url)["machines"]}

        want = {"g1": "online", "g2": "holding", "g3": "offline"}
        wait_until(lambda: states() == want, timeout=15, what="the fleet's states")
        with chromium() as browser:
            page = browser.new_page()
            page.goto(url)
            cards = page.locator("section.machine")
            expect(cards).to_have_count(3, timeout=10_000)
            shown = {cards.nth(i).locator(".machine-name").inner_text():
                     cards.nth(i).locator(".state").inner_text() for i in range(3)}
            assert shown == want
            g1 = page.locator("section.machine[data-machine=g1]")
            assert g1.locator("a").get_attribute("href") == "http://g1.example:8080/"
            hist = [h for h in history(roots["g1"] / "state") if h["action"] != "remeasure"]
            row = g1.locator("tr[data-feature=main]")
            assert row.locator(".part").inner_text() == "8"
            assert row.locator(".offset").inner_text() == f"{hist[-1]['offset_next']:.4f} mm"
            # SIZES cycles 4 readings, one of them out of tolerance: parts 1-8 -> 6 of 8 in
            assert row.locator(".rate").inner_text() == "75.0%"
            points = row.locator("polyline.trace").get_attribute("points").split()
            assert len(points) == 8
            assert row.locator("circle.out").count() == 2
            assert page.locator("#counts span").all_inner_texts() == [
                "1 online", "1 holding", "0 alarm", "1 offline"]
            g2 = page.locator("section.machine[data-machine=g2]")
            assert "out_of_tolerance (holding)" in g2.locator(".machine-alarms").inner_text()
            # live: g1 grinds on, the page follows without a reload
            feed(roots["g1"], range(9, 11))
            expect(row.locator(".part")).to_have_text("10", timeout=10_000)
            shot = tmp_path / "plant-page.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 10_000
            keep = os.environ.get("NCPOST_SCREENSHOTS")
            if keep:
                shutil.copy(shot, Path(keep) / "plant-page.png")
            # the page's policy lets nothing in from elsewhere
            answer = urllib.request.urlopen(url, timeout=5)
            assert "default-src 'self'" in answer.headers["content-security-policy"]
    finally:
        plant.send_signal(signal.SIGTERM)
        try:
            plant.wait(10)
        finally:
            for serve in serves.values():
                if serve.proc is not None and serve.proc.poll() is None:
                    serve.kill()
            broker.stop()


WRONG = {  # values of another type than the field's, per the field's type
    "text": [1, [1], {"a": 1}, True], "number": ["x", [1], True, float("nan"), float("inf")],
    "whole": [1.5, "x", True, [1]], "flag": ["x", 1, [True]]}


def _malformed() -> list[tuple[str, bytes]]:
    """Summaries and alarm lists of the wrong shape, field by field: what anyone publishing
    under ncpost/# may send."""
    top = {"law": "text", "page": "text", "unit": "text", "desired": "number",
           "tolerance": "number", "holding": "flag", "open_alarms": "whole"}
    feature = {"last_part": "whole", "parts": "whole", "in_tolerance": "whole",
               "offset_next": "number", "measured": "number", "action": "text", "law": "text",
               "desired": "number", "tolerance": "number"}
    alarm = {"kind": "text", "part": "whole", "message": "text", "holding": "flag",
             "cleared": "flag"}
    main = SUMMARY["features"]["main"]
    found = [("summary", {**SUMMARY, key: v}) for key, t in top.items() for v in WRONG[t]]
    found += [("summary", {**SUMMARY, "features": {"main": {**main, key: v}}})
              for key, t in feature.items() for v in WRONG[t]]
    found += [("summary", {**SUMMARY, "features": f}) for f in ("x", [1], {"main": "x"})]
    found += [("summary", {**SUMMARY, "features": {"main": {**main, "recent": r}}})
              for r in ("x", [[1, "a", True]], [[1, 9.4]], [["1", 9.4, True]],
                        [[1, float("nan"), True]], [[1, 9.4, None]], ["x"])]
    found += [("summary", {**SUMMARY, "page": "javascript:alert(1)"})]
    found += [("alarms", {"alarms": [{**OPEN, key: v}]}) for key, t in alarm.items()
              for v in WRONG[t]]
    found += [("alarms", {"alarms": "x"}), ("alarms", {"alarms": ["x"]})]
    encoded = [(kind, json.dumps(value).encode()) for kind, value in found]
    return [*encoded, ("summary", b"[" * 100_000 + b"]" * 100_000)]


@pytest.mark.parametrize(("kind", "payload"), _malformed(),
                         ids=[p[:60].decode(errors="replace") for _, p in _malformed()])
def test_a_malformed_retained_message_is_ignored_and_the_page_still_answers(kind, payload):
    """One machine's malformed summary or alarms (wrong types, NaN, nested 100 000 deep, a
    javascript: link) is ignored: the fleet keeps what it had, /api/fleet still answers
    (it was 500 for every machine: AttributeError, RecursionError)."""
    from starlette.responses import JSONResponse

    fleet = Fleet()
    assert fleet.take("ncpost/g1/status", b"online")
    assert fleet.take("ncpost/g1/summary", json.dumps(SUMMARY).encode())
    before = fleet.snapshot()
    assert not fleet.take(f"ncpost/g1/{kind}", payload)
    assert fleet.snapshot() == before
    JSONResponse(fleet.snapshot())  # serialisable (no NaN), as the endpoint sends it

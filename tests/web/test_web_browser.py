"""The operator page in a real Chromium, against `ncpost serve --http` (a real subprocess) fed
by the emulated gauge on a real pseudo-terminal: the chart follows each reading within a
second, an out-of-tolerance run is alarmed, acknowledged with the token (refused without it)
and resumed on the page, the page rides through a service restart, hostile text stays text.

NCPOST_SCREENSHOT=1 also writes the page's screenshot to docs/operator-page.png (README)."""

from __future__ import annotations

import io
import os
import queue
import shutil
import threading
import time
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from support.run import ROOT
from support.service import Serve, alarm_list, ncpost, wait_until, write_profile
from support.service import history as stored_history
from support.web import add_part, free_port, http, page_server

from ncpost.gauge.emulator import Emulator, Fault, Part
from ncpost.loop.store import NewAlarm, NewDecision, Reading, Store
from ncpost.profile import load_profile

HOSTILE = '<script>window.pwned=1</script><img src=x onerror="window.pwned=2">'
POINTS = "svg.control-chart circle.point"
SCREENSHOT = ROOT / "docs" / "operator-page.png"

pytestmark = pytest.mark.slow


def pixels(png: bytes) -> np.ndarray:
    """RGB 0..255 of a screenshot."""
    from matplotlib import image

    return (image.imread(io.BytesIO(png), format="png")[..., :3] * 255).round()


def share_of(rgb: np.ndarray, colour: tuple[int, int, int], tol: int = 6) -> float:
    return float(np.all(np.abs(rgb - np.array(colour)) <= tol, axis=-1).mean())


def centre_colour(page, selector: str) -> np.ndarray:
    box = page.locator(selector).bounding_box()
    clip = {"x": box["x"] + box["width"] / 2 - 1, "y": box["y"] + box["height"] / 2 - 1,
            "width": 2, "height": 2}
    return pixels(page.screenshot(clip=clip))[0, 0]


class Loop:
    """Gauge emulator (in this process, on a pty) + `ncpost serve --port PTY --http`."""

    def __init__(self, folder: Path) -> None:
        self.profile = write_profile(folder, service={"max_out_of_tolerance_in_row": 3},
                                     gauge={"mode": "free", "name": HOSTILE})
        self.state = folder / "state"
        self.values: queue.Queue[Part] = queue.Queue()
        self.emulator = Emulator(self.values, profile=load_profile(self.profile), interval=0.0)
        self.stop = threading.Event()
        port = self.emulator.open()
        self.thread = threading.Thread(target=self.emulator.run, args=(self.stop,), daemon=True)
        self.thread.start()
        self.http = f"127.0.0.1:{free_port()}"
        self.url = f"http://{self.http}/"
        self.serve = Serve(self.profile, "--port", port, "--http", self.http)

    def start(self) -> None:
        """The service, waited for longer than Serve does: on a loaded machine its start (the
        master's plan, the imports) can take more than 10 s."""
        self.serve.start(wait=False)
        wait_until(lambda: self.serve.events("start") or self.serve.proc.poll() is not None,
                   timeout=60, what="serve to start")
        assert self.serve.proc.poll() is None, self.serve.log_path.read_text()

    def close(self) -> None:
        if self.serve.proc is not None and self.serve.proc.poll() is None:
            self.serve.kill()
        self.stop.set()
        self.thread.join(5)
        self.emulator.close()

    def alarms(self) -> list[dict]:
        return alarm_list(self.state, show_all=True)


def send_and_time(page, loop: Loop, value: str, part: int) -> float:
    """Seconds from the gauge's line to the chart having a point for `part`, one more."""
    before = page.locator(POINTS).count()
    started = time.monotonic()
    loop.values.put(Part.of(Decimal(value)))
    page.wait_for_selector(f"{POINTS}[data-part='{part}']", timeout=10000)
    took = time.monotonic() - started
    assert page.locator(POINTS).count() == before + 1
    return took


def test_the_operator_page_live_with_the_service(tmp_path, chromium):
    loop = Loop(tmp_path / "shop")
    latencies: list[float] = []
    dialogs: list[str] = []
    try:
        loop.start()
        wait_until(lambda: loop.serve.events("web"), what="the page to start")
        assert loop.serve.events("web")[0]["url"] == loop.url
        with chromium() as browser:
            page = browser.new_page()
            page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            # a CSP violation or a missing file is a console error
            page.on("console", lambda m: m.type == "error" and errors.append(m.text))
            fetched: list[str] = []
            page.on("request", lambda r: fetched.append(r.url))
            page.goto(loop.url)
            page.wait_for_selector("body[data-link=live]")

            # --- every reading is a point within a second, and a row in the table
            good = ["9.4391", "9.4372", "9.4362", "9.4348", "9.4355", "9.4359", "9.4344"]
            for k, value in enumerate(good, start=1):
                latencies.append(send_and_time(page, loop, value, k))
                assert page.locator(f"{POINTS}[data-part='{k}']").count() == 1
                row = page.locator(".parts tbody tr").first
                assert row.get_attribute("data-part") == str(k)
                assert row.locator("td").nth(1).text_content() == f"{Decimal(value):.4f}"
            assert centre_colour(page, f"{POINTS}[data-part='7']").max() < 80  # a dark dot
            assert page.text_content(".loop") == "compensating"

            # --- hostile text from the gauge is shown as text, never run
            assert page.text_content(".gauge-name") == HOSTILE
            assert page.evaluate("window.pwned") is None and dialogs == []
            assert page.locator("script").count() == 1  # only the page's own module

            # --- a process event (the wheel dressed) is a line before the part it came before
            done = ncpost("event", "dress", "--inbox", str(loop.state.parent / "inbox"))
            assert done.returncode == 0, done.stderr
            event = page.wait_for_selector("svg.control-chart line.event", state="attached")
            assert event.get_attribute("data-part") == "8"
            assert page.text_content("svg.control-chart text.event") == "dress"

            # --- a rejected line (a fault record) is marked at its part
            loop.emulator.inject(Fault.FAULT)
            loop.values.put(Part.of(Decimal("9.4351")))  # spoiled: part 8 is rejected
            page.wait_for_selector("svg.control-chart path.rejected-mark[data-part='8']")
            page.wait_for_selector("#alarms tr.active >> text=fault")

            # --- three parts out of tolerance: an alarm that holds the loop
            for k, value in enumerate(["9.4432", "9.4441", "9.4447"], start=9):
                latencies.append(send_and_time(page, loop, value, k))
            alarm = page.locator("#alarms tr.active", has_text="out_of_tolerance")
            alarm.wait_for()
            assert alarm.locator("td").nth(2).text_content() == "11"  # its part
            assert "unacknowledged, holding the loop" in alarm.text_content()
            assert page.text_content(".loop") == "holding"
            assert centre_colour(page, f"{POINTS}[data-part='11']")[0] > 150  # red: out
            shot = page.screenshot(full_page=True)
            rgb = pixels(shot)
            assert share_of(rgb, (220, 239, 220)) > 0.01  # the tolerance band is drawn
            assert share_of(rgb, (198, 40, 40)) > 0.0005  # the red HOLDING badge and dots
            (tmp_path / "operator-page.png").write_bytes(shot)
            if os.environ.get("NCPOST_SCREENSHOT") == "1":
                shutil.copy(tmp_path / "operator-page.png", SCREENSHOT)

            # --- refused without the token: 401, nothing changed
            before = loop.alarms()
            alarm_id = next(a["id"] for a in before if a["kind"] == "out_of_tolerance")
            for headers in ({}, {"Authorization": "Bearer nope"}):
                answer = http(f"{loop.url}api/alarms/{alarm_id}/ack", method="POST",
                              body={"by": "x", "cause": "y", "action": "z"}, headers=headers)
                assert answer.status == 401
            assert http(f"{loop.url}api/resume", method="POST", body={"by": "x"}).status == 401
            alarm.locator("button.ack").click()
            assert page.is_visible("#ack-token-row")  # asked for, the first time
            page.fill("#ack-who", "anna")
            page.fill("#ack-token", "not-the-token")
            page.select_option("#ack-cause", "gauge dirty")
            page.select_option("#ack-action", "__other__")
            page.fill("#ack-action-text", "cleaned the <probe>")
            page.click("#ack-submit")
            page.wait_for_selector("#ack-error >> text=token refused (401)")
            assert loop.alarms() == before

            # --- acknowledged with the token
            token = (loop.state / "web-token").read_text().strip()
            page.fill("#ack-token", token)
            page.click("#ack-submit")
            page.wait_for_selector("#ack-dialog", state="hidden")
            acked = page.locator(f"#alarms tr[data-alarm-id='{alarm_id}'][data-acked=yes]")
            acked.wait_for()
            assert acked.locator("td").first.text_content() == "acknowledged, holding the loop"
            assert "by anna; cause: gauge dirty; action: cleaned the <probe>" in \
                acked.text_content()
            stored = next(a for a in loop.alarms() if a["id"] == alarm_id)
            assert (stored["acked_by"], stored["ack_cause"], stored["ack_action"],
                    stored["resumed_at"]) == ("anna", "gauge dirty", "cleaned the <probe>", None)

            # a part while held: decided, not learned from, marked
            latencies.append(send_and_time(page, loop, "9.4446", 12))
            assert "held" in page.get_attribute(f"{POINTS}[data-part='12']", "class")

            # --- resumed on the page (the token is not asked again)
            page.click("button.resume")
            assert not page.is_visible("#ack-token-row")
            page.click("#ack-submit")
            page.wait_for_selector(".loop >> text=compensating")
            stored = next(a for a in loop.alarms() if a["id"] == alarm_id)
            assert stored["resumed_by"] == "anna"
            latencies.append(send_and_time(page, loop, "9.4440", 13))
            history = stored_history(loop.state)
            assert history[-1]["part"] == 13 and history[-1]["action"] in ("compensate",
                                                                             "limit")

            # --- the service restarts: the page reconnects by itself, no reload
            page.evaluate("window.sameDocument = true")
            assert loop.serve.stop() == 0
            page.wait_for_selector("body[data-link=reconnecting]")
            loop.start()
            page.wait_for_selector("body[data-link=live]", timeout=15000)
            latencies.append(send_and_time(page, loop, "9.4352", 14))
            assert page.evaluate("window.sameDocument") is True
            assert page.locator(POINTS).count() == 13  # 14 parts, part 8 rejected
            # the console errors: the refused token (401) and the restart; nothing from elsewhere
            assert [e for e in errors if "401" not in e and "CONNECTION_REFUSED" not in e] == []
            assert dialogs == []
            assert fetched and all(url.startswith(loop.url) for url in fetched), fetched
        assert loop.serve.events("web_error", all_runs=True) == []
    finally:
        loop.close()
    print(f"reading -> point on the page: {', '.join(f'{s:.3f}' for s in latencies)} s")
    assert max(latencies) < 1.0, latencies


def test_re_measured_and_rejected_readings_are_marked(tmp_path, chromium):
    """Drawn from a stored state: the first reading of a re-measured part (orange cross),
    a rejected reading (red cross), a decision taken while held (a ring)."""
    state = tmp_path / "state"
    with Store(state) as store:
        add_part(store, 1, "9.4361")
        with store.transaction():
            rid = store.add_reading(Reading("2.json", "sha-2a", 2, Decimal("9.4431"),
                                            "remeasure", gauge="G"))
            base = dict(part=2, error=0.0, applied=0.0, compensation_next=0.0,
                        offset_next=Decimal(0), reason="far from the prediction",
                        law_state={"law": "robust"}, in_force=0.0, oot_run=0)
            store.add_decision(rid, NewDecision(final=False, measured=9.4431, action="remeasure",
                                                drop_status="none", **base))
            rid = store.add_reading(Reading("2b.json", "sha-2b", 2, Decimal("9.4352"),
                                            "applied", gauge="G"))
            store.add_decision(rid, NewDecision(final=True, measured=9.4352, action="hold",
                                                drop_status="held", **base))
            store.add_reading(Reading("3.json", "sha-3", 3, Decimal("9.4318"), "rejected",
                                      "implausible: too far", gauge="G"))
            store.add_alarm(NewAlarm("implausible", HOSTILE, 3))
        add_part(store, 4, "9.4349")
    with page_server(state) as (url, _), chromium() as browser:
        page = browser.new_page()
        page.goto(url)
        page.wait_for_selector(f"{POINTS}[data-part='4']")
        assert page.locator(POINTS).count() == 3  # part 3 has no decision
        again = "svg.control-chart path.remeasured-mark[data-part='2']"
        rejected = "svg.control-chart path.rejected-mark[data-part='3']"
        assert "held" in page.get_attribute(f"{POINTS}[data-part='2']", "class")
        # the crosses sit at their readings: the re-measured one higher than the rejected one
        assert page.locator(again).bounding_box()["y"] < page.locator(rejected).bounding_box()["y"]
        assert page.text_content(f"{again} title") == ("part 2: first reading 9.4431, "
                                                       "measured again")
        assert page.text_content(f"{rejected} title") == "part 3: rejected: implausible: too far"
        # the hostile alarm message is text in its cell
        cell = page.locator("#alarms tr.active td").nth(3)
        assert cell.text_content() == HOSTILE and page.evaluate("window.pwned") is None
        assert page.text_content(".law") == "smtilc"  # the newest decision's law state


SHAFT = {"od1": ("20.0000", "smtilc"), "od2": ("25.0000", "robust"), "od3": ("30.0000", "ewma")}


def shaft_state(root: Path, parts: int) -> Path:
    """A real three-feature state (the stepped shaft), made by the service in this process: each
    diameter off its own way, a dressing of the machine before the last part, od3's gauge
    reading one part far off (rejected)."""
    from support.features import record, shaft_profile
    from support.service import start_intake, write_record

    from ncpost.process_events import EventKind, ProcessEvent, write_event

    profile = shaft_profile(root)
    intake = start_intake(root)
    try:
        for part in range(1, parts + 1):
            if part == parts:
                write_event(root / "inbox", ProcessEvent(
                    EventKind.DRESS, datetime(2026, 12, 15, 9, 0, 0, tzinfo=UTC), part))
            for n, name in enumerate(SHAFT, start=1):
                size = Decimal(SHAFT[name][0]) + Decimal("0.0011") * n + Decimal("0.0002") * part
                if (name, part) == ("od3", 4):
                    size += Decimal("0.9")  # implausible: rejected, a red cross
                write_record(root / "inbox", f"{part:06d}-{name}.json", record(part, name, size))
            intake.run()
    finally:
        intake.close()
    with Store(root / "state", create=False) as store, store.transaction():
        store.add_alarm(NewAlarm("out_of_tolerance", "od2: 3 parts in a row out of tolerance",
                                 parts, stops=True, feature="od2"))
    return profile


def test_three_features_each_with_its_own_chart_and_figures(tmp_path, chromium):
    """The stepped shaft in Chromium: a section per feature, in the profile's order, each with
    its own chart (its points, its desired size, its rejected reading, the dressing), its own
    figures (law, offset, compensation, holding or not) and its own last parts, as the store
    has them."""
    parts = 8
    profile = load_profile(shaft_state(tmp_path, parts))
    state = tmp_path / "state"
    with Store(state, create=False) as store:
        latest = {name: store.latest_decision(final=True, feature=name) for name in SHAFT}
        decided = {name: [d.part for d in store.final_decisions(feature=name)]
                   for name in SHAFT}
    assert decided["od3"] == [p for p in range(1, parts + 1) if p != 4]
    with page_server(state, profile) as (url, _), chromium() as browser:
        page = browser.new_page()
        page.goto(url)
        for name in SHAFT:
            page.wait_for_selector(f"section[data-feature='{name}'] {POINTS}[data-part='{parts}']")
        sections = page.locator("section.feature")
        assert [sections.nth(i).get_attribute("data-feature") for i in range(3)] == list(SHAFT)
        for name, (desired, law) in SHAFT.items():
            root = f"section[data-feature='{name}']"
            section = page.locator(root)
            assert section.is_visible() and section.locator(".feature-name").text_content() == name
            chart = section.locator("svg.control-chart")
            assert chart.is_visible() and chart.bounding_box()["height"] > 200
            points = section.locator(POINTS)
            assert sorted(int(points.nth(i).get_attribute("data-part"))
                          for i in range(points.count())) == decided[name]
            last = latest[name]
            assert section.locator(f"{POINTS}[data-part='{parts}'] title").text_content() == (
                f"part {parts}: {last.measured:.4f} ({last.action})")
            assert f"desired {float(desired):g}" in chart.text_content()
            assert section.locator("dd.law").text_content() == law  # its own, not the newest's
            # od2's own alarm holds od2 only
            assert section.locator(".loop").text_content() == (
                "holding" if name == "od2" else "compensating")
            assert section.locator("dd.offset").text_content() == f"{last.offset_next} mm"
            assert section.locator("dd.compensation").text_content() == (
                f"{last.compensation_next:.4f} mm")
            row = section.locator(".parts tbody tr").first
            assert row.get_attribute("data-part") == str(parts)
            assert row.locator("td").nth(1).text_content() == f"{last.measured:.4f}"
            assert section.locator(".parts tbody tr").count() == len(decided[name])
            # the dressing of the machine is marked on every feature's chart, before the part
            assert chart.locator(f"line.event[data-part='{parts}']").count() == 1
            assert chart.locator("text.label.event").all_text_contents() == ["dress"]
            marks = section.locator("svg.control-chart path.rejected-mark")
            assert marks.count() == (1 if name == "od3" else 0)
        # the three charts are three: each its own points, not one feature's drawn thrice
        ys = {name: page.locator(f"section[data-feature='{name}'] {POINTS}[data-part='1']")
              .bounding_box()["y"] for name in SHAFT}
        assert len({round(y) for y in ys.values()}) == 3

"""The page's HTTP interface on a real socket: the same JSON as the command line, writes only
with the token, strict headers everywhere, server-sent events that resume where they stopped."""

from __future__ import annotations

import json
import stat
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.service import Serve, ncpost, record_text, wait_until, write_profile, write_record
from support.web import EventReader, add_part, free_port, http, make_state, page_server

from ncpost.loop.store import Store
from ncpost.profile import profile_from_dict
from ncpost.web.security import CSP, TOKEN_FILE, ensure_token


def token_of(state) -> str:
    return (state / TOKEN_FILE).read_text().strip()


@pytest.fixture(scope="module")
def unchanged_page(tmp_path_factory) -> Iterator[tuple[Path, str]]:
    """(state, url): one page on one stored state for the tests that only read it or are
    refused every write (a server's stop is 0.2 s of uvicorn's ticks; each test had its own).
    The refused writes assert that the state stays as it is."""
    state = make_state(tmp_path_factory.mktemp("unchanged"))
    with page_server(state) as (url, _):
        yield state, url


def test_history_and_alarms_are_byte_for_byte_the_command_line(cli, unchanged_page):
    state, url = unchanged_page
    history = http(url + "api/history")
    alarms = http(url + "api/alarms")
    assert history.status == 200 and history.headers["content-type"] == "application/json"
    assert history.body.decode() == cli("history", "--state", state, "--json").stdout
    assert alarms.body.decode() == cli("alarm", "list", "--state", state, "--all", "--json").stdout
    assert [a["kind"] for a in alarms.json()] == ["out_of_tolerance", "implausible"]


@pytest.mark.parametrize("authorization", [
    None, "", "Bearer", "Bearer wrong-token", "Basic {token}", "{token}", "Bearer {token}x",
    "Bearer {short}",
])
def test_writes_without_the_token_answer_401_and_change_nothing(unchanged_page, authorization):
    state, url = unchanged_page
    token = token_of(state)
    before = http(url + "api/alarms").body
    files = sorted(p.name for p in (state / "alarms").iterdir())
    headers = {} if authorization is None else {
        "Authorization": authorization.format(token=token, short=token[:-1])}
    body = {"by": "eve", "cause": "gauge dirty", "action": "gauge cleaned"}
    for path in ("api/alarms/1/ack", "api/alarms/2/ack", "api/resume"):
        answer = http(url + path, method="POST", body=body, headers=headers)
        assert answer.status == 401, path
        assert "token" in answer.json()["error"]
    assert http(url + "api/alarms").body == before
    assert sorted(p.name for p in (state / "alarms").iterdir()) == files
    with Store(state) as store:
        assert [a.acked_at for a in store.alarms()] == [None, None]
        assert [a.id for a in store.holding()] == [1]


def test_acknowledge_and_resume_with_the_token(tmp_path):
    state = make_state(tmp_path)
    with page_server(state) as (url, _):
        auth = {"Authorization": f"Bearer {token_of(state)}"}
        ack = {"by": "anna", "cause": "part chipped", "action": "part scrapped", "note": "edge"}
        for body, why in (({**ack, "cause": " "}, "cause is required"),
                          ({**ack, "extra": 1}, "unknown field 'extra'"),
                          ({**ack, "by": "a\nb"}, "no control characters"),
                          ({**ack, "note": "lone \udc80"}, "no control characters"),
                          ({**ack, "action": "x" * 201}, "at most 200")):
            answer = http(url + "api/alarms/2/ack", method="POST", body=body, headers=auth)
            assert (answer.status, why in answer.json()["error"]) == (400, True), answer.body
        assert http(url + "api/alarms/9/ack", method="POST", body=ack,
                    headers=auth).status == 404

        answer = http(url + "api/alarms/2/ack", method="POST", body=ack, headers=auth)
        assert answer.status == 200, answer.body
        done = answer.json()
        assert (done["acknowledged"]["id"], done["acknowledged"]["acked_by"],
                done["acknowledged"]["ack_cause"], done["acknowledged"]["ack_action"],
                done["holding"]) == (2, "anna", "part chipped", "part scrapped", [1])
        assert http(url + "api/alarms/2/ack", method="POST", body=ack,
                    headers=auth).status == 409
        assert [p.name for p in (state / "alarms").iterdir()] == [
            "alarm-000001-out_of_tolerance.json"]  # the acknowledged alarm's file went

        answer = http(url + "api/resume", method="POST", body={"by": "ben"}, headers=auth)
        assert answer.status == 200 and [a["id"] for a in answer.json()["released"]] == [1]
        assert list((state / "alarms").iterdir()) == []
        assert http(url + "api/resume", method="POST", body={"by": "ben"},
                    headers=auth).json() == {"released": []}
    with Store(state) as store:
        hold, info = store.alarms()
        assert store.holding() == []
    assert (info.acked_by, info.ack_cause, info.ack_action, info.note) == (
        "anna", "part chipped", "part scrapped", "edge")
    assert (hold.resumed_by, hold.acked_by) == ("ben", "ben")


def test_the_token_file_is_made_once_with_mode_0600(tmp_path):
    token = ensure_token(tmp_path)
    path = tmp_path / TOKEN_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(token) >= 40
    assert ensure_token(tmp_path) == token  # a restart keeps the operator's token
    path.chmod(0o644)  # restored from a backup with loose rights
    assert ensure_token(tmp_path) == token
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_every_response_carries_the_strict_headers(unchanged_page):
    _, url = unchanged_page
    answers = {path: http(url + path) for path in (
        "", "static/operator.js", "static/chart.js", "static/ncpost.css", "api/history",
        "api/alarms", "no/such/page")}
    answers["401"] = http(url + "api/resume", method="POST", body={})
    for path, answer in answers.items():
        assert answer.headers["content-security-policy"] == CSP, path
        assert answer.headers["x-content-type-options"] == "nosniff", path
        assert answer.headers["x-frame-options"] == "DENY", path
    assert "script-src 'self';" in CSP and "unsafe" not in CSP
    page = answers[""].body.decode()
    # no inline script or style, nothing from elsewhere
    assert "<script>" not in page and "style=" not in page and "http" not in page.lower()
    assert answers["static/operator.js"].headers["content-type"].startswith("text/javascript")
    assert "innerHTML" not in answers["static/operator.js"].body.decode()
    assert answers["no/such/page"].status == 404


def test_on_loopback_only_loopback_host_names_are_answered(unchanged_page):
    """A DNS-rebinding page would send its own host name: refused."""
    _, url = unchanged_page
    port = url.rsplit(":", 1)[1].strip("/")
    assert http(url + "api/history", headers={"Host": "evil.example"}).status == 400
    assert http(url + "api/history", headers={"Host": f"evil.example:{port}"}).status == 400
    assert http(url + "api/history", headers={"Host": f"localhost:{port}"}).status == 200


def test_events_bring_a_new_decision_within_a_second(tmp_path):
    state = make_state(tmp_path)
    with page_server(state) as (url, _), Store(state) as writer:
        stream = EventReader(url + "api/events")
        assert stream.next()[0] == "reset"
        event, _, points = stream.next()
        assert event == "points" and [p["part"] for p in points] == [1, 2]
        _, status = stream.until("status")
        assert status[0]["loop"] == "holding" and status[0]["last_part"] == 2
        first_id, alarms = stream.until("alarms")
        assert first_id == "2.2" and len(alarms) == 2

        started = time.monotonic()
        add_part(writer, 3, "9.4350")
        _, points = stream.until("points")
        took = time.monotonic() - started
        assert [(p["part"], p["measured"]) for p in points] == [(3, 9.435)]
        assert took < 1.0, took
        new_id, _ = stream.until("alarms")
        assert new_id == "3.3"
        stream.close()


def test_a_reconnect_gets_exactly_the_parts_it_missed(tmp_path):
    state = make_state(tmp_path)
    with page_server(state) as (url, _), Store(state) as writer:
        add_part(writer, 3, "9.4350")
        add_part(writer, 4, "9.4362")
        again = EventReader(url + "api/events", last_id="2.2")
        event, _, points = again.next()  # no reset: the page keeps what it has
        assert event == "points" and [p["part"] for p in points] == [3, 4]
        assert again.until("alarms")[0] == "4.4"
        again.close()
        # an id from another (newer) state folder: start over
        other = EventReader(url + "api/events", last_id="99.99")
        assert other.next()[0] == "reset"
        assert [p["part"] for p in other.next()[2]] == [1, 2, 3, 4]
        other.close()


@pytest.mark.slow
def test_the_service_runs_on_when_the_page_cannot_start(tmp_path):
    """A page error is logged, never fatal: the port is taken, the loop goes on."""
    import socket

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    profile = write_profile(tmp_path)
    try:
        with Serve(profile, "--http", f"127.0.0.1:{port}") as serve:
            write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4391"))
            wait_until(lambda: serve.events("drop"), what="a decision")
            (error,) = serve.events("web_error")
            assert f"127.0.0.1:{port}" in error["detail"] and "in use" in error["detail"]
            assert serve.stop() == 0
    finally:
        busy.close()


@pytest.mark.parametrize("bad", ["nohost:", "host:70000", "::1:80"])
def test_a_bad_http_address_is_bad_input(cli, tmp_path, bad):
    profile = write_profile(tmp_path)
    done = cli("serve", "--profile", str(profile), "--http", bad)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert "--http" in done.stderr and f"'{bad}'" in done.stderr


def test_the_profile_web_section_is_validated():
    web = profile_from_dict({"web": {"listen": "0.0.0.0:8080", "ack_causes": ["a", "b"]}}).web
    assert (web.listen, web.ack_causes) == ("0.0.0.0:8080", ("a", "b"))
    with pytest.raises(Exception, match="web.listen"):
        profile_from_dict({"web": {"listen": "[nope]:80"}})
    with pytest.raises(Exception, match="unknown key"):
        profile_from_dict({"web": {"colour": "red"}})
    assert json.dumps(profile_from_dict({}).web.ack_actions)  # a catalogue out of the box


@pytest.mark.slow
def test_a_second_service_with_a_port_says_why_it_cannot_run(tmp_path):
    """The listener thread is made before the service; when the service cannot start (its state
    folder locked), that reason is the one line, not a thread error that hid it."""
    profile = write_profile(tmp_path)
    with Serve(profile):
        done = ncpost("serve", "--profile", str(profile), "--port", "/dev/null", "--http",
                      "127.0.0.1:0")
    assert done.returncode == 1
    assert "another `ncpost serve` is running" in done.stderr, done.stderr


@pytest.mark.slow
def test_the_demo_shows_the_page_while_it_runs(tmp_path):
    """`ncpost demo --http`: the page and its data are there during the run, then gone."""
    import subprocess
    import sys

    port = free_port()
    demo = subprocess.Popen(
        [sys.executable, "-m", "ncpost", "demo", "--parts", "12", "--speed", "0.4", "--http",
         f"127.0.0.1:{port}", "--chart", str(tmp_path / "demo.png")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    url = f"http://127.0.0.1:{port}/"
    seen: list[int] = []
    try:
        def page_up() -> bool:
            try:
                return http(url).status == 200
            except OSError:
                return False

        wait_until(page_up, timeout=30, what="the demo's page")
        assert 'src="/static/operator.js"' in http(url).body.decode()
        # until the demo ends: its first program waits for the fresh master to settle (2 s)
        deadline = time.monotonic() + 90
        while demo.poll() is None and time.monotonic() < deadline:
            try:
                seen.append(len(http(url + "api/history").json()))
            except OSError:
                break
            time.sleep(0.1)
        out, _ = demo.communicate(timeout=60)
    finally:
        if demo.poll() is None:
            demo.kill()
    assert demo.returncode == 0, out
    assert f"operator page: {url}" in out
    assert len(set(seen)) > 2 and seen == sorted(seen)  # it grew while we looked


@pytest.mark.slow
def test_the_profile_can_ask_for_the_page(tmp_path):
    """`[web] listen` without `--http`; the page's JSON is the service's."""
    port = free_port()
    profile = write_profile(tmp_path)
    with profile.open("a") as out:
        out.write(f'[web]\nlisten = "127.0.0.1:{port}"\n')
    with Serve(profile) as serve:
        write_record(tmp_path / "inbox", "000001.json", record_text(1, "9.4391"))
        wait_until(lambda: serve.events("drop"), what="a decision")
        (web,) = serve.events("web")
        assert web["url"] == f"http://127.0.0.1:{port}/"
        assert web["token_file"] == str(tmp_path / "state" / TOKEN_FILE)
        assert [h["part"] for h in http(web["url"] + "api/history").json()] == [1]
        assert serve.stop() == 0


@pytest.mark.slow
def test_sigterm_while_the_service_is_still_starting_stops_it_cleanly(tmp_path):
    """The page starts first; a SIGTERM right after it (the service not made yet) is a clean
    stop, not an error."""
    import signal

    profile = write_profile(tmp_path)
    serve = Serve(profile, "--http", "127.0.0.1:0").start(wait=False)
    wait_until(lambda: serve.events("web") or serve.proc.poll() is not None, what="the page")
    assert serve.stop(signal.SIGTERM) == 0, serve.log_path.read_text()
    assert "Error" not in serve.log_path.read_text()


def test_the_page_gets_every_open_alarm_and_the_newest_closed_ones(tmp_path):
    from ncpost.loop.store import NewAlarm
    from ncpost.web.app import CLOSED_SHOWN

    state = make_state(tmp_path)  # alarm 1 holds, alarm 2 is open
    with Store(state) as store:
        with store.transaction():
            for k in range(CLOSED_SHOWN + 10):
                store.add_alarm(NewAlarm("fault", f"fault {k}", 3 + k))
        store.ack(list(range(3, CLOSED_SHOWN + 13)))
    with page_server(state) as (url, _):
        assert len(http(url + "api/alarms").json()) == CLOSED_SHOWN + 12
        stream = EventReader(url + "api/events")
        _, shown = stream.until("alarms")
        stream.close()
    ids = [a["id"] for a in shown]
    assert ids == [1, 2, *range(13, CLOSED_SHOWN + 13)]

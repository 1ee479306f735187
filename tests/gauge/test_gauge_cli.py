"""`ncpost gauge emulate` and `ncpost gauge listen` as the user runs them: two real processes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.pty import first_line, ncpost

SERIES = "part,dimension,gauge_error\n1,9.4362,0\n2,9.4371,0.002\n3,9.43,0\n4,12.0,0\n5,9.4355,0\n"


@pytest.mark.slow
@pytest.mark.parametrize("on_request", [False, True])
def test_emulate_in_one_process_listen_in_another(tmp_path: Path, on_request: bool) -> None:
    series = tmp_path / "series.csv"
    series.write_text(SERIES)
    inbox = tmp_path / "inbox"
    # request mode: the emulator creates the trigger file per part, as the machine does
    trigger = ["--trigger-file", str(tmp_path / "part-ready")] if on_request else []
    emulate = ncpost("gauge", "emulate", "--series", str(series), "--interval", "0.05",
                     *(["--on-request", *trigger] if on_request else []), stdout=subprocess.PIPE,
                     stderr=(tmp_path / "emulate.log").open("wb"))
    listen = None
    try:
        port = first_line(emulate)  # printed before it waits for a reader
        assert port.startswith("/dev/pts/")
        time.sleep(0.3)  # the emulator waits; nothing may be lost meanwhile
        listen = ncpost("gauge", "listen", "--port", port, "--inbox", str(inbox),
                        "--mode", "request" if on_request else "free", *trigger,
                        stderr=(tmp_path / "listen.log").open("wb"))
        assert emulate.wait(30) == 0  # it ends once its reader has every line
        deadline = time.monotonic() + 10
        while len(list(inbox.glob("*.json"))) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        listen.send_signal(signal.SIGTERM)
        assert listen.wait(10) == 0
    finally:
        for proc in (emulate, listen):
            if proc is not None and proc.poll() is None:
                proc.kill()
    found = [json.loads(p.read_text()) for p in sorted(inbox.glob("*.json"))]
    assert [(r["part"], r["dimension"], r["raw"]) for r in found] == [
        (1, 9.4362, "+    9.4362  =A"), (2, 9.4391, "+    9.4391  =A"),
        (3, 9.43, "+    9.4300  =A"), (5, 9.4355, "+    9.4355  =A")]
    assert {r["gauge"] for r in found} == {"MT60K-1"} and {r["unit"] for r in found} == {"mm"}
    bad = [json.loads(p.read_text()) for p in sorted((inbox / "rejected").glob("*.json"))]
    assert [(r["part"], r["dimension"], r["rejected"].split(":")[0]) for r in bad] == [
        (4, 12.0, "implausible")]  # the 4th part, in both modes
    state = json.loads((tmp_path / "inbox.gauge-state.json").read_text())
    assert state == {"next_part": 6, "next_seq": 6}
    log = [json.loads(line) for line in (tmp_path / "listen.log").read_text().splitlines()]
    assert log[-1]["event"] == "gauge.stopped"
    assert log[-1]["stats"]["accepted"] == 4 and log[-1]["stats"]["rejected.implausible"] == 1


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ncpost", *args], capture_output=True,
                          text=True, timeout=60)


def test_bad_input_is_one_line_and_exit_2(cli, tmp_path: Path) -> None:
    good = tmp_path / "good.csv"
    good.write_text(SERIES)
    wide = tmp_path / "wide.csv"
    wide.write_text("part,dimension\n1,123456.5\n")
    (tmp_path / "inbox.gauge-state.json").write_text("{}")
    cases = [
        (["gauge", "emulate", "--series", str(tmp_path / "missing.csv")], "missing.csv"),
        (["gauge", "emulate", "--series", str(wide)], "part 1: 123456.5 does not fit"),
        (["gauge", "emulate", "--series", str(good), "--fault", "0=garbled"],
         "'0=garbled' is not N=KIND"),
        (["gauge", "emulate", "--series", str(good), "--fault", "2=fire"],
         "'fire' is not a fault"),
        (["gauge", "emulate", "--series", str(good), "--interval", "-1"], "--interval"),
        (["gauge", "listen", "--inbox", str(tmp_path)], "key '--port'"),
        (["gauge", "listen", "--port", "/dev/null", "--inbox", str(tmp_path), "--mode", "x"],
         "'x' is not request or free"),
        (["gauge", "listen", "--port", "/dev/null", "--inbox", str(tmp_path / "inbox")],
         "inbox.gauge-state.json: not a gauge state file"),
        (["gauge", "listen", "--port", "/dev/null", "--inbox", str(tmp_path), "--mode",
          "request"], "key 'gauge.trigger': request mode needs a trigger for each part"),
        (["gauge", "listen", "--port", "tcp://127.0.0.1:9", "--inbox", str(tmp_path)],
         "key '--port': 'tcp://127.0.0.1:9': invalid URL, protocol 'tcp' not known"),
        (["gauge", "emulate", "--series", str(good), "--every-stx"], "--on-request too"),
    ]
    for args, message in cases:
        done = cli(*args)
        assert done.returncode == 2, (args, done.stderr)
        assert done.stderr.count("\n") == 1 and message in done.stderr, (args, done.stderr)
        assert done.stdout == ""

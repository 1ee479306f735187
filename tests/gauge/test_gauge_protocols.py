"""Gauge protocols are found by name, as pyserial finds its URL handlers: another counter is one
new module, and the listener and the emulator use nothing of the counter but its protocol."""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import pytest

from ncpost.errors import BadInput
from ncpost.gauge import protocols
from ncpost.gauge.emulator import Emulator
from ncpost.gauge.listener import Listener
from ncpost.gauge.protocols import find_protocol, known_protocols
from ncpost.gauge.records import RecordError
from ncpost.profile import profile_from_dict

# An ND 28x variant that is asked with ENQ instead of STX: a shop's own module, in its own package.
MODULE = '''
from dataclasses import dataclass
from ncpost.gauge.protocols.nd28x import Nd28x


@dataclass(frozen=True)
class Enq28x(Nd28x):
    name: str = "enq28x"
    request: bytes = b"\\x05"


PROTOCOL = Enq28x()
'''


@pytest.fixture
def shop_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    package = tmp_path / "shopgauges"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "enq28x.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(protocols, "PACKAGES", [*protocols.PACKAGES, "shopgauges"])
    yield "enq28x"
    for name in ("shopgauges.enq28x", "shopgauges"):
        sys.modules.pop(name, None)


def test_the_nd28x_protocol_frames_and_parses_its_own_lines() -> None:
    nd28x = find_protocol("nd28x")
    line = nd28x.frame(Decimal("9.4362"), unit="mm", status="=", decimals=4)
    assert line == b"+    9.4362  =A\r\n"
    assert nd28x.parse(line).value == Decimal("9.4362")
    assert nd28x.parse(nd28x.fault()).fault
    assert (nd28x.request, nd28x.resume, nd28x.pause, nd28x.terminator) == (
        b"\x02", b"\x11", b"\x13", b"\r\n")
    assert not nd28x.continues(line) and nd28x.continues(b"62  =A\r\n")
    with pytest.raises(RecordError) as caught:
        nd28x.parse(b"+    9.43#2  =A\r\n")
    assert caught.value.kind == "garbled"
    frames = nd28x.splitter().feed(line[:5]) + nd28x.splitter().feed(line)
    assert frames == [line]


@pytest.mark.parametrize("name", ["nd29x", "os", "../nd28x", "ND28X", ""])
def test_an_unknown_protocol_is_refused_with_the_known_ones(name: str) -> None:
    with pytest.raises(ValueError, match=r"is not a gauge protocol \(nd28x\)"):
        find_protocol(name)
    with pytest.raises(BadInput, match="key 'gauge.protocol'"):
        profile_from_dict({"gauge": {"protocol": name}}, "shop.toml")


def test_another_protocol_is_one_new_module(shop_package: str, tmp_path: Path) -> None:
    assert known_protocols() == ["enq28x", "nd28x"]
    profile = profile_from_dict({"gauge": {
        "protocol": shop_package, "mode": "request", "trigger": "file",
        "trigger_file": str(tmp_path / "part-ready"), "timeout": 0.2, "backoff_initial": 0.05,
        "backoff_max": 0.2}})
    values = [Decimal("9.4362"), Decimal("9.4371"), Decimal("9.4330")]
    emulator = Emulator(values, profile=profile, on_request=True,
                        trigger_file=tmp_path / "part-ready")
    events: list[dict] = []
    listener = Listener(profile, emulator.open(), tmp_path / "inbox", log=events.append)
    stop, stop_listener = threading.Event(), threading.Event()
    threads = [threading.Thread(target=emulator.run, args=(stop,), daemon=True),
               threading.Thread(target=listener.run, args=(stop_listener,), daemon=True)]
    for thread in threads:
        thread.start()
    try:
        threads[0].join(20)  # the emulator ends once its last line is read
        assert not threads[0].is_alive(), "an ENQ counter asked with STX would never answer"
    finally:
        stop.set()
        stop_listener.set()
        for thread in threads:
            thread.join(5)
        emulator.close()
    assert [Decimal(e["dimension"]) for e in events if e["event"] == "gauge.reading"] == values


@pytest.mark.parametrize(("line", "value", "why", "final", "cut_rest"), [
    (b"+    9.4362  =A\r\n", "9.4362", None, True, False),
    (b'+    0.3715 "=A\r\n', "9.43610", None, True, False),  # inch, exactly x 25.4
    (b"+   12.0000  >A\r\n", "12.0000", "implausible: 12.0000 mm is more than 0.5 mm from the "
     "desired 9.435 mm", True, False),
    (b"+   61.0000  >A\r\n", "61.0000", "implausible: 61.0000 mm is outside the gauge range "
     "0.0..60.0 mm", True, False),
    (b"+    9.4362 ? A\r\n", None, "fault: the counter sent a '?' fault record", False, False),
    (b"+    9.43#2  =A\r\n", None, "garbled: value field '    9.43#2' is not a right-aligned "
     "number", False, False),
    (b"62  =A\r\n", None, "short: 6 characters before CR LF, a record has 15", False, True),
    (b"+    9.43", None, "unterminated: no CR LF after 9 bytes", False, False),
])
def test_a_frame_is_judged_once_for_the_listener(line: bytes, value: str | None,
                                                 why: str | None, final: bool,
                                                 cut_rest: bool) -> None:
    from ncpost.gauge.verdict import judge
    from ncpost.profile import Profile

    verdict = judge(line, find_protocol("nd28x"), Profile())
    assert verdict.value == (None if value is None else Decimal(value))
    assert (verdict.why, verdict.final, verdict.cut_rest) == (why, final, cut_rest)

"""Gauge lines to features, as the profile says: free mode (one line per feature, in
`gauge.feature_order`), a multi-channel counter answering one STX with every channel, one
feature per trigger; re-measures of one feature; the count across a restart; records naming
their feature (and a record's unknown feature refused)."""

from __future__ import annotations

import json
import re
import threading
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest
from support.loop_line import LoopLine, wait_for_counts

from ncpost.errors import BadInput
from ncpost.gauge.listener import Listener, PartCounter
from ncpost.gauge.records import STX, RecordFileError, format_line, parse_record
from ncpost.profile import profile_from_dict

SIZES = {"od1": Decimal("20.0012"), "od2": Decimal("25.0003"), "od3": Decimal("29.9991")}
FEATURES = [{"name": name, "desired": float(round(size))} for name, size in SIZES.items()]
STEP = Decimal("0.001")
GAUGE = {"timeout": 0.2, "retries": 3, "backoff_initial": 0.05, "backoff_max": 0.2}


def shaft(tmp: Path, **gauge: Any):
    if gauge.get("mode") == "request":
        gauge = {"trigger": "file", "trigger_file": str(tmp / "part-ready"), **gauge}
    return profile_from_dict({"feature": FEATURES, "gauge": {**GAUGE, **gauge}})


class MultiChannel(LoopLine):
    """A three-channel counter at the far end: an STX is answered with one line per channel,
    or (`one_per_stx`) with the next channel's line."""

    def __init__(self, one_per_stx: bool = False) -> None:
        super().__init__()
        self.one_per_stx = one_per_stx
        self.shown = dict(SIZES)
        self.spoil_next = False
        self.turn = 0

    def answer(self, data: bytes) -> None:
        for byte in data:
            if byte != STX[0]:
                continue
            if self.one_per_stx:  # the channel the machine's gauge is on now
                self.send(format_line(list(self.shown.values())[self.turn % 3]))
                continue
            lines = [format_line(value) for value in self.shown.values()]
            if self.spoil_next:
                lines[1], self.spoil_next = b"+    2?.0003  =A\r\n", False
            self.send(b"".join(lines))


class Running:
    def __init__(self, tmp: Path, profile, line: LoopLine) -> None:
        self.line, self.inbox, self.tmp = line, tmp / "inbox", tmp
        self.listener = Listener(profile, "loop://", self.inbox, open_port=line.reopen)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.listener.run, args=(self.stop,), daemon=True)

    def __enter__(self) -> Running:
        self.thread.start()
        assert self.listener.connected.wait(5)
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)

    def wait(self, accepted: int, rejected: int = 0) -> None:
        wait_for_counts(self.listener, accepted, rejected)

    def part_ready(self) -> None:
        (self.tmp / "part-ready").touch()

    def files(self, folder: str = "") -> list[tuple[int, str, float]]:
        found = [json.loads(p.read_text()) for p in sorted((self.inbox / folder).glob("*.json"))]
        return [(r["part"], r["feature"], r["dimension"]) for r in found]


def test_free_mode_lines_are_the_features_in_the_profiles_order(tmp_path: Path) -> None:
    with Running(tmp_path, shaft(tmp_path), LoopLine()) as run:
        for part in range(2):
            for size in SIZES.values():
                run.line.send(format_line(size + STEP * part))
        run.wait(accepted=6)
    assert run.files() == [(1 + part, name, float(size + STEP * part))
                           for part in range(2) for name, size in SIZES.items()]


def test_feature_order_says_which_line_is_which(tmp_path: Path) -> None:
    profile = shaft(tmp_path, feature_order=["od3", "od1"])  # od2 gauged elsewhere
    with Running(tmp_path, profile, LoopLine()) as run:
        for value in ("29.999", "20.001", "30.002", "19.998"):
            run.line.send(format_line(value))
        run.wait(accepted=4)
    assert run.files() == [(1, "od3", 29.999), (1, "od1", 20.001), (2, "od3", 30.002),
                           (2, "od1", 19.998)]


def test_a_spoiled_free_mode_line_uses_its_features_slot(tmp_path: Path) -> None:
    with Running(tmp_path, shaft(tmp_path), LoopLine()) as run:
        run.line.send(format_line("20.001") + b"+  garbled!  =A\r\n" + format_line("29.99"))
        run.line.send(format_line("20.002"))
        run.wait(accepted=3, rejected=1)
    assert run.files() == [(1, "od1", 20.001), (1, "od3", 29.99), (2, "od1", 20.002)]
    assert run.files("rejected")[0][:2] == (1, "od2")


def test_plausibility_is_judged_against_each_features_own_size(tmp_path: Path) -> None:
    with Running(tmp_path, shaft(tmp_path), LoopLine()) as run:
        run.line.send(format_line("20.001") + format_line("20.001") + format_line("30.0"))
        run.wait(accepted=2, rejected=1)
    [(part, feature, _)] = run.files("rejected")
    assert (part, feature) == (1, "od2")
    why = json.loads(next((run.inbox / "rejected").glob("*.json")).read_text())["rejected"]
    assert "from the desired 25.0 mm" in why


def test_a_multi_channel_counter_answers_one_stx_with_every_feature(tmp_path: Path) -> None:
    counter = MultiChannel()
    with Running(tmp_path, shaft(tmp_path, mode="request"), counter) as run:
        run.part_ready()
        run.wait(accepted=3)
        counter.shown = {name: size + STEP for name, size in SIZES.items()}
        counter.spoil_next = True  # od2's channel garbled: the whole answer asked again
        run.part_ready()
        run.wait(accepted=6, rejected=3)
    assert run.files() == [(1, n, float(s)) for n, s in SIZES.items()] + [
        (2, n, float(s + STEP)) for n, s in SIZES.items()]
    assert [f[:2] for f in run.files("rejected")] == [(2, "od1"), (2, "od2"), (2, "od3")]


def test_a_remeasure_of_one_feature_files_that_features_line_only(tmp_path: Path) -> None:
    counter = MultiChannel()
    with Running(tmp_path, shaft(tmp_path, mode="request"), counter) as run:
        run.part_ready()
        run.wait(accepted=3)
        counter.shown["od2"] = Decimal("25.0001")
        path = run.listener.request_remeasure(1, 3.0, "od2")
        assert path is not None
        assert json.loads(path.read_text())["feature"] == "od2"
    assert run.files()[-1] == (1, "od2", 25.0001)
    assert len(run.files()) == 4 and run.listener.stats["unasked"] == 2


@pytest.mark.slow  # real triggers and timeouts (~0.7 s)
def test_one_feature_per_trigger_in_a_fixed_order(tmp_path: Path) -> None:
    counter = MultiChannel(one_per_stx=True)
    profile = shaft(tmp_path, mode="request", per_trigger="one-feature")
    with Running(tmp_path, profile, counter) as run:
        for count in range(1, 5):
            counter.turn = count - 1  # the machine moved the gauge to the next feature
            run.part_ready()
            run.wait(accepted=count)
        # the counter shows od1's line of part 2 now: only that can be read again
        asked = counter.take(10, timeout=0.3).count(STX)
        assert run.listener.request_remeasure(2, 1.0, "od2") is None
        assert counter.take(10, timeout=0.3).count(STX) == 0  # not even asked
        counter.shown["od1"] = Decimal("20.0010")
        assert run.listener.request_remeasure(2, 3.0, "od1") is not None
    assert asked == 4 and run.files() == [  # one STX per trigger
        (1, "od1", 20.0012), (1, "od2", 25.0003), (1, "od3", 29.9991), (2, "od1", 20.0012),
        (2, "od1", 20.001)]


def test_the_count_keeps_the_next_features_line_across_a_restart(tmp_path: Path) -> None:
    inbox = tmp_path / "inbox"
    counter = PartCounter(inbox, lines=3, mode="free")
    counter.open()
    assert [counter.reserve(new_part=True) for _ in range(4)] == [
        (1, 1, 0), (1, 2, 1), (1, 3, 2), (2, 4, 0)]
    assert counter.reserve(new_part=False) == (2, 5, 1)  # a retry's line: seq only
    counter.close()
    assert json.loads(counter.path.read_text()) == {"next_part": 3, "next_seq": 6, "line": 1}
    again = PartCounter(inbox, lines=3, mode="free")
    again.open()
    assert again.reserve(new_part=True) == (2, 6, 1)
    again.close()
    later = PartCounter(inbox, lines=3, mode="free")
    later.floor = 9  # the store knows part 8: a new part, its first line
    later.open()
    assert later.reserve(new_part=True) == (9, 7, 0)
    later.close()
    counter.path.write_text('{"next_part": 3, "next_seq": 6, "line": 3}')
    with pytest.raises(BadInput, match="key 'line': 3 is not a line of a part of 3 features"):
        PartCounter(inbox, lines=3).open()


def record(**changes: Any) -> str:
    data = {"part": 3, "dimension": 25.0003, "unit": "mm", "gauge": "MT60K-3CH",
            "measured_at": "2026-12-15T08:00:00.000Z", "raw": "+   25.0003  =A", **changes}
    return json.dumps({k: v for k, v in data.items() if v is not None})


def test_records_carry_their_feature_and_default_to_the_first() -> None:
    names = ("od1", "od2", "od3")
    assert parse_record(record(feature="od2"), "r.json", names).feature == "od2"
    assert parse_record(record(), "r.json", names).feature == "od1"
    assert parse_record(record(), "r.json", ("main",)).feature == "main"
    assert parse_record(record(), "r.json").feature is None  # no profile: as before
    with pytest.raises(RecordFileError) as bad:
        parse_record(record(feature="od4"), "r.json", names)
    assert bad.value.one_line() == ("r.json: key 'feature': unknown feature 'od4' (the "
                                    "profile's features: od1, od2, od3)")
    assert bad.value.part == 3
    for value, problem in ((7, "must be a string"), ("o d", "'o d' is not a feature name")):
        with pytest.raises(RecordFileError, match=problem):
            parse_record(record(feature=value), "r.json", names)
    with pytest.raises(RecordFileError, match="unknown feature 'od1'"):
        parse_record(record(feature="od1"), "r.json", ("main",))


def test_a_record_without_features_is_written_as_before() -> None:
    found = parse_record(record(), "r.json")
    assert "feature" not in found.to_dict()
    assert json.loads(found.to_json()) == json.loads(record())


def test_feature_order_names_known_features_once() -> None:
    for order, problem in ((["od4"], "'od4' is not a feature of the profile (od1, od2, od3)"),
                           (["od1", "od1"], "'od1' is listed twice")):
        with pytest.raises(BadInput, match=re.escape(problem)) as refused:
            profile_from_dict({"feature": FEATURES, "gauge": {"feature_order": order}})
        assert "key 'gauge.feature_order'" in refused.value.one_line()


def test_the_emulator_on_a_pty_feeds_three_features_per_part(tmp_path: Path) -> None:
    """The real emulator, free-running on its own pseudo-terminal, sends each part's three
    diameters in turn; the listener files them as the parts' features."""
    from ncpost.gauge.emulator import Emulator

    profile = shaft(tmp_path)
    sent = [size + STEP * part for part in range(5) for size in SIZES.values()]
    stop_emulator, stop_listener = threading.Event(), threading.Event()
    emulator = Emulator(sent, profile=profile, interval=0.002)
    listener = Listener(profile, emulator.open(), tmp_path / "inbox", state_dir=tmp_path)
    threads = [threading.Thread(target=emulator.run, args=(stop_emulator,), daemon=True),
               threading.Thread(target=listener.run, args=(stop_listener,), daemon=True)]
    try:
        for thread in threads:
            thread.start()
        threads[0].join(20)
        assert not threads[0].is_alive()
    finally:
        stop_emulator.set()
        stop_listener.set()
        threads[1].join(5)
        emulator.close()
    found = [json.loads(p.read_text()) for p in sorted((tmp_path / "inbox").glob("*.json"))]
    assert [(r["part"], r["feature"], Decimal(str(r["dimension"]))) for r in found] == [
        (1 + i // 3, ("od1", "od2", "od3")[i % 3], value) for i, value in enumerate(sent)]

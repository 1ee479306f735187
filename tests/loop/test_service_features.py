"""Three features through the service (real store, real watcher, real files): records of a
stepped shaft's three diameters interleaved in random order, a re-measure of one feature, one
feature held by its own alarm while the others move; every dropped program carries every
feature's offset, in its header and in its sections; the history of each feature that is not
held equals that feature's replay."""

from __future__ import annotations

import io
import random
import re
from decimal import Decimal
from pathlib import Path

import pytest
from support.features import MASTER, record, shaft_profile
from support.service import Intake, write_record

from ncpost.laws import make_law
from ncpost.loop.config import resolve_config
from ncpost.loop.log import EventLog
from ncpost.loop.service import Service
from ncpost.loop.store import Store
from ncpost.profile import load_profile
from ncpost.sim.replay import replay
from ncpost.sim.series import Series

FEATURES = ("od1", "od2", "od3")
HEADER = re.compile(r"\(NCPOST PART=(\d+) COM=(\S+) OFFSET=(\S+) LAW=(\w+) FEATURE=(\w+)\)")
PARTS = 14
# what each diameter would measure without compensation: od1 warms up, od3 steps 30 um at 8
UNCOMPENSATED = {
    "od1": [Decimal("19.9885") + Decimal("0.0008") * min(k, 12) for k in range(PARTS)],
    "od2": [Decimal("25.0031") + Decimal("0.0001") * (k % 3) for k in range(PARTS)],
    "od3": [Decimal("30.0010") + (Decimal("0.0300") if k >= 7 else 0) for k in range(PARTS)],
}
OUTLIER = {("od2", 6): Decimal("0.0200")}  # chips on od2 at part 6: its first reading


def program_coms(program: str) -> dict[str, tuple[int, Decimal, Decimal, str]]:
    return {m[4]: (int(m[0]), Decimal(m[1]), Decimal(m[2]), m[3])
            for m in HEADER.findall(program)}


def section_shifts(program: str) -> dict[str, set[Decimal]]:
    """Per feature, the X shifts of its section's lines against the master's; outside: None."""
    shifts: dict[str, set[Decimal]] = {}
    current = None
    lines = [line for line in program.splitlines() if "NCPOST PART=" not in line]
    for got, was in zip(lines, MASTER.read_text().splitlines(), strict=True):
        if "NCPOST FEATURE=" in was:
            current = was.split("=")[1].rstrip(")")
        elif "NCPOST END" in was:
            current = None
        elif " G1 X" in was:
            new = Decimal(re.search(r"X([\d.]+)", got)[1]) - Decimal(re.search(r"X([\d.]+)",
                                                                               was)[1])
            shifts.setdefault(current or "outside", set()).add(new)
        else:
            assert got == was
    return shifts


class Shop:
    """The service with a gauge that answers a re-measure with the part's true size."""

    def __init__(self, root: Path, clock=None) -> None:
        self.root = root
        self.truth: dict[tuple[int, str], Decimal] = {}
        self.asked: list[tuple[int, str]] = []
        config = resolve_config(load_profile(shaft_profile(root)))
        self.out = io.StringIO()
        service = Service(config, EventLog(stream=self.out), remeasure=self.remeasure,
                          **({} if clock is None else {"clock": clock}))
        service.watcher.start()
        self.intake = Intake(root, service, self.out)

    def remeasure(self, part: int, timeout: float, feature: str) -> Path:
        self.asked.append((part, feature))
        return write_record(self.root / "inbox", f"again-{part}-{feature}.json",
                            record(part, feature, self.truth[part, feature]))

    def program(self) -> str:
        return (self.root / "jobs" / "O2000.nc").read_text()


@pytest.mark.slow
def test_three_features_each_learned_on_its_own_one_held_the_others_moving(tmp_path) -> None:
    shop = Shop(tmp_path)
    rng = random.Random(7)
    com = dict.fromkeys(FEATURES, Decimal(0))
    headers = []
    try:
        for k in range(PARTS):
            part = k + 1
            order = list(FEATURES)
            rng.shuffle(order)  # the channels' records come in any order
            for n, feature in enumerate(order):
                true = UNCOMPENSATED[feature][k] + com[feature]
                shop.truth[part, feature] = true
                first = true + OUTLIER.get((feature, part), Decimal(0))
                name = f"{rng.randrange(10**6):06d}-{n}.json"  # name order: random
                write_record(tmp_path / "inbox", name, record(part, feature, first))
            shop.intake.run()
            found = program_coms(shop.program())
            assert list(found) == list(FEATURES)  # one header line per feature, in order
            assert {p for p, *_ in found.values()} == {part + 1}
            shifts = section_shifts(shop.program())
            for feature, (_, c, offset, _) in found.items():
                assert shifts[feature] == {offset}  # its section moved by its own offset
                assert offset == c * Decimal("0.5")
                com[feature] = c
            assert shifts.get("outside", {Decimal(0)}) == {Decimal(0)}
            headers.append(found)
        with Store(tmp_path / "state", create=False) as store:
            finals = {f: store.final_decisions(feature=f) for f in FEATURES}
            holding = store.holding()
            history = store.history()
    finally:
        shop.intake.close()
    assert shop.asked == [(6, "od2")]  # the outlier was measured again, only there
    assert [h["feature"] for h in history if h["action"] == "remeasure"] == ["od2"]
    assert all(len(finals[f]) == PARTS for f in FEATURES)  # exactly once per (part, feature)
    # od3: 30 um over from part 8, three parts out of tolerance in a row: held (its alarm only)
    assert [(a.kind, a.feature) for a in holding] == [("out_of_tolerance", "od3")]
    (alarm,) = holding
    after = [d for d in finals["od3"] if d.part > alarm.part]
    assert after and all(d.action == "hold" and "holding since alarm" in d.reason
                         for d in after)
    od3_coms = {h["od3"][1] for h in headers[alarm.part - 1:]}
    assert len(od3_coms) == 1  # its offset stays from the alarm on ...
    moved = {f: len({h[f][1] for h in headers[alarm.part - 1:]}) for f in ("od1", "od2")}
    assert max(moved.values()) > 1, moved  # ... while the others still move
    for feature in ("od1", "od2"):  # and each equals its replay, part for part
        view = load_profile(tmp_path / "profile.toml").for_feature(feature)
        errors = tuple(float(OUTLIER.get((feature, k + 1), 0)) for k in range(PARTS))
        series = Series(tuple(range(1, PARTS + 1)),
                        tuple(float(v) for v in UNCOMPENSATED[feature]), errors)
        expected = replay(series, make_law(view))
        assert [d.applied for d in finals[feature]] == [r.compensation for r in expected.rows]
        assert [Decimal(str(d.measured)) for d in finals[feature]] == [
            r.dimension for r in expected.rows]
        assert [d.compensation_next for d in finals[feature]][:-1] == [
            r.compensation for r in expected.rows][1:]
        assert [d.action for d in finals[feature] if (feature, d.part) not in OUTLIER] == [
            r.action for r in expected.rows if (feature, r.part) not in OUTLIER]


def test_a_part_is_complete_when_every_feature_came_or_the_missing_one_is_alarmed(
        tmp_path: Path) -> None:
    now = [1000.0]
    shop = Shop(tmp_path, clock=lambda: now[0])
    try:
        for feature, value in (("od1", "20.0004"), ("od2", "25.0002"), ("od3", "30.0001")):
            write_record(tmp_path / "inbox", f"1-{feature}.json", record(1, feature,
                                                                         Decimal(value)))
        for feature, value in (("od1", "20.0003"), ("od3", "30.0002")):  # od2 of part 2 lost
            write_record(tmp_path / "inbox", f"2-{feature}.json", record(2, feature,
                                                                         Decimal(value)))
        shop.intake.run()
        now[0] += 59.0  # service.feature_timeout is 60 s
        shop.intake.run()
        assert shop.intake.alarms("part_missing") == []
        now[0] += 1.0
        shop.intake.run()
        with Store(tmp_path / "state", create=False) as store:
            (alarm,) = [a for a in store.alarms() if a.kind == "part_missing"]
            od2 = store.final_decisions(feature="od2")
        assert (alarm.part, alarm.feature) == (2, "od2")
        assert alarm.message == ("part 2: no reading of feature od2 within 60 s of the part's "
                                 "first (service.feature_timeout); its offset stays")
        assert [d.part for d in od2] == [1]  # nothing guessed for it
        header = program_coms(shop.program())
        assert header["od2"][1] == Decimal(repr(od2[-1].compensation_next))  # it stays
        assert len(shop.intake.alarms("part_missing")) == 1  # once, not at every turn
    finally:
        shop.intake.close()

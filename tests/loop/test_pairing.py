"""Pairing by part number, end to end: with parts queued between grinder and gauge, every
decision learns from the compensation its part really was ground with, also after a part that
has no usable reading, across a SIGKILL and restart, and with a free-running gauge through the
listener. The truth comes from the machine's side: the COM in the header of the program that
was in the job folder when each part was ground. Every kind of gap (rejected by the listener,
rejected by the service, never recorded) at every queue is decided in-process in
tests/loop/test_decide.py."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from support.core import closed_loop
from support.service import (
    Missing,
    Serve,
    emulated_gauge,
    grind,
    history,
    uncompensated,
    wait_until,
    write_profile,
    write_series,
)

from ncpost.laws import dec, make_law
from ncpost.loop.store import DecisionRow, Store
from ncpost.profile import load_profile

PARTS = 20
GONE = 8  # the part whose reading goes missing
# A dead band this narrow changes the compensation at most parts, so a part paired with the
# program of its neighbour shows (asserted below, not assumed).
LAW = {"e_lim": 0.0001}


def final_decisions(state: Path) -> list[DecisionRow]:
    with Store(state, create=False) as store:
        return store.final_decisions()


def alarms(state: Path) -> list[tuple[str, int | None, str]]:
    with Store(state, create=False) as store:
        return [(a.kind, a.part, a.message) for a in store.alarms()]


@pytest.mark.slow
# One run end to end, with a SIGKILL and restart at the gap; every kind of gap (rejected,
# implausible, lost) at queues 0-3 is decided in-process in tests/loop/test_decide.py
# (test_each_part_learns_from_its_own_program_also_after_a_gap).
@pytest.mark.parametrize(("how", "queue", "restart"), [("rejected", 1, True)])
def test_after_a_part_with_no_decision_each_part_learns_from_its_own_program(
        tmp_path: Path, how: Missing, queue: int, restart: bool) -> None:
    profile_path = write_profile(tmp_path, process={"queue": queue}, service={"hold_on": []},
                                 law_params=LAW)
    values = uncompensated(PARTS, seed=3)
    serve = Serve(profile_path)

    def after(k: int) -> None:
        if restart and k == GONE:  # the pairing after it comes from the store
            serve.kill()
            serve.start()

    with serve:
        ground = grind(tmp_path, values, queue, missing={GONE: how}, after=after)
        gaps = serve.events("part_gap")
        assert serve.stop() == 0
    decided = final_decisions(tmp_path / "state")
    assert [d.part for d in decided] == [k for k in range(1, PARTS + 1) if k != GONE]
    # what each part was really ground with, read off the programs the machine used
    assert [(d.part, d.applied) for d in decided] == [(d.part, float(ground.com[d.part]))
                                                      for d in decided]
    assert ground.com[GONE + 1 + queue] == ground.com[GONE + queue]  # no program came
    # after it, a pairing one part off (by the count of decisions) would differ here
    assert sum(ground.com[m] != ground.com[m - 1] for m in range(GONE + 2 + queue, PARTS)) >= 5
    # and the whole history is the loop run with the law in this process, that part skipped
    expected = closed_loop(load_profile(profile_path), values, queue, {GONE})
    assert [(d.part, d.applied, d.action, d.compensation_next) for d in decided] == expected
    assert [h["compensation_next"] for h in history(tmp_path / "state")] == [
        row[3] for row in expected]

    # the operator sees why part GONE has no decision
    why = {"rejected": "rejected: fault: the counter sent a '?' fault record",
           "implausible": ("rejected: implausible: 9.999 mm is more than 0.5 mm from the "
                           "desired 9.435 mm"),
           "lost": "no reading came"}[how]
    detail = f"no decision for part {GONE} ({why})"
    after_gap = next(d for d in decided if d.part == GONE + 1)
    assert after_gap.reason.endswith(f"; {detail}")
    assert [r for r in (d.reason for d in decided) if "no decision" in r] == [after_gap.reason]
    assert [(g["part"], g["after"], g["missing"], g["detail"]) for g in gaps] == [
        (GONE + 1, GONE - 1, 1, detail)]
    raised = [a for a in alarms(tmp_path / "state") if a[0] != "out_of_tolerance"]
    if how == "lost":
        assert raised == [("part_missing", GONE, f"{detail}, seen at part {GONE + 1}")]
    else:  # the rejected reading's own alarm says it; no second one
        assert [(kind, part) for kind, part, _ in raised] == [
            ("fault" if how == "rejected" else "implausible", GONE)]


@pytest.mark.slow
def test_free_running_gauge_with_a_garbled_line_through_the_listener(tmp_path: Path) -> None:
    """The shipped mode: the machine's contact triggers one line per part. The 3rd line is
    garbled on the wire; the listener files it as part 3, so every later part keeps its number
    and, with one part in the queue, is paired with the program made for it."""
    queue = 1
    values = ["9.4391", "9.4372", "9.4330", "9.4401", "9.4356", "9.4388", "9.4362", "9.4410"]
    series = write_series(tmp_path / "series.csv", values)
    profile_path = write_profile(tmp_path / "shop", process={"queue": queue},
                                 service={"hold_on": []}, law_params=LAW)
    profile_path.write_text(profile_path.read_text() + '[gauge]\nmode = "free"\n')
    with emulated_gauge(series, "--interval", "0.15", "--fault", "3=garbled", "--profile",
                        str(profile_path)) as port, Serve(profile_path, "--port", port) as serve:
        wait_until(lambda: len(serve.events("drop")) == len(values) - 1, timeout=20,
                   what="a program per good reading")
        rejected = serve.events("gauge.rejected")
        assert serve.stop() == 0
    state = tmp_path / "shop" / "state"
    assert [(e["part"], e["reason"], e["part_used"]) for e in rejected] == [
        (3, "garbled", True)]
    decided = final_decisions(state)
    good = [(k, v) for k, v in enumerate(values, start=1) if k != 3]
    assert [(d.part, dec(d.measured)) for d in decided] == [(k, Decimal(v)) for k, v in good]
    # the program dropped after part k grinds part k+1+Q; part 3 dropped none
    com_after = {d.part: d.compensation_next for d in decided}
    law = make_law(load_profile(profile_path))
    for d in decided:
        earlier = [k for k in com_after if k <= d.part - 1 - queue]
        applied = com_after[max(earlier)] if earlier else 0.0
        expected = law.update(float(Decimal(values[d.part - 1])), applied, part=d.part)
        assert (d.part, d.applied, d.compensation_next) == (
            d.part, applied, expected.compensation_next)
    assert decided[3].applied == com_after[2]  # part 5: after part 3's gap, part 2's program
    assert len(set(com_after.values())) >= 5  # a pairing one part off would show
    assert decided[2].reason.endswith("; no decision for part 3 (rejected: garbled: value "
                                      "field '    9.433p' is not a right-aligned number)")
    (alarm,) = [a for a in alarms(state) if a[0] == "fault"]
    assert alarm[1] == 3 and "garbled" in alarm[2]
    assert [h["part"] for h in history(state)] == [k for k, _ in good]

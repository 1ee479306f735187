"""The decision core in-process (ncpost.loop.decide on a MemoryHistory): pairing by part number
with parts queued, gaps, re-measures, part number jumps, holds and the alarm policy, exactly
as the service decides them (the subprocess tests in test_pairing.py, test_service*.py show
the service end to end), without files, threads, sleeps or a clock."""

from __future__ import annotations

import random
from decimal import Decimal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.core import FAULT, Core, closed_loop, core_profile
from support.service import uncompensated

from ncpost.laws import LAWS, dec, law_from_state, make_law, register
from ncpost.laws.smtilc import SMTILC
from ncpost.loop.alarms import AlarmKind
from ncpost.loop.decide import applied_for
from ncpost.loop.events import PartGap, ReadingNotApplied, ReadingRejected
from ncpost.loop.history import MemoryHistory
from ncpost.loop.statecheck import Baseline
from ncpost.loop.store import DropStatus, ReadingStatus
from ncpost.process_events import EventKind
from ncpost.profile import Profile

PARTS = 20
GONE = 8
LAW = {"e_lim": 0.0001}  # changes the compensation at most parts: a pairing off by one shows


def ground(core: Core, values: list[Decimal], queue: int, missing: dict[int, str]) -> None:
    """Each part ground with the program in force when it was ground (by part number), its
    reading given to the core; a part in `missing` gives none that can be learned from."""
    com: dict[int, float] = {}
    for k, value in enumerate(values, start=1):
        applied = com.get(k, applied_for(core.history, k, queue))
        com[k] = applied
        how = missing.get(k)
        if how == "lost":
            continue
        if how == "rejected":
            core.read(k, None, rejected=FAULT)
        elif how == "implausible":
            core.read(k, "9.999")  # as the record carries it: a JSON number
        else:
            core.read(k, value + dec(applied))


@pytest.mark.parametrize("queue", [0, 1, 2, 3])
@pytest.mark.parametrize("how", ["rejected", "implausible", "lost", None])
def test_each_part_learns_from_its_own_program_also_after_a_gap(queue: int, how: str | None
                                                                 ) -> None:
    profile = core_profile(process={"queue": queue}, law_params=LAW)
    values = uncompensated(PARTS, seed=3)
    core = Core(profile)
    missing = {GONE: how} if how else {}
    ground(core, values, queue, missing)
    expected = closed_loop(profile, values, queue, set(missing))
    assert [(d.part, d.applied, d.action, d.compensation_next) for d in core.final()] == expected
    if how is None:
        assert core.events(PartGap) == []
        return
    why = {"rejected": f"rejected: {FAULT}",
           "implausible": ("rejected: implausible: 9.999 mm is more than 0.5 mm from the "
                           "desired 9.435 mm"),
           "lost": "no reading came"}[how]
    detail = f"no decision for part {GONE} ({why})"
    assert [d.reason.endswith(f"; {detail}") for d in core.final()] == [
        d.part == GONE + 1 for d in core.final()]
    assert [(g.part, g.after, g.missing, g.detail) for g in core.events(PartGap)] == [
        (GONE + 1, GONE - 1, 1, detail)]
    raised = [a for a in core.alarms() if a[0] != "out_of_tolerance"]
    if how == "lost":
        assert raised == [("part_missing", GONE, f"{detail}, seen at part {GONE + 1}")]
    else:
        assert [(kind, part) for kind, part, _ in raised] == [
            ("fault" if how == "rejected" else "implausible", GONE)]
        assert [(e.part, e.reason) for e in core.events(ReadingRejected)] == [
            (GONE, why.removeprefix("rejected: "))]


def test_a_longer_gap_names_each_part_and_alarms_for_those_with_no_reading() -> None:
    core = Core(core_profile())
    core.read(1, "9.4360")
    core.read(3, None, rejected=FAULT)
    core.read(6, "9.4355")  # 2, 4, 5: nothing came
    core.read(7, "9.4352")
    detail = ("no decision for parts 2-5 (2: no reading came; 3: rejected: fault: the counter "
              "sent a '?' fault record; 4: no reading came; 5: no reading came)")
    assert [d.reason.endswith(f"; {detail}") for d in core.final()] == [False, True, False]
    assert [(g.part, g.after, g.missing) for g in core.events(PartGap)] == [(6, 1, 4)]
    assert core.alarms() == [("fault", 3, f"part 3: {FAULT}"),
                             ("part_missing", 2, f"{detail}, seen at part 6")]
    assert all(a.cleared_at is not None for a in core.history.alarms)  # part 7: all clear


def test_a_gap_of_more_than_five_parts_lists_five_and_counts_the_rest() -> None:
    core = Core(core_profile())
    core.read(1, "9.4360")
    core.read(20, "9.4355")
    (gap,) = core.events(PartGap)
    assert gap.detail == ("no decision for parts 2-19 (2: no reading came; 3: no reading came; "
                          "4: no reading came; 5: no reading came; 6: no reading came; 13 more)")
    assert core.alarms()[0][:2] == ("part_missing", 2)


def test_an_unreadable_record_in_a_gap_is_named_as_perhaps_its_reading() -> None:
    core = Core(core_profile())
    core.read(1, "9.4360")
    core.bad("not JSON")  # its part could not be read
    core.read(3, "9.4355")
    (gap,) = core.events(PartGap)
    assert gap.detail == ("no decision for part 2 (no readable reading: 1 unreadable record came "
                          "since the start)")
    assert [a[:2] for a in core.alarms()] == [("bad_record", None), ("part_missing", 2)]


class Screening(SMTILC):
    """The paper's law, asking for a re-measure of any reading more than 6 um off target."""

    name = "test_core_screening"

    def _screen(self, measured: float, error: float, applied: float) -> str | None:
        return "looks like a chip on the part" if abs(error) > 0.006 else None


@pytest.fixture
def screening():
    register(Screening)
    yield core_profile(law=Screening.name)
    LAWS.pop(Screening.name)


def test_without_a_gauge_port_the_first_reading_decides(screening: Profile) -> None:
    core = Core(screening)
    outcome = core.read(1, "9.4450")
    first, final = outcome.rows
    assert (first.action, first.final, first.drop_status) == ("remeasure", False,
                                                              DropStatus.NONE)
    assert final.reason.startswith("no gauge port to ask for a re-measure: decided on the first "
                                   "reading; ")
    expected = Screening(SMTILC(None).settings).update(9.445, 0.0, remeasured=True)
    assert final.compensation_next == expected.compensation_next
    assert outcome.remeasure is None and core.asked == []


def test_the_second_reading_is_the_one_learned_from(screening: Profile) -> None:
    core = Core(screening, can_remeasure=True)
    asked = core.read(1, "9.4450")
    assert asked.remeasure == 1 and [r.action for r in asked.rows] == ["remeasure"]
    assert asked.status == ReadingStatus.APPLIED
    second = core.read(1, "9.4362")
    assert second.status == ReadingStatus.REMEASURE
    core.read(2, "9.4390")
    assert [(d.part, d.action, d.measured) for d in core.history.decisions] == [
        (1, "remeasure", 9.445), (1, "hold", 9.4362), (2, "compensate", 9.439)]
    assert core.asked == [1]


def test_no_second_reading_alarms_and_decides_on_the_first(screening: Profile) -> None:
    core = Core(screening, can_remeasure=True)
    core.read(1, "9.4450")
    settled = core.no_remeasure()
    assert settled is not None and settled.attach_to == 1 and settled.status is None
    assert [(d.part, d.action, d.measured) for d in core.history.decisions] == [
        (1, "remeasure", 9.445), (1, "compensate", 9.445)]
    assert core.history.decisions[-1].reason.startswith(
        "re-measure asked for but none came: decided on the first reading; ")
    assert core.alarms() == [("remeasure_failed", 1, "part 1: re-measure asked for but none "
                              "came: decided on the first reading")]
    assert core.no_remeasure() is None  # nothing pending any more


def test_the_next_part_settles_a_pending_remeasure_first(screening: Profile) -> None:
    core = Core(screening, can_remeasure=True)
    core.read(1, "9.4450")
    core.read(2, "9.4390")  # the re-measure of part 1 never came
    assert [(d.part, d.action) for d in core.history.decisions] == [
        (1, "remeasure"), (1, "compensate"), (2, "compensate")]
    assert [a[0] for a in core.alarms()] == ["remeasure_failed"]


def test_a_gap_before_a_remeasured_part_is_told_once_by_its_final_decision(
        screening: Profile) -> None:
    core = Core(screening, can_remeasure=True)
    core.read(1, "9.4390")
    core.read(3, "9.4450")  # part 2 never came
    core.read(3, "9.4362")
    note = "no decision for part 2 (no reading came)"
    rows = [(d.part, d.action, d.reason.endswith(f"; {note}")) for d in core.history.decisions]
    assert rows == [(1, "compensate", False), (3, "remeasure", False), (3, "hold", True)]
    assert [(g.part, g.after, g.missing) for g in core.events(PartGap)] == [(3, 1, 1)]
    assert core.alarms() == [("part_missing", 2, f"{note}, seen at part 3")]


@pytest.mark.parametrize("jump", [101, 1000000, 999_999_998])
def test_a_part_number_jump_waits_for_a_confirmation(jump: int) -> None:
    core = Core(core_profile(service={"max_part_jump": 100}))
    for part in range(1, 4):
        core.read(part, "9.4380")
    held = core.read(3 + jump, "9.4370")
    detail = (f"part {3 + jump} is {jump} after the last decided part 3 (service.max_part_jump"
              f" = 100): stored, not learned until `ncpost state confirm-part {3 + jump} "
              "--state state`")
    assert (held.status, held.reason, held.rows) == (ReadingStatus.UNCONFIRMED, detail, ())
    assert [(e.part, e.detail) for e in core.events(ReadingNotApplied)] == [(3 + jump, detail)]
    assert core.alarms() == [("part_jump", 3 + jump, detail)]
    for part in range(4, 7):  # the real parts go on being learned
        core.read(part, "9.4380")
    core.history.confirmed = 3 + jump  # `ncpost state confirm-part`
    core.read(3 + jump, "9.4370")
    assert [d.part for d in core.final()] == [1, 2, 3, 4, 5, 6, 3 + jump]


@pytest.mark.parametrize(("part", "detail", "alarmed"), [
    (2, "a second record for part 2, after part 3 was decided: stored, not applied", True),
    (3, "a second record for a decided part (a re-measure after the decision): stored, not "
        "applied", False),
    (0, "part 0 arrived after part 3: stored, not applied", True),
])
def test_a_record_for_a_decided_or_older_part_is_stored_not_applied(
        part: int, detail: str, alarmed: bool) -> None:
    core = Core(core_profile())
    for k in (1, 2, 3):
        core.read(k, "9.4380")
    outcome = core.read(part, "9.4370")
    assert (outcome.status, outcome.reason, outcome.rows) == (ReadingStatus.NOT_APPLIED,
                                                              detail, ())
    order = [("part_order", part, f"{detail}; a late record, or the gauge's part count went "
              "back (its gauge-state.json behind this state)")]
    assert core.alarms() == (order if alarmed else [])


def test_a_holding_alarm_holds_every_decision_until_resumed() -> None:
    core = Core(core_profile(service={"hold_on": ["com_limit"]},
                             law_params={"com_limit": 0.002}))
    values = ["9.4420", "9.4420", "9.4420", "9.4420"]
    for part, value in enumerate(values, start=1):
        core.read(part, value)
    actions = [d.action for d in core.final()]
    first_alarm = actions.index("alarm")
    assert all(a == "hold" for a in actions[first_alarm + 1:]) and first_alarm < 3
    (limit,) = [a for a in core.history.alarms if a.kind == "com_limit"]
    assert limit.stops
    held = core.final()[-1]
    assert held.drop_status == DropStatus.HELD
    assert held.reason == (f"holding since alarm #{limit.id} com_limit: not compensating until "
                           "`ncpost resume`")
    assert held.compensation_next == held.in_force  # the program in force stays
    core.history.resume()
    after = core.read(len(values) + 1, "9.4350").rows[-1]  # within the law's dead band
    assert not after.reason.startswith("holding since") and after.drop_status == \
        DropStatus.PENDING


def test_a_state_mismatch_holds_until_adopt_or_reset() -> None:
    core = Core(core_profile())
    core.history.alarms.append(_alarm(AlarmKind.STATE_MISMATCH, stops=True))
    row = core.read(1, "9.4400").rows[0]
    assert row.action == "hold" and row.reason.endswith(
        "until `ncpost state adopt` or `ncpost state reset`")


def test_an_adopted_baseline_is_the_compensation_in_force() -> None:
    profile = core_profile()
    core = Core(profile)
    law = {**make_law(profile).state(), "current": 0.0042}
    core.history.base = Baseline(0, 0.0042, law, 1, "adopt", "sha", "now")
    row = core.read(1, "9.4400").rows[0]
    assert row.applied == 0.0042 and row.in_force == 0.0042
    assert row.law_state["parts_seen"] == 1


@pytest.mark.parametrize("n", [1, 2, 3])
def test_out_of_tolerance_alarms_every_n_parts_in_a_row_and_clears(n: int) -> None:
    core = Core(core_profile(service={"max_out_of_tolerance_in_row": n},
                             law_params={"c_max": 0.0001}))
    for part in range(1, 7):
        core.read(part, "9.4450")  # 10 um over, 5 um tolerance; the law moves slowly
    runs = [d.oot_run for d in core.final()]
    assert runs == [1, 2, 3, 4, 5, 6]
    raised = [m for kind, _, m in core.alarms() if kind == "out_of_tolerance"]
    assert raised == [f"{n} parts in a row out of tolerance, the last one part {n}"]
    core.read(7, "9.4350")
    assert core.final()[-1].oot_run == 0
    assert all(a.cleared_at for a in core.history.alarms if a.kind == "out_of_tolerance")


def test_a_com_limit_alarm_is_raised_and_cleared_by_the_next_normal_decision() -> None:
    core = Core(core_profile(law_params={"com_limit": 0.002}))
    outcome = core.read(1, "9.4420")  # the change it needs passes com_limit: no update
    row = outcome.rows[-1]
    assert row.action == "alarm" and row.compensation_next == 0.0
    assert [(a.kind, a.part, a.message, a.stops) for a in outcome.raised] == [
        ("com_limit", 1, f"part 1: {row.reason}", False)]
    later = core.read(2, "9.4350")
    assert later.rows[-1].action == "hold" and later.raised == ()
    assert {AlarmKind.LAW_ALARM, AlarmKind.COM_LIMIT} <= set(later.cleared)
    assert all(a.cleared_at for a in core.history.alarms)


def test_an_event_drops_a_program_only_when_the_compensation_changes_and_nothing_holds() -> None:
    profile = core_profile(law="robust", process={"queue": 1})
    core = Core(profile)
    for part, value in enumerate(uncompensated(12, seed=5), start=1):
        core.read(part, value + dec(applied_for(core.history, part, 1)))
    changed = 0
    for kind in (EventKind.DRESS, EventKind.WHEEL_CHANGE):
        plan = core.decider.event(core.history, core.law_state(), kind, None)
        expected = law_from_state(core.law_state()).event(kind, 14)
        assert (plan.part, plan.compensation_next, plan.action) == (
            14, expected.compensation_next, expected.action)
        s = law_from_state(core.law_state()).settings
        running = applied_for(core.history, 14, 1)
        moves = s.counts(plan.compensation_next) != s.counts(running)
        assert (plan.program_row is not None) == moves
        if moves:
            changed += 1
            assert plan.program_row.part == 12  # its program grinds part 14 on
            assert plan.program_row.offset_next == s.offset_of(s.counts(plan.compensation_next))
        core.history.add_event(plan)
        assert core.law_state() == plan.law_state  # the event is newer than any decision
    assert changed >= 1
    core.history.alarms.append(_alarm(AlarmKind.COM_LIMIT, stops=True))
    held = core.decider.event(core.history, core.law_state(), EventKind.DRESS, None)
    assert held.program_row is None  # holding: the program in force stays


# --- per feature -----------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), hold_at=st.integers(1, 12))
def test_one_features_hold_never_changes_another_features_decisions(seed: int, hold_at: int
                                                                    ) -> None:
    """Two features, each its own Decider on its own history: a hold of one (an alarm that
    stops compensation) leaves the other's decisions exactly as when it ran alone."""
    profile = core_profile(process={"queue": 1}, law_params=LAW)
    rng = random.Random(seed)
    values = [Decimal(f"{9.4385 + rng.gauss(0, 0.0007):.4f}") for _ in range(15)]
    alone, beside, held = Core(profile), Core(profile), Core(profile)
    for part, value in enumerate(values, start=1):
        if part == hold_at:
            held.history.alarms.append(_alarm(AlarmKind.COM_LIMIT, stops=True))
        alone.read(part, value)
        beside.read(part, value)
        held.read(part, value)
    assert [vars(d) for d in beside.final()] == [vars(d) for d in alone.final()]
    assert [d.action for d in held.final()][hold_at - 1:] == ["hold"] * (16 - hold_at)


def _alarm(kind: AlarmKind, *, stops: bool):
    from ncpost.loop.store import Alarm

    return Alarm(99, kind, None, "given", stops, "now", None, None, None, None)


def test_memory_history_is_a_history() -> None:
    """The protocol the core reads is what both views give (a typo shows here, not in use)."""
    from ncpost.loop.history import History, StoreHistory

    names = {n for n in vars(History) if not n.startswith("_")}
    for view in (MemoryHistory, StoreHistory):
        assert names <= set(dir(view)), view

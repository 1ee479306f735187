"""Guarantees every law in LAWS keeps, whatever it is fed (hypothesis property tests).

The laws are driven directly: each reading comes with the compensation its part was ground
with, picked among the programs issued so far, the way parts waiting in a queue between grinder
and gauge bring back older programs. A reading a law asks to re-measure is then given again as
the part's true size with remeasured=True, as the replay and the service do.
"""

from __future__ import annotations

import json
from decimal import Decimal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncpost.laws import ACTIONS, LAWS, Law, Settings, law_from_state
from ncpost.process_events import EventKind
from ncpost.sim.replay import replay
from ncpost.sim.series import Series

SETTINGS = Settings()  # the paper's: desired 9.435, e_lim 0.003, c_max 0.01, com_limit 0.05
STEP = Decimal("0.0002")  # resolution 0.0001 mm of X at 0.5 mm of X per mm of dimension

# A part: its first reading's offset from the target, the transient gauge error on it, and how
# many programs back the one it was ground with is (0: the newest, i.e. no queue).
PART = st.tuples(
    st.floats(-0.03, 0.03, allow_nan=False).map(lambda x: round(x, 4)),
    st.sampled_from([0.0, 0.0, 0.0, 0.015, -0.02]),
    st.integers(0, 2),
)
PARTS = st.lists(PART, min_size=1, max_size=40)
ALL = pytest.mark.parametrize("name", sorted(LAWS))


def drive(law: Law, parts: list[tuple[float, float, int]], issued: list[float] | None = None,
          first: int = 1) -> list[tuple]:
    """Feed the parts; return (reading learned from, program before, decision) for each part.

    `issued` is the programs so far (the first one, 0, is com[1]); it grows as the law issues.
    """
    issued = [0.0] if issued is None else issued
    out = []
    for i, (offset, gauge, back) in enumerate(parts, start=first - 1):
        applied = issued[max(0, len(issued) - 1 - back)]
        true_size = round(SETTINGS.desired + offset, 4)
        before = law.current if law.parts_seen else applied
        state = json.dumps(law.state())
        decision = law.update(round(true_size + gauge, 4), applied, part=i + 1)
        reading = true_size + gauge
        if decision.action == "remeasure":
            # screening must not learn anything from the suspect reading
            assert json.dumps(law.state()) == state
            assert decision.compensation_next == before
            decision = law.update(true_size, applied, part=i + 1, remeasured=True)
            reading = true_size
        issued.append(decision.compensation_next)
        out.append((round(reading, 4), before, decision))
    return out


@ALL
@given(parts=PARTS)
@settings(max_examples=60, deadline=None)
def test_limits_dead_band_and_resolution(name: str, parts: list) -> None:
    law = LAWS[name](SETTINGS)
    # the profile's e_lim, or the law's own band, never wider (robust's default: none)
    band = Decimal(repr(law.dead_band()))
    assert band <= Decimal(repr(SETTINGS.e_lim))
    for reading, before, decision in drive(law, parts):
        assert decision.action in ACTIONS and decision.action != "remeasure"
        nxt = Decimal(repr(decision.compensation_next))
        # the X offset is a whole number of resolution steps
        assert nxt % STEP == 0
        # c_max per part: the program changes by at most c_max from the one running
        assert abs(nxt - Decimal(repr(before))) <= Decimal("0.01")
        # never beyond com_limit
        assert abs(nxt) <= Decimal("0.05")
        # nothing changes inside the dead band
        if abs(Decimal(repr(SETTINGS.desired)) - Decimal(repr(reading))) <= band:
            assert decision.action == "hold"
            assert decision.compensation_next == before


@pytest.mark.slow
@ALL
@given(parts=PARTS)
@settings(max_examples=40, deadline=None)
def test_deterministic(name: str, parts: list) -> None:
    first = drive(LAWS[name](SETTINGS), parts)
    second = drive(LAWS[name](SETTINGS), parts)
    assert [d.to_dict() for _, _, d in first] == [d.to_dict() for _, _, d in second]


@pytest.mark.slow
@ALL
@given(parts=PARTS, data=st.data())
@settings(max_examples=40, deadline=None)
def test_save_and_restore_anywhere_changes_nothing(name: str, parts: list, data) -> None:
    cut = data.draw(st.integers(0, len(parts)), label="cut")
    whole = LAWS[name](SETTINGS)
    expected = [d.to_dict() for _, _, d in drive(whole, parts)]
    law = LAWS[name](SETTINGS)
    head = drive(law, parts[:cut])
    # the state goes through JSON text, the way the service keeps it on disk
    restored = law_from_state(json.loads(json.dumps(law.state())))
    assert restored.state() == law.state()
    issued = [0.0] + [d.compensation_next for _, _, d in head]
    tail = drive(restored, parts[cut:], issued, first=cut + 1)
    assert [d.to_dict() for _, _, d in head + tail] == expected


@ALL
@pytest.mark.parametrize("queue", [1, 2])
def test_queue_never_brings_back_an_old_program_inside_the_dead_band(name: str, queue: int) -> None:
    """One bad part, then good ones: once corrected, the program stays while parts are good
    (robust given the profile's band: by default it has none)."""
    dims = (9.435,) * 3 + (9.441,) + (9.4355,) * 12
    series = Series(tuple(range(1, len(dims) + 1)), dims, (0.0,) * len(dims))
    law = LAWS[name](SETTINGS, **({"dead_band": 0.003} if name == "robust" else {}))
    rows = replay(series, law, queue=queue).rows
    programs = [r.compensation for r in rows]
    for k, row in enumerate(rows):
        target = k + 1 + queue
        if target < len(rows) and abs(row.error) <= Decimal("0.003"):
            assert programs[target] == programs[target - 1], (k, programs)


EVENT = st.one_of(st.none(), st.none(), st.none(), st.sampled_from(list(EventKind)))


@pytest.mark.slow
@ALL
@given(parts=PARTS, events=st.lists(EVENT, min_size=40, max_size=40), data=st.data())
@settings(max_examples=40, deadline=None)
def test_events_keep_the_limits_and_save_and_restore_exactly(name, parts, events, data):
    """Told events between the parts, any law stays within c_max of the running program, within
    com_limit and on the X resolution, and its state after an event restores bit for bit."""
    cut = data.draw(st.integers(0, len(parts)), label="cut")

    def run(law: Law, restore_at: int | None) -> list:
        issued, out = [0.0], []
        for i, part in enumerate(parts):
            if i == restore_at:
                law = law_from_state(json.loads(json.dumps(law.state())))
            if events[i] is not None:
                before = law.current
                outcome = law.event(events[i], part=i + 1)
                nxt = Decimal(repr(outcome.compensation_next))
                assert nxt % STEP == 0 and abs(nxt) <= Decimal("0.05")
                assert abs(nxt - Decimal(repr(before))) <= Decimal("0.01")
                issued[-1] = outcome.compensation_next  # it replaces the newest program
                law = law_from_state(json.loads(json.dumps(law.state())))
                out.append(outcome)
            out += [d for _, _, d in drive(law, [part], issued, first=i + 1)]
        return out

    assert run(LAWS[name](SETTINGS), None) == run(LAWS[name](SETTINGS), cut)

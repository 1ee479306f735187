"""The `robust` law's own guarantees (the ones every law keeps are in test_laws_properties)."""

from __future__ import annotations

import json
import math
import random
from decimal import Decimal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncpost.errors import BadInput
from ncpost.laws import LAWS, Settings, law_from_state, make_law
from ncpost.process_events import EventKind
from ncpost.profile import load_profile
from ncpost.sim.replay import replay
from ncpost.sim.series import Series

SETTINGS = Settings()
DESIRED = SETTINGS.desired
Robust = LAWS["robust"]

# a steady process: good parts scattered by up to 1 um around an offset inside the dead band
STEADY = st.lists(st.floats(-0.001, 0.001).map(lambda x: round(x, 4)), min_size=5, max_size=30)
OFFSET = st.floats(-0.002, 0.002).map(lambda x: round(x, 4))


def series(dims: list[float], gauge: list[float] | None = None) -> Series:
    n = len(dims)
    return Series(tuple(range(1, n + 1)), tuple(dims), tuple(gauge or [0.0] * n))


def test_registered_with_documented_defaults() -> None:
    law = make_law(load_profile(), "robust")
    assert law.name == "robust" and type(law) is Robust
    assert law.params == {"noise": 0.001, "drift": 0.001, "spread": 3.0, "filters": 3.0,
                          "forget": 0.9, "g": 1.0, "g_sd": 0.9, "gate": 3.0, "trend": 0.00005,
                          "rate_sd": 0.0005, "dead_band": 0.0, "reset_lag": 0.0015,
                          "probe": 0.0005, "dress_sd": 0.002}
    # three random-walk filters and a fourth with the slowest drift that also follows a rate
    assert law.drifts() == pytest.approx([0.001 / 3, 0.001, 0.003, 0.001 / 3])
    assert [t for _, t in law.models()] == [0.0, 0.0, 0.0, 0.00005]
    assert len(Robust(SETTINGS, trend=0).models()) == 3
    assert all(p.help for p in Robust.PARAMS.values())


@pytest.mark.parametrize(("band", "expected"), [(None, 0.0), (0.001, 0.001), (0.003, 0.003),
                                              (0.01, 0.003)])
def test_its_own_dead_band_never_wider_than_the_profiles(band, expected) -> None:
    law = Robust(SETTINGS, **({} if band is None else {"dead_band": band}))
    assert law.dead_band() == expected


@given(offset=st.floats(0.0003, 0.003).map(lambda x: round(x, 4)), sign=st.sampled_from([1, -1]))
@settings(max_examples=30, deadline=None)
def test_by_default_an_error_inside_the_profiles_band_is_corrected(offset, sign) -> None:
    """The filters weigh the scatter, so there is no band; given the profile's, it holds. (The
    probe, which may move a part that is nearly right either way, is tested on its own.)"""
    reading = round(DESIRED + sign * offset, 4)
    moved = Robust(SETTINGS, probe=0).update(reading, 0.0, part=1)
    assert moved.action == "compensate" and moved.compensation_next * sign < 0
    held = Robust(SETTINGS, dead_band=0.003).update(reading, 0.0, part=1)
    assert (held.action, held.compensation_next) == ("hold", 0.0)


@pytest.mark.parametrize(("params", "key"), [
    ({"noise": 0}, "noise"), ({"drift": -1e-4}, "drift"), ({"g": 0}, "g"),
    ({"g_sd": -0.1}, "g_sd"), ({"gate": 0}, "gate"), ({"lam": 0.5}, "lam"),
    ({"spread": 0.5}, "spread"), ({"filters": 0}, "filters"), ({"filters": 2.5}, "filters"),
    ({"filters": 10}, "filters"), ({"forget": 0}, "forget"), ({"forget": 1.1}, "forget"),
    ({"trend": -1e-5}, "trend"), ({"rate_sd": -1e-4}, "rate_sd"),
    ({"dead_band": -1e-4}, "dead_band"),
])
def test_bad_params_are_named(params: dict, key: str) -> None:
    with pytest.raises(BadInput) as info:
        Robust(SETTINGS, **params)
    assert info.value.key == key


@pytest.mark.slow
@given(steady=STEADY, offset=OFFSET, outlier=st.floats(0.010, 0.030), data=st.data())
@settings(max_examples=80, deadline=None)
def test_a_gauge_outlier_is_re_measured_and_never_learned(steady, offset, outlier, data) -> None:
    """Chips on a good part: the law asks again, and then does exactly what it would have done
    had the gauge read the true size the first time (the outlier is never learned)."""
    sign = data.draw(st.sampled_from([1, -1]), label="sign")
    law, twin = Robust(SETTINGS), Robust(SETTINGS)
    for x in steady:  # closed loop at the profile's gain: each part ground with the last program
        reading = round(DESIRED + offset + x + law.current, 4)
        law.update(reading)
        twin.update(reading)
    before = law.state()
    true_size = round(DESIRED + offset + law.current, 4)
    first = law.update(round(true_size + sign * outlier, 4))
    assert first.action == "remeasure"
    assert first.compensation_next == before["current"]
    assert law.state() == before
    second = law.update(true_size, remeasured=True)
    assert second == twin.update(true_size)
    assert law.state() == twin.state()


@pytest.mark.slow
@given(steady=STEADY, step=st.floats(0.008, 0.015), sign=st.sampled_from([1, -1]))
@settings(max_examples=80, deadline=None)
def test_a_confirmed_step_is_corrected_at_once(steady, step, sign) -> None:
    """A real 8-15 um step, confirmed by the re-measure, is mostly corrected on the next part."""
    law = Robust(SETTINGS)
    for x in steady:  # closed loop at the profile's gain: each part ground with the last program
        law.update(round(DESIRED + x + law.current, 4))
    running = law.current
    size = round(DESIRED + sign * step + running, 4)
    assert law.update(size).action == "remeasure"
    decision = law.update(size, remeasured=True)
    assert decision.action in ("compensate", "limit")
    # at least the cautious share 1/(1+g_sd^2) of the step, never more than all of it
    moved = -sign * (decision.compensation_next - running)
    g_sd = Robust.PARAMS["g_sd"].default
    assert step / (1 + g_sd**2) - 0.0011 <= moved <= step + 0.0003


@pytest.mark.parametrize("gain", [0.5, 2.0])
def test_learns_the_real_gain_from_its_own_moves(gain: float) -> None:
    """After a step on a plant that moves `gain` times what the profile says."""
    dims = [DESIRED] * 5 + [DESIRED + 0.010] * 25
    law = Robust(SETTINGS)
    result = replay(series(dims), law, gain=gain)
    estimate = law.estimate()
    assert estimate is not None and estimate[1] == pytest.approx(gain, rel=0.2)
    # the loop settles: the last 15 parts are all in tolerance
    assert all(row.in_tolerance for row in result.rows[-15:])


def quiet_run(gain: float, seed: int, **params: float) -> Robust:
    """50 parts of a steady process (an offset of 1 um sigma, 1 um scatter) at `gain`."""
    rng = random.Random(seed)
    offset = rng.gauss(0.0, 0.001)
    dims = [round(DESIRED + offset + rng.gauss(0.0, 0.001), 4) for _ in range(50)]
    law = Robust(SETTINGS, **params)
    replay(series(dims), law, gain=gain)
    return law


@pytest.mark.slow
@pytest.mark.parametrize(("gain", "bound"), [(0.5, 2.5), (1.0, 1.7), (2.0, 1.3)])
def test_a_quiet_stretch_biases_the_gain_less(gain: float, bound: float) -> None:
    """In a quiet stretch the only moves chase the scatter, and the gain learned from them comes
    out too big (closed-loop bias); the probe, a move chosen before the reading, cuts it. Mean
    learned / true gain over 30 draws: 2.28 / 1.55 / 1.11 at gains 0.5 / 1 / 2, against 2.82 /
    1.82 / 1.15 without the probe. Reduced, not removed (docs/bench.md)."""
    ratios = [quiet_run(gain, seed).estimate()[1] / gain for seed in range(30)]
    assert sum(ratios) / len(ratios) < bound
    unprobed = [quiet_run(gain, seed, probe=0).estimate()[1] / gain for seed in range(30)]
    assert sum(ratios) < sum(unprobed)


def test_the_probe_alternates_in_a_quiet_stretch_only() -> None:
    """Where the part is about where it should be the program moves down and up by the probe,
    part by part; without the probe it holds. A part far off is corrected (about) as without."""
    law, plain = Robust(SETTINGS), Robust(SETTINGS, probe=0)
    programs = [0.0]
    for _ in range(6):
        decision, held = law.update(DESIRED + 0.0001), plain.update(DESIRED + 0.0001)
        assert held.compensation_next == 0.0 and "probe" in decision.reason
        programs.append(decision.compensation_next)
    steps = [b - a for a, b in zip(programs, programs[1:], strict=False)]
    assert all(x * y < 0 for x, y in zip(steps, steps[1:], strict=False))
    assert all(abs(x) >= 0.0006 for x in steps)
    far, far_plain = law.update(DESIRED + 0.008), plain.update(DESIRED + 0.008)
    assert "probe" not in far.reason
    assert far.compensation_next == pytest.approx(far_plain.compensation_next, abs=0.0015)


@pytest.mark.slow
@given(readings=st.lists(st.tuples(st.floats(-0.03, 0.03), st.integers(0, 2)), min_size=1,
                         max_size=40))
@settings(max_examples=80, deadline=None)
def test_gain_stays_in_bounds_and_covariance_stays_valid(readings) -> None:
    law = Robust(SETTINGS)
    issued = [0.0]
    for offset, back in readings:
        applied = issued[max(0, len(issued) - 1 - back)]
        reading = round(DESIRED + offset, 4)
        decision = law.update(reading, applied)
        if decision.action == "remeasure":
            decision = law.update(reading, applied, remeasured=True)
        issued.append(decision.compensation_next)
        assert law.weights and sum(law.weights) == pytest.approx(1.0)
        assert all(w >= 0 for w in law.weights)
        for f in law.bank:
            gain, cov = f[2], [[f[3], f[4], f[5]], [f[4], f[6], f[7]], [f[5], f[7], f[8]]]
            assert 0.25 <= gain <= 4.0
            assert all(cov[i][i] >= 0 for i in range(3))
            for i in range(3):
                for j in range(i):
                    assert cov[i][j] ** 2 <= cov[i][i] * cov[j][j] * (1 + 1e-9) + 1e-24
            assert all(math.isfinite(v) for v in f)


def test_state_is_plain_json_and_exact() -> None:
    law = Robust(SETTINGS)
    replay(series([9.431, 9.4412, 9.4387, 9.452, 9.4355]), law, gain=1.7)
    state = law.state()
    assert set(state["own"]) == {"bank", "weights", "learn_from", "fresh", "fresh_count", "since",
                                 "gain", "resets", "told"}
    assert len(state["own"]["bank"]) == 4 and len(state["own"]["weights"]) == 4
    assert all(len(f) == 9 for f in state["own"]["bank"])
    text = json.dumps(state)
    again = law_from_state(json.loads(text))
    assert json.dumps(again.state()) == text
    assert again.update(9.4391).to_dict() == law.update(9.4391).to_dict()


def test_a_reading_the_filter_cannot_use_holds_and_keeps_the_state() -> None:
    law = Robust(SETTINGS)
    law.update(9.436)
    before = law.state()
    decision = law.update(1e200, remeasured=True)
    assert decision.action == "alarm"
    assert decision.compensation_next == before["current"]
    assert law.state()["own"] == before["own"]


@pytest.mark.parametrize(("step", "rate", "winner"), [(0.0, 0.0, 0), (0.003, 0.0, 2),
                                                    (0.0, 0.0003, 3)])
def test_the_bank_weights_the_filter_whose_drift_fits(step: float, rate: float,
                                                      winner: int) -> None:
    """A steady process makes a slow filter the likeliest, a 3 um per part walk the fastest,
    a steady 0.3 um per part wear the one with a rate."""
    rng = random.Random(5)
    level, dims = 0.0, []
    for _ in range(60):
        dims.append(round(DESIRED + level + rng.gauss(0.0, 0.001), 4))
        level += rng.gauss(rate, step)
    law = Robust(SETTINGS)
    replay(series(dims), law)
    assert max(range(4), key=lambda i: law.weights[i]) in ((0, 3) if winner == 0 else (winner,))
    # steady: the slowest filter and the one with a rate (which finds a rate near 0) share it
    assert law.weights[winner] + (law.weights[3] if winner == 0 else 0.0) > 0.5
    if winner == 0:
        assert max(range(3), key=lambda i: law.weights[i]) == 0


# --- process events --------------------------------------------------------------------------
def sawtooth(offsets: list[float], interval: int, rate: float) -> tuple[list[float], dict]:
    """Noise-free wear: each interval starts at its offset and rises by `rate` per part."""
    dims = [DESIRED + offsets[k // interval] + rate * (k % interval)
            for k in range(interval * len(offsets))]
    return dims, {k: "dress" for k in range(interval, len(dims), interval)}


def run(dims: list[float], events: dict, law=None, queue: int = 0):
    n = len(dims)
    told = Series(tuple(range(1, n + 1)), tuple(round(d, 4) for d in dims), (0.0,) * n,
                  events=tuple(EventKind(events[k]) if k in events else None for k in range(n)))
    law = law or Robust(SETTINGS)
    return replay(told, law, queue=queue), law


@pytest.mark.slow
@given(offsets=st.lists(st.floats(-0.0015, 0.0015).map(lambda x: round(x, 4)), min_size=3,
                        max_size=3),
       queue=st.integers(0, 2))
@settings(max_examples=30, deadline=None)
def test_told_of_a_dressing_the_part_after_it_is_good(offsets, queue) -> None:
    """8.5 um of wear gone at each dressing: not told, the first part after it is ground with
    the worn-wheel program; told, the law aims at the size after the earlier dressings."""
    dims, events = sawtooth(offsets, 35, 0.00025)
    told, _ = run(dims, events, queue=queue)
    plain, _ = run(dims, {}, queue=queue)
    assert all(told.rows[k].in_tolerance for k in events)
    assert sum(abs(told.rows[k].error) for k in events) < sum(
        abs(plain.rows[k].error) for k in events)


def test_parts_ground_before_the_dressing_are_not_learned() -> None:
    """With two parts queued, the two measured after the dressing was told were ground before
    it: the filters do not take the worn wheel's sizes for the dressed one's."""
    dims, events = sawtooth([0.0, 0.0], 35, 0.00025)
    law = Robust(SETTINGS)
    for k in range(35):
        law.update(round(dims[k] + law.current, 4), part=k + 1)
    worn = law.current
    law.event(EventKind.DRESS, part=38)
    bank = law.state()["own"]["bank"]
    for k in (35, 36):  # parts 36 and 37, ground before the dressing before part 38
        # far off what the dressed wheel should give, and still not asked again or learned
        decision = law.update(round(dims[34] + 0.005 + worn, 4), worn, part=k + 1)
        assert decision.action != "remeasure" and "not learned" in decision.reason
    assert law.state()["own"]["bank"] == bank
    law.update(round(dims[37] + law.current, 4), part=38)
    assert law.state()["own"]["bank"] != bank


@pytest.mark.parametrize("kind", [EventKind.WHEEL_CHANGE, EventKind.RESTART])
@pytest.mark.parametrize("offset", [0.004, -0.006, 0.014])
def test_a_new_wheel_or_a_restart_is_a_new_process_but_for_the_gain(kind, offset) -> None:
    """The bank and the fresh level are dropped, the gain kept; and the program goes back to
    the master's (as before the first part: nothing is known of the new process), within
    c_max of the one running."""
    result, law = run([DESIRED + offset] * 25, {})
    gain_before = law.estimate()[1:3]
    running = law.current
    assert abs(running + offset) < 0.001  # it had learned the old process
    outcome = law.event(kind, part=26)
    step = SETTINGS.c_max
    assert outcome.compensation_next == pytest.approx(
        0.0 if abs(running) <= step else running + math.copysign(step, -running))
    assert law.bank is None and law.fresh is None
    applied = outcome.compensation_next
    law.update(DESIRED - 0.010, applied, part=26)  # the first reading seeds the bank again
    size, gain, var_gain, _ = law.estimate()
    assert size == pytest.approx(DESIRED - 0.010 - gain * applied)
    assert (gain, var_gain) == pytest.approx(gain_before)


def test_events_survive_a_restart_of_the_service() -> None:
    """Saved and restored between any two steps, the law goes on exactly as if never stopped."""
    dims, events = sawtooth([0.001, -0.001, 0.0005], 35, 0.00025)

    def ground_with(restored: bool) -> list[float]:
        law, programs = Robust(SETTINGS), []
        for k, dim in enumerate(dims):
            if restored:
                law = law_from_state(json.loads(json.dumps(law.state())))
            if k in events:
                law.event(EventKind.DRESS, part=k + 1)
                if restored:
                    law = law_from_state(json.loads(json.dumps(law.state())))
            programs.append(law.current)
            law.update(round(dim + law.current, 4), law.current, part=k + 1)
        return programs

    never_stopped = ground_with(False)
    assert ground_with(True) == never_stopped
    # the dressings moved the program before the dressed part (the events were used)
    assert all(never_stopped[k] != never_stopped[k - 1] for k in events)


# --- resets nobody told of ---------------------------------------------------------------------
def mean_error(result, parts: range) -> float:
    return sum(float(result.rows[k].error) for k in parts) / len(parts)


@pytest.mark.parametrize("queue", [0, 1, 2])
def test_after_an_unannounced_reset_it_aims_behind_the_wear(queue) -> None:
    """Not told, a dressing is a confirmed jump back to where the process started. Once it has
    seen one, the law aims `reset_lag` behind the wear (times how sure it is of the wear's
    direction), so the parts ground with the worn-wheel program at the next one are closer.
    Without the probe: on this noise-free wear it lets the slow filter without a rate take more
    weight, the bank learns a gain of 0.62 instead of 0.73 (true 1) by the first dressing and
    sees that dressing as a jump to -3.2 um, not back to the fresh level (docs/bench.md)."""
    dims, _ = sawtooth([0.0, 0.0, 0.0], 35, 0.00025)
    lagging, law = run(dims, {}, Robust(SETTINGS, probe=0), queue=queue)
    plain, flat = run(dims, {}, Robust(SETTINGS, reset_lag=0, probe=0), queue=queue)
    assert law.resets == flat.resets == 2  # both dressings seen for what they are
    # before the first one: nothing seen, the same programs
    assert [r.compensation for r in lagging.rows[:36]] == [r.compensation for r in plain.rows[:36]]
    # after it: 0.9-1.5 um further behind the wear (it makes parts bigger: the error is negative)
    behind = mean_error(lagging, range(50, 70)) - mean_error(plain, range(50, 70))
    assert -0.0015 <= behind <= -0.0009
    # so the part at the second dressing and those queued behind it are closer by about that
    assert all(abs(lagging.rows[k].error) < abs(plain.rows[k].error) - Decimal("0.0008")
               for k in range(70, 71 + queue))


def test_told_of_the_events_it_never_lags() -> None:
    """A plant that announces events announces its dressings: nothing to hedge against."""
    dims, events = sawtooth([0.0, 0.0, 0.0], 35, 0.00025)
    told, law = run(dims, events, queue=1)
    same, _ = run(dims, events, Robust(SETTINGS, reset_lag=0), queue=1)
    assert law.told and law.resets == 0
    assert told.rows == same.rows


@pytest.mark.parametrize("jump", [0.010, -0.010, 0.006, -0.016])
def test_a_jump_away_from_where_it_started_is_no_reset(jump) -> None:
    """A new set-up or a cold start moves the size away from its fresh level: it is corrected
    as a jump, and it is no reason to lag."""
    dims = [DESIRED + 0.001] * 30 + [DESIRED + 0.001 + jump] * 30
    result, law = run(dims, {})
    assert law.resets == 0
    assert all(r.in_tolerance for r in result.rows[32:])  # c_max: 10 um a part


def test_a_state_saved_before_resets_were_kept_restores_as_nothing_seen() -> None:
    """A service upgraded mid-batch: the saved state has no `resets` or `told` yet."""
    _, law = run([DESIRED + 0.002] * 10, {})
    old = json.loads(json.dumps(law.state()))
    for key in ("resets", "told"):
        del old["own"][key]
    again = law_from_state(old)
    assert (again.resets, again.told) == (0, False)
    assert again.update(DESIRED + 0.001, part=11) == law.update(DESIRED + 0.001, part=11)

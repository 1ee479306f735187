"""`robust` on the full shipped suite, told the process events and not: its counts pinned beside
the causal bound's, and the goals of issue 18 checked.

Counts, never timings. The suite runs at its own plant gains and with every scenario at gain
0.5, 1 and 2 (`ncpost bench --gain G`). Where a goal is not met the test names the scenario and
pins both numbers, so a change for better or worse shows up here, not in a README by hand.
"""

from __future__ import annotations

import pytest

from ncpost.profile import load_profile
from ncpost.sim.bench import (
    BOUND,
    WITHOUT_EVENTS,
    load_scenarios,
    out_of_tolerance,
    run_bench,
    run_limits,
    totals,
)

pytestmark = pytest.mark.slow

COMPENSATING = ("smtilc", "ptype", "pdtype", "ewma", "dewma", "nullband")
T2 = "table2_baseline"
GAINS = (None, 0.5, 1.0, 2.0)  # None: each scenario's own
# the scenarios with process events: wear with dressing, a wheel change, a cold restart
EVENTFUL = ("wheel_wear", "wheel_wear__queue=2", "wheel_change", "restart")


def _counts(text: str) -> dict[str, int]:
    """'a b c ...' in the suite's file name order -> scenario -> count."""
    names = ("gauge_outliers", "paper_impulse", "paper_step", "random_walk", "restart", T2,
             f"{T2}__gain=0.5", f"{T2}__gain=2", f"{T2}__queue=1", "thermal_warmup",
             "wheel_change", "wheel_wear", "wheel_wear__queue=2")
    return dict(zip(names, map(int, text.split()), strict=True))


# gain -> scenario -> bad parts after the first: robust told the events / not told / the bound
WITH_EVENTS = {
    None: _counts("0 2 1 0 1 2 3 1 8 0 1 1 3"),
    0.5: _counts("0 1 2 0 2 3 3 3 10 1 1 2 6"),
    1.0: _counts("0 2 1 0 1 2 2 2 8 0 1 1 3"),
    2.0: _counts("0 2 1 0 1 1 1 1 12 0 0 1 3"),
}
PLAIN = {
    None: _counts("0 2 1 0 2 2 3 1 8 0 3 2 4"),
    0.5: _counts("0 1 2 0 2 3 3 3 10 1 5 3 5"),
    1.0: _counts("0 2 1 0 2 2 2 2 8 0 3 2 4"),
    2.0: _counts("0 2 1 0 1 1 1 1 12 0 2 2 4"),
}
BOUNDS = {
    None: _counts("0 2 1 0 2 1 2 1 9 0 3 2 6"),
    0.5: _counts("0 2 2 0 2 2 2 2 8 1 4 3 7"),
    1.0: _counts("0 2 1 0 2 1 1 1 9 0 3 2 6"),
    2.0: _counts("0 2 1 0 1 1 1 1 7 0 2 2 6"),
}
# total bad parts after the first, every law (told the events; the peers ignore them)
TOTALS = {
    None: {"none": 466, "smtilc": 50, "ptype": 59, "pdtype": 89, "ewma": 68, "dewma": 73,
           "nullband": 57, "robust": 23},
    0.5: {"none": 466, "smtilc": 56, "ptype": 69, "pdtype": 63, "ewma": 87, "dewma": 69,
          "nullband": 70, "robust": 34},
    1.0: {"none": 466, "smtilc": 50, "ptype": 53, "pdtype": 41, "ewma": 59, "dewma": 72,
          "nullband": 51, "robust": 23},
    2.0: {"none": 466, "smtilc": 121, "ptype": 82, "pdtype": 686, "ewma": 73, "dewma": 174,
          "nullband": 102, "robust": 23},
}
# where robust told the events has more bad parts than the best peer: (robust, best peer);
# paper_impulse: provably unavoidable together with paper_step's 1 (docs/bench.md). The
# restart is no longer here: it had 2 against 1 while the gain robust learned in the warm
# stretch was 1.93 (closed-loop bias; true 1); probing in quiet stretches brings it to 1.22
MORE_WITH_EVENTS = {
    None: {"paper_impulse": (2, 1)},
    0.5: {},
    1.0: {"paper_impulse": (2, 1)},
    2.0: {},
}
# the same for robust not told the events: the restart costs it the second cold part, since
# the program it ran warm (-1.2 um) limits, through c_max, the move after the first cold part
MORE_PLAIN = {
    None: {"paper_impulse": (2, 1), "restart": (2, 1)},
    0.5: {},
    1.0: {"paper_impulse": (2, 1), "restart": (2, 1)},
    2.0: {},
}


@pytest.fixture(scope="module")
def results() -> dict:
    scenarios = load_scenarios()
    profile = load_profile()
    return {gain: (run_bench(scenarios, profile, gain=gain),
                   run_limits(scenarios, profile, gain=gain)) for gain in GAINS}


def _bad(rows: dict, law: str) -> dict[str, int]:
    return {name: out_of_tolerance(row[law]) for name, row in rows.items()}


@pytest.mark.parametrize("gain", GAINS)
def test_counts_are_pinned(results: dict, gain) -> None:
    laws, limits = results[gain]
    assert _bad(laws, "robust") == WITH_EVENTS[gain]
    assert _bad(limits, WITHOUT_EVENTS) == PLAIN[gain]
    assert _bad(limits, BOUND) == BOUNDS[gain]
    assert totals(laws) == TOTALS[gain]


@pytest.mark.parametrize("gain", GAINS)
def test_the_peers_ignore_events(gain) -> None:
    scenarios = [s for s in load_scenarios() if s.name in EVENTFUL]
    told = run_bench(scenarios, load_profile(), laws=COMPENSATING, gain=gain)
    assert run_bench(scenarios, load_profile(), laws=COMPENSATING, gain=gain,
                     events=False) == told


@pytest.mark.parametrize("gain", GAINS)
def test_strictly_fewer_bad_parts_than_every_law_in_total(results: dict, gain) -> None:
    """Told the events or not, at every gain."""
    laws, limits = results[gain]
    total = totals(laws)
    peers = [count for law, count in total.items() if law != "robust"]
    assert total["robust"] < min(peers)
    assert totals(limits)[WITHOUT_EVENTS] < min(peers)


@pytest.mark.parametrize("gain", GAINS)
def test_no_more_bad_parts_than_the_best_peer_except_where_documented(results, gain) -> None:
    laws, limits = results[gain]
    for robust, pinned in ((_bad(laws, "robust"), MORE_WITH_EVENTS[gain]),
                           (_bad(limits, WITHOUT_EVENTS), MORE_PLAIN[gain])):
        worse = {}
        for name, row in laws.items():
            best = min(out_of_tolerance(row[law]) for law in COMPENSATING)
            if robust[name] > best:
                worse[name] = (robust[name], best)
        assert worse == pinned
    # the goal not told: within one part of the best peer on every scenario
    assert all(robust - best <= 1 for robust, best in MORE_PLAIN[gain].values())
    # the goal told the events: no more than the best peer on every eventful scenario
    assert not any(n in EVENTFUL for n in MORE_WITH_EVENTS[gain])


@pytest.mark.parametrize("gain", GAINS)
def test_against_the_causal_bound(results, gain) -> None:
    """Told the events robust beats the bound on the dressing scenarios (it knows the dressing
    before the part is ground; the bound only learns it from that part)."""
    laws, limits = results[gain]
    bound = _bad(limits, BOUND)
    told = _bad(laws, "robust")
    assert told["wheel_wear"] < bound["wheel_wear"]
    assert sum(told[n] for n in EVENTFUL) < sum(bound[n] for n in EVENTFUL)
    plain, limit = totals(limits)[WITHOUT_EVENTS], totals(limits)[BOUND]
    # the goal: at most 1.25 times the bound at every gain (at gain 2: 27 against 24)
    assert plain <= 1.25 * limit
    assert totals(laws)["robust"] <= 1.25 * limit

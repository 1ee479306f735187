"""Every law on fresh draws of the suite's generated scenarios: a check against overfitting.

The shipped suite is one draw of each model (fixed seeds). This runs the same six models
(wheel wear, thermal warm-up, gauge outliers, random walk, wheel change, restart) with other
seeds, at plant gains 0.5, 1 and 2 and with 0, 1 and 2 parts in the queue, and prints each
law's bad parts after the first, summed (the laws told the process events, and `robust` also
not told them, and the bench's causal bound), and, for every compensating law, how often on a
single run it has no more bad parts than the best of the other compensating laws and a largest
error no bigger than the paper's law (`smtilc`).

    .venv/bin/python bench/bench_fresh_seeds.py [--seeds 100:115] [--scatter 0.001]
        [--gains 0.5,1,2] [--queues 0,1,2] [--models restart,wheel_wear]
"""

from __future__ import annotations

import argparse
from collections import defaultdict

from ncpost.laws import LAWS
from ncpost.profile import load_profile
from ncpost.sim import scenarios
from ncpost.sim.bench import (
    BOUND,
    WITHOUT_EVENTS,
    Scenario,
    bench_law,
    bound_result,
    out_of_tolerance,
)
from ncpost.sim.replay import replay

MODELS = {
    "wheel_wear": scenarios.wheel_wear,
    "thermal_warmup": scenarios.thermal_warmup,
    "gauge_outliers": scenarios.gauge_outliers,
    "random_walk": scenarios.random_walk,
    "wheel_change": scenarios.wheel_change,
    "restart": scenarios.restart,
}
COLUMNS = (*LAWS, WITHOUT_EVENTS, BOUND)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="100:115", help="range first:last (last excluded)")
    parser.add_argument("--scatter", type=float, default=scenarios.SCATTER,
                        help="part-to-part scatter of the generated series, mm")
    parser.add_argument("--gains", default="0.5,1,2", help="plant gains, comma separated")
    parser.add_argument("--queues", default="0,1,2", help="parts in the queue, comma separated")
    parser.add_argument("--models", default=",".join(MODELS),
                        help="the generated models, comma separated")
    args = parser.parse_args()
    chosen = args.models.split(",")
    unknown = [name for name in chosen if name not in MODELS]
    if unknown:
        parser.error(f"unknown model {unknown[0]!r}; the models: {', '.join(MODELS)}")
    gains = [float(g) for g in args.gains.split(",")]
    queues = [int(q) for q in args.queues.split(",")]
    first, last = (int(x) for x in args.seeds.split(":"))
    scenarios.SCATTER = args.scatter
    profile = load_profile()
    compensating = [law for law in LAWS if law != "none"]
    total: dict[str, int] = defaultdict(int)
    by_model: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    no_worse: dict[str, int] = defaultdict(int)
    max_ok: dict[str, int] = defaultdict(int)
    runs = 0
    for model in chosen:
        make = MODELS[model]
        for seed in range(first, last):
            series = make(seed=seed)
            for gain in gains:
                for queue in queues:
                    bad, largest = {}, {}
                    for law in COLUMNS:
                        if law == BOUND:
                            result = bound_result(Scenario(model, series, gain, queue), profile)
                        else:
                            result = replay(series, bench_law(profile, law.split()[0]),
                                            gain=gain, queue=queue, events=law in LAWS)
                        summary = result.summary()
                        bad[law] = out_of_tolerance(summary)
                        largest[law] = summary["max_abs_error_after_first"]
                        total[law] += bad[law]
                        by_model[model][law] += bad[law]
                    runs += 1
                    for law in compensating:
                        others = (bad[o] for o in compensating if o != law)
                        no_worse[law] += bad[law] <= min(others)
                        max_ok[law] += largest[law] <= largest["smtilc"]
    print(f"seeds {first}..{last - 1}, scatter {args.scatter * 1000:g} um, gains {args.gains}, "
          f"queues {args.queues}: {runs} runs per law")
    names = {WITHOUT_EVENTS: "w/o ev.", BOUND: BOUND}
    print(f"{'bad parts after the first':28s}"
          + "".join(f"{names.get(law, law):>9s}" for law in COLUMNS))
    for model, row in by_model.items():
        print(f"{model:28s}" + "".join(f"{row[law]:9d}" for law in COLUMNS))
    print(f"{'total':28s}" + "".join(f"{total[law]:9d}" for law in COLUMNS))
    print(f"{'runs no worse than the best other':28s}{'':9s}"
          + "".join(f"{no_worse[law]:9d}" for law in compensating))
    print(f"{'runs largest error <= smtilc':28s}{'':9s}"
          + "".join(f"{max_ok[law]:9d}" for law in compensating))


if __name__ == "__main__":
    main()

"""How long `ncpost bench` takes: every law on the shipped suite, in process and as a command.

    .venv/bin/python bench/bench_suite.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from ncpost.laws import LAWS
from ncpost.profile import load_profile
from ncpost.sim.bench import load_scenarios, run_bench


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    scenarios = load_scenarios()
    profile = load_profile()
    parts = sum(len(s.series) for s in scenarios) * len(LAWS)
    runs = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        run_bench(scenarios, profile)
        runs.append(time.perf_counter() - start)
    best = min(runs)
    print(f"run_bench: {len(scenarios)} scenarios x {len(LAWS)} laws = {parts} parts replayed")
    print(f"  best {best * 1000:.0f} ms, median {statistics.median(runs) * 1000:.0f} ms, "
          f"{best / parts * 1e6:.1f} us per part")
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ncpost", "bench", "--json"], check=True,
                   stdout=subprocess.DEVNULL)
    print(f"ncpost bench --json (whole command, one run): "
          f"{(time.perf_counter() - start) * 1000:.0f} ms")


if __name__ == "__main__":
    main()

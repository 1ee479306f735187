"""The bench's scenario suite: each a plain series CSV, written by this generator with fixed seeds.

Every scenario is a physical story about an insert grinder (the paper's machine: desired
9.435 mm, tolerance 0.005 mm), not a pattern picked to favour one law. The models and their
numbers were fixed before the `robust` law was designed, and the law was never allowed to change
them (`wheel_change` and `restart` were added with the process events, before `robust` used
them). Each CSV holds what each part would measure with no compensation (`dimension`), where the
gauge misreads the transient error of the first reading (`gauge_error`), the process events the
machine knows (`event`: a dressing, a wheel change, a cold restart before that part), and for the
generated models the size without the part scatter (`noise_free`, what the bench's causal
bound is told).

A scenario can also say how the plant differs from the profile, in its file name: the stem is
`NAME` followed by any of `__gain=G` (the X axis moves G times what the profile says) and
`__queue=Q` (Q parts wait between grinder and gauge), e.g. `table2_baseline__gain=0.5.csv`.
Without them a series runs with gain 1 and queue 0, so any folder of series CSVs is a suite.

Scenarios of several features per part (a `feature` column, docs/interface.md 3.4) are kept
apart, in `ncpost/data/feature_scenarios/`: the bench runs one feature's law per series, and
`ncpost replay --feature`, `ncpost demo --scenario` and the report take them.

Regenerate the shipped suite (the files are committed; a test checks they match):

    python -m ncpost.sim.scenarios [DIR [FEATURE_DIR]]
"""

from __future__ import annotations

import math
import random
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ncpost.process_events import EventKind
from ncpost.sim.series import Series, load_series, write_feature_series, write_series

DESIRED = 9.435
# Part-to-part scatter of a precision grinder at the gauge: 1 um (Table 2's steady stretch,
# parts 21-42, scatters by about that much around its mean).
SCATTER = 0.001
DIGITS = 4  # the ND 28x counter shows 0.1 um


def _data(name: str) -> Series:
    return load_series(Path(str(resources.files("ncpost") / "data" / name)))


def _series(dimension: list[float], gauge_error: list[float] | None = None, *,
            noise_free: list[float], events: dict[int, EventKind] | None = None) -> Series:
    """Parts 1..n; `events` by 0-based index of the part they came before."""
    n = len(dimension)
    errors = gauge_error or [0.0] * n
    return Series(
        tuple(range(1, n + 1)),
        tuple(round(d, DIGITS) for d in dimension),
        tuple(round(e, DIGITS) for e in errors),
        events=tuple((events or {}).get(k) for k in range(n)) if events else (),
        noise_free=tuple(round(d, DIGITS) for d in noise_free),
    )


def _sawtooth(rng: random.Random, parts: int, interval: int, rate: float,
              set_up_sd: float) -> list[float]:
    """Noise-free sizes of a wheel that wears by `rate` per part and is dressed every
    `interval` parts, from its first part on, each time to a fresh offset N(0, set_up_sd)."""
    sizes: list[float] = []
    offset = 0.0
    for k in range(parts):
        if k % interval == 0:
            offset = rng.gauss(0.0, set_up_sd)
        sizes.append(DESIRED + offset + rate * (k % interval))
    return sizes


def wheel_wear(seed: int = 11, parts: int = 120) -> Series:
    """A blunting wheel makes each part bigger; dressing every 35 parts resets it, not exactly.

    Between dressings the wheel wears and blunts, the grinding force and the feed system's
    deflection grow, and the size rises by 0.25 um per part (8.75 um over a dressing interval).
    Dressing re-references the wheel, so the size drops back, but the dressed amount is only
    known to within the dresser's repeatability: each interval starts at a fresh offset drawn
    from N(0, 2 um) (the first one is the set-up offset).
    """
    rng = random.Random(seed)
    interval, rate = 35, 0.00025
    truth: list[float] = []
    dims: list[float] = []
    offset = 0.0
    for k in range(parts):
        if k % interval == 0:
            offset = rng.gauss(0.0, 0.002)
        truth.append(DESIRED + offset + rate * (k % interval))
        dims.append(truth[-1] + rng.gauss(0.0, SCATTER))
    dressed = {k: EventKind.DRESS for k in range(interval, parts, interval)}
    return _series(dims, noise_free=truth, events=dressed)


def wheel_change(seed: int = 15, parts: int = 120) -> Series:
    """The wearing wheel of `wheel_wear`, dressed every 35 parts, is replaced after part 60.

    The new wheel is referenced by touching off, to within N(0, 5 um), and as a fresh wheel
    it wears faster, 0.4 um per part; it is dressed every 35 parts from its first part on.
    """
    rng = random.Random(seed)
    old = _sawtooth(rng, 60, 35, 0.00025, set_up_sd=0.002)
    new = _sawtooth(rng, parts - 60, 35, 0.0004, set_up_sd=0.005)
    dims = [size + rng.gauss(0.0, SCATTER) for size in old + new]
    events = {k: EventKind.DRESS for k in (35, 95)} | {60: EventKind.WHEEL_CHANGE}
    return _series(dims, noise_free=old + new, events=events)


def restart(seed: int = 16, parts: int = 110) -> Series:
    """A warm machine is stopped after part 50 and cold-started: the warm-up of
    `thermal_warmup` again (15 um undersize, time constant 12 parts) from part 51 on.

    Warm, the size sits 1 um above the target with the set-up the law has learned.
    """
    rng = random.Random(seed)
    tau, start, warm = 12.0, -0.016, 0.001
    truth = [DESIRED + warm + (start * math.exp(-(k - 50) / tau) if k >= 50 else 0.0)
             for k in range(parts)]
    dims = [size + rng.gauss(0.0, SCATTER) for size in truth]
    return _series(dims, noise_free=truth, events={50: EventKind.RESTART})


def thermal_warmup(seed: int = 12, parts: int = 100) -> Series:
    """A cold machine: spindle and ball screw grow as they warm, first-order, over ~12 parts.

    The first part is 15 um undersize; the error decays with a time constant of 12 parts to a
    warm steady state 1 um above the target (set-up was done on a warm machine yesterday).
    """
    rng = random.Random(seed)
    tau, start, warm = 12.0, -0.016, 0.001
    truth = [DESIRED + warm + start * math.exp(-k / tau) for k in range(parts)]
    dims = [size + rng.gauss(0.0, SCATTER) for size in truth]
    return _series(dims, noise_free=truth)


def gauge_outliers(seed: int = 13, parts: int = 100, count: int = 6) -> Series:
    """Chips or a coolant film on the part: a few first readings 10-30 um too big.

    The process itself is steady with a 4 um set-up offset. On `count` parts (never the
    first) the gauge's first reading is off by 10-30 um, always upward (matter between probe
    and part can only add); a second reading of the cleaned part is true.
    """
    rng = random.Random(seed)
    dims = [DESIRED + 0.004 + rng.gauss(0.0, SCATTER) for _ in range(parts)]
    errors = [0.0] * parts
    for k in rng.sample(range(1, parts), count):
        errors[k] = rng.uniform(0.010, 0.030)
    return _series(dims, errors, noise_free=[DESIRED + 0.004] * parts)


def random_walk(seed: int = 14, parts: int = 120) -> Series:
    """A size that wanders: the sum of small unmodelled thermal and wear changes.

    A random walk with steps N(0, 0.7 um) per part under the 1 um part scatter.
    """
    rng = random.Random(seed)
    level = 0.0
    dims: list[float] = []
    truth: list[float] = []
    for _ in range(parts):
        truth.append(DESIRED + level)
        dims.append(truth[-1] + rng.gauss(0.0, SCATTER))
        level += rng.gauss(0.0, 0.0007)
    return _series(dims, noise_free=truth)


@dataclass(frozen=True)
class Spec:
    """One scenario file: its stem (name plus plant suffixes) and how its series is made."""

    stem: str
    make: Callable[[], Series]
    story: str


SUITE: tuple[Spec, ...] = (
    Spec("table2_baseline", lambda: _data("table2_baseline.csv"),
         "the paper's Table 2, column 2: 68 inserts ground without compensation"),
    Spec("paper_step", lambda: _data("paper_step.csv"),
         "section 4.1: a 10 um step from part 15 on"),
    Spec("paper_impulse", lambda: _data("paper_impulse.csv"),
         "section 4.1: a 10 um impulse on part 15 only (a true size, not a misreading)"),
    Spec("wheel_wear", wheel_wear, wheel_wear.__doc__.splitlines()[0]),
    Spec("thermal_warmup", thermal_warmup, thermal_warmup.__doc__.splitlines()[0]),
    Spec("gauge_outliers", gauge_outliers, gauge_outliers.__doc__.splitlines()[0]),
    Spec("random_walk", random_walk, random_walk.__doc__.splitlines()[0]),
    Spec("wheel_change", wheel_change, wheel_change.__doc__.splitlines()[0]),
    Spec("restart", restart, restart.__doc__.splitlines()[0]),
    Spec("table2_baseline__gain=0.5", lambda: _data("table2_baseline.csv"),
         "Table 2 with an axis that moves half what the profile says (soft feed system)"),
    Spec("table2_baseline__gain=2", lambda: _data("table2_baseline.csv"),
         "Table 2 with an axis that moves twice what the profile says (radius/diameter mix-up)"),
    Spec("table2_baseline__queue=1", lambda: _data("table2_baseline.csv"),
         "Table 2 with one part waiting between grinder and gauge"),
    Spec("wheel_wear__queue=2", wheel_wear,
         "the wheel wear scenario with two parts waiting between grinder and gauge"),
)


def stepped_shaft(seed: int = 21, parts: int = 60) -> dict[str, Series]:
    """A stepped shaft: three diameters plunge-ground with one wheel, each gauged by its own
    channel, each with its own disturbance (machine_profiles/stepped_shaft_fanuc.toml).

    od1 (20 mm) comes from a cold machine: 12 um undersize at the start, warming up with a time
    constant of 10 parts to 1 um over. od2 (25 mm) is steady 3 um over, but its gauge channel
    sees chips in the shoulder's undercut: on 4 parts (never the first) the first reading is
    10-25 um too big, a second reading is true. od3 (30 mm, the bearing seat, tolerance 8 um)
    is steady until the steady rest is re-set after part 30: from part 31 on it is 9 um
    bigger. Each has the 1 um part scatter.
    """
    rng = random.Random(seed)
    sizes = {"od1": 20.0, "od2": 25.0, "od3": 30.0}
    truth = {
        "od1": [sizes["od1"] + 0.001 - 0.013 * math.exp(-k / 10.0) for k in range(parts)],
        "od2": [sizes["od2"] + 0.003] * parts,
        "od3": [sizes["od3"] + (0.009 if k >= 30 else 0.0) for k in range(parts)],
    }
    errors = {name: [0.0] * parts for name in sizes}
    for k in rng.sample(range(1, parts), 4):
        errors["od2"][k] = rng.uniform(0.010, 0.025)
    found = {}
    for name in sizes:
        dims = [size + rng.gauss(0.0, SCATTER) for size in truth[name]]
        found[name] = _series(dims, errors[name], noise_free=truth[name])
    return found


@dataclass(frozen=True)
class FeatureSpec:
    """A scenario of several features per part: its name and how its series are made."""

    stem: str
    make: Callable[[], dict[str, Series]]
    story: str


FEATURE_SUITE: tuple[FeatureSpec, ...] = (
    FeatureSpec("stepped_shaft", stepped_shaft, stepped_shaft.__doc__.splitlines()[0]),
)


def default_dir() -> Path:
    return Path(str(resources.files("ncpost") / "data" / "scenarios"))


def feature_dir() -> Path:
    return Path(str(resources.files("ncpost") / "data" / "feature_scenarios"))


def generate_features(directory: str | Path | None = None) -> list[Path]:
    """Write every scenario of several features into `directory` (default: the package's)."""
    return _write_suite(directory or feature_dir(), FEATURE_SUITE, write_feature_series)


def generate(directory: str | Path | None = None) -> list[Path]:
    """Write every scenario of the suite into `directory` (default: the package's own)."""
    return _write_suite(directory or default_dir(), SUITE, write_series)


def _write_suite(directory: str | Path, specs: tuple[Any, ...],
                 write: Callable[[Path, Any], None]) -> list[Path]:
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for spec in specs:
        path = folder / f"{spec.stem}.csv"
        write(path, spec.make())
        written.append(path)
    return written


if __name__ == "__main__":
    for written_path in [*generate(sys.argv[1] if len(sys.argv) > 1 else None),
                         *generate_features(sys.argv[2] if len(sys.argv) > 2 else None)]:
        print(written_path)

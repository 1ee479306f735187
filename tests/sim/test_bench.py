"""`ncpost bench`: the scenario files, the JSON's contract shape, the table, bad folders."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from ncpost.errors import BadInput
from ncpost.laws import LAWS, make_law
from ncpost.profile import load_profile
from ncpost.sim.bench import (
    BOUND,
    WITHOUT_EVENTS,
    Scenario,
    bound_result,
    load_scenarios,
    multiple,
    plant_of,
    run_bench,
    run_limits,
    table,
)
from ncpost.sim.replay import replay
from ncpost.sim.scenarios import SUITE, default_dir, generate
from ncpost.sim.series import Series, load_series, write_series

SHORT = 25  # parts of each scenario in the quick runs


@pytest.fixture(autouse=True)
def wide_table(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench's table at 200 columns, so no row wraps (`cli` runs the command here)."""
    monkeypatch.setenv("COLUMNS", "200")


@pytest.fixture(scope="module")
def short_suite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped suite cut to its first SHORT parts, same file names (so same plants)."""
    folder = tmp_path_factory.mktemp("short")
    for scenario in load_scenarios():
        write_series(folder / f"{scenario.name}.csv", scenario.series.head(SHORT))
    return folder


def test_generator_reproduces_the_committed_suite(tmp_path: Path) -> None:
    written = generate(tmp_path)
    assert sorted(p.name for p in written) == sorted(p.name for p in default_dir().glob("*.csv"))
    for path in written:
        assert path.read_bytes() == (default_dir() / path.name).read_bytes(), path.name


def test_suite_has_every_kind_of_disturbance() -> None:
    scenarios = {s.name: s for s in load_scenarios()}
    assert set(scenarios) == {spec.stem for spec in SUITE}
    assert scenarios["table2_baseline__gain=0.5"].gain == 0.5
    assert scenarios["table2_baseline__gain=2"].gain == 2.0
    assert scenarios["table2_baseline__queue=1"].queue == 1
    assert scenarios["wheel_wear__queue=2"].queue == 2
    assert scenarios["paper_step"].gain == 1.0 and scenarios["paper_step"].queue == 0
    # the outliers are gauge-only: the parts they fall on are good
    outliers = scenarios["gauge_outliers"].series
    hit = [i for i, e in enumerate(outliers.gauge_error) if e]
    assert len(hit) == 6
    assert all(0.010 <= outliers.gauge_error[i] <= 0.030 for i in hit)
    assert all(abs(outliers.dimension[i] - 9.435) < 0.008 for i in hit)
    # the paper's data are taken as they are
    assert scenarios["table2_baseline"].series.dimension[:3] == (9.422, 9.424, 9.428)
    assert scenarios["paper_step"].series.dimension[13:15] == (9.435, 9.445)


@pytest.mark.parametrize(("stem", "gain", "queue"), [
    ("plain", 1.0, 0),
    ("x__gain=0.5", 0.5, 0),
    ("x__queue=2", 1.0, 2),
    ("x__queue=1__gain=-2", -2.0, 1),
])
def test_plant_from_the_file_name(stem: str, gain: float, queue: int) -> None:
    assert plant_of(Path(f"{stem}.csv")) == {"gain": gain, "queue": queue}


@pytest.mark.parametrize("stem", [
    "x__gain", "x__speed=3", "x__gain=abc", "x__gain=0", "x__gain=nan", "x__queue=1.5",
    "x__queue=11",
])
def test_bad_plant_in_the_file_name(stem: str) -> None:
    with pytest.raises(BadInput, match=re.escape(f"{stem}.csv")):
        plant_of(Path(f"{stem}.csv"))


def test_json_has_the_contract_shape_and_the_replay_figures(short_suite: Path, cli) -> None:
    done = cli("bench", "--scenarios", str(short_suite), "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert list(data) == ["scenarios"]
    assert sorted(data["scenarios"]) == sorted(spec.stem for spec in SUITE)
    for row in data["scenarios"].values():
        assert list(row) == list(LAWS)
        for figures in row.values():
            assert list(figures) == ["in_tolerance_after_first", "parts",
                                     "max_abs_error_after_first", "rms_error"]
            assert figures["parts"] == SHORT
            assert isinstance(figures["in_tolerance_after_first"], int)
            assert 0 <= figures["in_tolerance_after_first"] <= SHORT - 1
    # the same figures as a replay of that law on that file with its plant
    profile = load_profile()
    path = short_suite / "wheel_wear__queue=2.csv"
    for law in LAWS:
        summary = replay(load_series(path), make_law(profile, law), queue=2).summary()
        figures = data["scenarios"]["wheel_wear__queue=2"][law]
        assert figures == {key: summary[key] for key in figures}


def test_gain_option_replaces_every_scenarios_gain(short_suite: Path, cli) -> None:
    done = cli("bench", "--scenarios", str(short_suite), "--json", "--gain", "2")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)["scenarios"]
    # the gain-mismatch scenarios hold the same series as Table 2: with one gain they agree
    assert data["table2_baseline__gain=0.5"] == data["table2_baseline"]
    assert data["table2_baseline__gain=2"] == data["table2_baseline"]
    assert cli("bench", "--scenarios", str(short_suite), "--gain", "0").returncode == 2


def test_table_marks_the_best_of_each_row(tmp_path: Path, cli) -> None:
    # a 10 um step: doing nothing leaves every part after it bad, the paper's law one
    write_series(tmp_path / "step.csv", load_series(default_dir() / "paper_step.csv"))
    done = cli("bench", "--scenarios", str(tmp_path))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    good = next(line for line in lines if "step" in line and "good after 1st" in line)
    cells = [c.strip() for c in good.split("│")[3:-1]]
    assert len(cells) == len(LAWS) + 2  # and robust not told the events, and the bound
    cells = cells[:len(LAWS)]
    by_law = dict(zip(LAWS, cells, strict=True))
    assert by_law["none"] == "13/39"
    assert by_law["smtilc"] == "38/39*"
    assert all(c.endswith("*") == (c.startswith("38/")) for c in cells)
    total = next(line for line in lines if line.strip("│ ").startswith("total"))
    assert "26" in total  # none: 26 bad parts after the first


def test_table_from_results_counts_bad_parts() -> None:
    scenario = Scenario("s", load_series(default_dir() / "paper_step.csv").head(20))
    results = run_bench([scenario], load_profile(), laws=["none", "smtilc"])
    assert results["s"]["none"]["in_tolerance_after_first"] == 13
    grid = table(results)
    assert [c.header for c in grid.columns] == ["scenario", "figure", "none", "smtilc"]


def test_bad_folders_are_bad_input(tmp_path: Path, cli) -> None:
    empty = cli("bench", "--scenarios", str(tmp_path))
    assert empty.returncode == 2 and "no *.csv" in empty.stderr
    (tmp_path / "broken.csv").write_text("part,dimension\n1,9.435\n2,abc\n")
    broken = cli("bench", "--scenarios", str(tmp_path))
    assert broken.returncode == 2
    assert "broken.csv:3" in broken.stderr and "abc" in broken.stderr
    assert len(broken.stderr.strip().splitlines()) == 1
    (tmp_path / "broken.csv").unlink()
    write_series(tmp_path / "s__gain=x.csv", load_series(default_dir() / "paper_step.csv"))
    named = cli("bench", "--scenarios", str(tmp_path))
    assert named.returncode == 2 and "s__gain=x.csv" in named.stderr


def _bad_parts(result) -> list[int]:
    return [row.part for row in result.rows[1:] if not row.in_tolerance]


def test_the_bound_cannot_see_a_step_coming() -> None:
    """Told each part's size, it still grinds the step's first part with the old program."""
    step = Scenario("step", load_series(default_dir() / "paper_step.csv"))
    assert _bad_parts(bound_result(step, load_profile())) == [15]
    queued = Scenario("step", step.series, queue=2)
    assert _bad_parts(bound_result(queued, load_profile())) == [15, 16, 17]


def test_the_bound_is_told_the_noise_free_size_not_the_reading() -> None:
    """Scatter and gauge errors around a steady +4 um: the bound reads neither."""
    n = 30
    truth = tuple(9.439 for _ in range(n))
    scatter = tuple(9.439 + (0.0035 if k % 2 else -0.0035) for k in range(n))
    misread = tuple(0.02 if k % 3 == 1 else 0.0 for k in range(n))
    series = Series(tuple(range(1, n + 1)), scatter, misread, noise_free=truth)
    told = bound_result(Scenario("s", series), load_profile())
    # from part 2 on every program cancels exactly the +4 um: only the scatter is left
    assert {float(r.compensation) for r in told.rows[1:]} == {-0.004}
    assert all(abs(float(r.error)) == pytest.approx(0.0035) for r in told.rows[1:])
    # without the column the bound reads the part's true size (gauge errors still ignored)
    plain = bound_result(Scenario("s", Series(series.parts, scatter, misread)), load_profile())
    assert [float(r.error) for r in plain.rows[2:]] != [float(r.error) for r in told.rows[2:]]


@pytest.mark.parametrize("gain", [0.5, 2.0])
def test_the_bound_knows_the_true_gain(gain: float) -> None:
    """A 4 um offset from the first part: cancelled on the second, whatever the axis does
    (within c_max: at gain 0.5 that is 8 um of compensation)."""
    n = 10
    series = Series(tuple(range(1, n + 1)), (9.439,) * n, (0.0,) * n)
    result = bound_result(Scenario("s", series, gain=gain), load_profile())
    assert [float(r.error) for r in result.rows[1:]] == [0.0] * (n - 1)


def test_multiples_of_the_bound() -> None:
    assert [multiple(3, 2), multiple(0, 0), multiple(2, 0), multiple(1, 3)] == [
        "1.50x", "1.00x", "+2", "0.33x"]


def test_table_shows_robust_without_events_the_bound_and_the_multiples(tmp_path: Path) -> None:
    scenario = Scenario("wheel_wear", load_series(default_dir() / "wheel_wear.csv"))
    profile = load_profile()
    results = run_bench([scenario], profile, laws=["smtilc", "robust"])
    limits = run_limits([scenario], profile)
    assert list(limits["wheel_wear"]) == [WITHOUT_EVENTS, BOUND]
    grid = table(results, limits=limits)
    assert [c.header for c in grid.columns][2:] == ["smtilc", "robust", WITHOUT_EVENTS, BOUND]
    bound = 120 - 1 - int(limits["wheel_wear"][BOUND]["in_tolerance_after_first"])
    cells = list(grid.columns[3].cells)
    told = 120 - 1 - int(results["wheel_wear"]["robust"]["in_tolerance_after_first"])
    assert cells[3].strip() == f"{told} ({multiple(told, bound)})"
    assert list(grid.columns[1].cells)[-1] == "x bound"


def test_no_events_option(short_suite: Path, cli) -> None:
    told = json.loads(cli("bench", "--scenarios", str(short_suite), "--json").stdout)
    done = cli("bench", "--scenarios", str(short_suite), "--json", "--no-events")
    assert done.returncode == 0, done.stderr
    plain = json.loads(done.stdout)["scenarios"]
    for name, row in plain.items():
        for law in LAWS:
            if law != "robust":
                assert row[law] == told["scenarios"][name][law]

"""Replay, series, scenario and report per feature: `ncpost replay --feature`, series with a
`feature` column, the stepped-shaft scenario (three diameters, each its own disturbance), and
`ncpost report` with one run chart and one capability row per feature."""

from __future__ import annotations

import json
import re
import struct
from decimal import Decimal
from pathlib import Path

import pytest

from ncpost.errors import BadInput
from ncpost.laws import make_law
from ncpost.loop.store import DropStatus, NewDecision, Reading, ReadingStatus, Store
from ncpost.profile import load_profile
from ncpost.sim.replay import replay
from ncpost.sim.scenarios import feature_dir, generate_features, stepped_shaft
from ncpost.sim.series import (
    load_feature_series,
    load_series,
    parse_series,
    series_features,
    write_feature_series,
)

SHAFT_CSV = feature_dir() / "stepped_shaft.csv"
PROFILE = "stepped_shaft_fanuc"


def test_the_generator_reproduces_the_committed_feature_scenarios(tmp_path: Path) -> None:
    written = generate_features(tmp_path)
    assert [p.name for p in written] == sorted(p.name for p in feature_dir().glob("*.csv"))
    for path in written:
        assert path.read_bytes() == (feature_dir() / path.name).read_bytes()


def test_the_stepped_shaft_has_three_diameters_each_with_its_own_disturbance() -> None:
    shaft = load_feature_series(SHAFT_CSV)
    assert list(shaft) == ["od1", "od2", "od3"]
    od1, od2, od3 = shaft.values()
    assert all(s.parts == tuple(range(1, 61)) for s in shaft.values())
    # od1: a warm-up from 12 um under; od2: gauge outliers only; od3: a 9 um step after 30
    assert od1.noise_free[0] == pytest.approx(19.988) and od1.noise_free[-1] == pytest.approx(
        20.001, abs=1e-4)
    assert sum(e > 0.009 for e in od2.gauge_error) == 4 and od2.gauge_error[0] == 0
    assert not any(od1.gauge_error) and not any(od3.gauge_error)
    assert set(od3.noise_free[:30]) == {30.0} and set(od3.noise_free[30:]) == {30.009}
    assert {k: v.dimension for k, v in stepped_shaft().items()} == {
        k: v.dimension for k, v in shaft.items()}


@pytest.mark.parametrize("feature", ["od1", "od2", "od3"])
def test_replay_feature_replays_that_features_rows_with_its_own_profile(cli, feature: str) -> None:
    done = cli("replay", SHAFT_CSV, "-p", PROFILE, "--feature", feature, "--json")
    assert done.returncode == 0, done.stderr
    view = load_profile(PROFILE).for_feature(feature)
    expected = replay(load_series(SHAFT_CSV, feature), make_law(view)).summary()
    assert json.loads(done.stdout) == expected
    assert expected["law"] == {"od1": "smtilc", "od2": "robust", "od3": "ewma"}[feature]
    rows = cli("replay", SHAFT_CSV, "-p", PROFILE, "--feature", feature).stdout
    first = rows.splitlines()[1].split(",")
    desired = Decimal({"od1": "20", "od2": "25", "od3": "30"}[feature])
    assert Decimal(first[5]) == desired - Decimal(first[3])  # error against its own size


def test_replay_of_a_feature_series_says_which_feature_is_wanted(cli) -> None:
    done = cli("replay", SHAFT_CSV, "--json")  # the paper's profile: feature main
    assert done.returncode == 2
    assert done.stderr == (f"ncpost: {SHAFT_CSV}: no rows of feature 'main'; the series has "
                           "several features (od1, od2, od3): give one (--feature NAME)\n")
    done = cli("replay", SHAFT_CSV, "-p", PROFILE, "--feature", "od4")
    assert done.returncode == 2 and "no feature 'od4' in the profile (features: od1, od2, " \
        "od3)" in done.stderr
    # without --feature: the profile's first feature
    first = cli("replay", SHAFT_CSV, "-p", PROFILE, "--json").stdout
    assert first == cli("replay", SHAFT_CSV, "-p", PROFILE, "--feature", "od1",
                               "--json").stdout


def test_a_series_without_features_replays_for_any_feature(cli, tmp_path: Path) -> None:
    one = tmp_path / "od3.csv"
    one.write_text("part,dimension\n1,30.004\n2,30.003\n")
    done = cli("replay", one, "-p", PROFILE, "--feature", "od3", "--json")
    assert done.returncode == 0 and json.loads(done.stdout)["law"] == "ewma"


def test_feature_series_read_strictly_and_round_trip(tmp_path: Path) -> None:
    text = "part,feature,dimension\n1,a,1.0\n1,b,2.0\n2,a,1.1\n2,b,2.1\n"
    assert series_features(text) == ("a", "b")
    assert parse_series(text, feature="b").dimension == (2.0, 2.1)
    path = tmp_path / "s.csv"
    write_feature_series(path, {"a": parse_series(text, feature="a"),
                                "b": parse_series(text, feature="b")})
    assert path.read_text() == text
    for bad, problem in (
            ("part,feature,dimension\n1,a,1\n1,a b,2\n",
             "<series>:3: column 'feature': 'a b' is not a feature name"),
            ("part,feature,dimension\n1,a,1\n1,a,2\n",
             "<series>:3: duplicate part number 1 (after 1)"),
            ("part,feature,dimension\n1,a,1\n2,a,x\n",
             "<series>:3: column 'dimension': 'x' is not a number")):
        with pytest.raises(BadInput) as refused:
            parse_series(bad, feature="a")
        assert refused.value.one_line().startswith(problem), refused.value.one_line()


def png_height(data: bytes) -> int:
    return struct.unpack(">II", data[16:24])[1]


def three_feature_state(state: Path) -> None:
    sizes = {"od1": 20.0, "od2": 25.0, "od3": 30.0}
    with Store(state) as store:
        store.set_meta("config", {"profile": str(load_profile(PROFILE).source)})
        for part in range(1, 6):
            for n, (name, size) in enumerate(sizes.items()):
                value = size + 0.001 * ((part + n) % 3 - 1)
                with store.transaction():
                    rid = store.add_reading(Reading(f"{part}{name}", f"{part}{name}" * 8, part,
                                                    Decimal(str(value)), ReadingStatus.APPLIED,
                                                    feature=name))
                    store.add_decision(rid, NewDecision(
                        part, True, value, size - value, 0.0, 0.0, Decimal(0), "hold", "test",
                        {}, 0.0, 0, DropStatus.HELD, name))


@pytest.mark.slow  # matplotlib
def test_report_has_one_capability_row_and_one_run_chart_per_feature(tmp_path: Path,
                                                                      cli) -> None:
    three_feature_state(tmp_path / "state")
    page = tmp_path / "report.html"
    done = cli("report", "--state", tmp_path / "state", "-o", page)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == ["od1", "od2", "od3", "report"]
    assert lines[0] == ("od1: parts 5, in tolerance 5 (100.0%), largest error (mm) 0.0010, "
                        "mean (mm) 20.00020, sigma (mm) 0.00084, Cp 1.99, Cpk 1.91")
    text = page.read_text()
    table = text.split('<table id="capability">', 1)[1].split("</table>", 1)[0]
    assert re.findall(r"<tr><th>(od\d)</th>", table) == ["od1", "od2", "od3"]
    assert text.count('<img alt="run chart of') == 3
    png = tmp_path / "report.png"
    assert cli("report", "--state", tmp_path / "state", "-o", png).returncode == 0
    assert png_height(png.read_bytes()) == 3 * 600


def test_export_has_one_characteristic_per_feature(cli, tmp_path: Path) -> None:
    three_feature_state(tmp_path / "state")
    out = tmp_path / "readings.csv"
    done = cli("export", "--state", tmp_path / "state", "--format", "csv", "-o", out)
    assert done.returncode == 0, done.stderr
    rows = out.read_text().splitlines()[1:]
    assert sorted({row.split(",")[0] for row in rows}) == ["od1", "od2", "od3"]
    dfq = tmp_path / "readings.dfq"
    assert cli("export", "--state", tmp_path / "state", "-o", dfq).returncode == 0
    text = dfq.read_text(encoding="latin-1")
    assert re.findall(r"^K2002/\d+ (.*)$", text, re.M) == ["feature od1", "feature od2",
                                                           "feature od3"]

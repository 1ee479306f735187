"""`ncpost demo` end to end: emulated gauge on a pty, `ncpost serve`, simulated grinder."""

import csv
import json
import shutil
from dataclasses import replace
from decimal import Decimal
from pathlib import Path

import pytest
from support.demo import assert_no_false_master_alarm, assert_same_parts, png_size

from ncpost.sim.capability import capability
from ncpost.sim.demo import DemoResult, scenario_path, summary_table
from ncpost.sim.grinder import with_noise
from ncpost.sim.series import Series, load_series, write_series


def demo_and_history(cli, *args) -> tuple[dict, list[dict]]:
    """The demo's JSON summary and the decisions its service stored (folders removed after)."""
    proc = cli("demo", *args, "--speed", "4", "--keep", "--json", timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    demo = json.loads(proc.stdout)
    try:
        history = cli("history", "--state", f"{demo['folder']}/state", "--json")
    finally:
        shutil.rmtree(demo["folder"], ignore_errors=True)
    assert history.returncode == 0, history.stderr
    return demo, json.loads(history.stdout)


# (scenario, law, parts, the parts the law re-measures, in tolerance); the gauge_outliers parts
# 2, 13 and 18 read 21.9, 16.0 and 11.5 um high the first time (a chip on the part): the paper's
# law learns from them (17 of 20 good, one fewer than with no compensation), robust re-measures
CASES = [("table2", "smtilc", 14, [], 13),
         ("gauge_outliers", "robust", 20, [2, 13, 18], 20),
         ("gauge_outliers", "smtilc", 20, [], 17)]


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "law", "parts", "remeasured", "good"), CASES)
def test_demo_equals_a_replay_of_the_same_series_with_the_same_noise(
        tmp_path, cli, scenario, law, parts, remeasured, good):
    """Part for part: the same sizes, decisions and compensations, and where the replay asks
    for a re-measure, the service got the gauge's second reading (the true size) over the pty."""
    chart = tmp_path / "chart.png"
    demo, decisions = demo_and_history(cli, "--scenario", scenario, "--law", law, "--parts", parts,
                                       "--noise", "0.001", "--seed", "7", "--chart", chart)
    assert png_size(chart.read_bytes()) == (1000, 600)

    clean = load_series(scenario_path(scenario)).head(parts)
    noisy = with_noise(clean, 0.001, 7)
    series = tmp_path / "noisy.csv"
    write_series(series, noisy)
    replay = json.loads(cli("replay", series, "--law", law, "--json").stdout)
    out = tmp_path / "replay.csv"
    assert cli("replay", series, "--law", law, "-o", out).returncode == 0
    rows = list(csv.DictReader(out.open()))
    dims = [float(r["dimension"]) for r in rows]

    with_comp = demo["with"]
    assert with_comp["parts"] == replay["parts"] == parts
    assert with_comp["in_tolerance"] == replay["in_tolerance"] == good
    assert with_comp["max_abs_error"] == replay["max_abs_error"]
    assert demo["max_abs_error_after_first"][1] == replay["max_abs_error_after_first"]
    # every figure of the summary, part for part the same run as the replay
    assert with_comp == capability(dims, 9.435, 0.005).to_dict()
    # the noise really changed the parts
    assert noisy.dimension != clean.dimension
    assert demo["without"] == capability(noisy.dimension, 9.435, 0.005).to_dict()
    first = assert_same_parts(decisions, rows, remeasured)
    assert demo["remeasured"] == remeasured
    if scenario == "gauge_outliers":  # what the service saw first: 21.9 um over, the chip
        assert first[2]["measured"] == float(rows[1]["measured"]) == float(
            Decimal(rows[1]["dimension"]) + Decimal("0.0219"))


@pytest.mark.slow
def test_demo_rejects_an_unknown_scenario(cli):
    proc = cli("demo", "--scenario", "nosuch")
    assert proc.returncode == 2
    assert "unknown scenario 'nosuch'" in proc.stderr


@pytest.mark.slow
def test_report_from_the_state_the_service_wrote(tmp_path, cli):
    proc = cli("demo", "--parts", "6", "--speed", "4", "--keep",
                      "--chart", tmp_path / "demo.png", "--json", timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    folder = json.loads(proc.stdout)["folder"]
    try:
        state = f"{folder}/state"
        png, page = tmp_path / "r.png", tmp_path / "r.html"
        out = cli("report", "--state", state, "-o", png)
        assert out.returncode == 0, out.stderr
        assert png_size(png.read_bytes()) == (1000, 600)
        # part 1 is 13 um small, part 5 exactly on the limit (9.440): out, as the paper counts
        assert "in tolerance: 4 (66.7%)" in out.stdout
        assert cli("report", "--state", state, "-o", page).returncode == 0
        assert "<th>parts</th><td>6</td>" in page.read_text()
        bad = cli("report", "--state", tmp_path, "-o", png)
        assert bad.returncode == 2 and "no ncpost state here" in bad.stderr
        assert_no_false_master_alarm(Path(folder))
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.mark.slow
def test_demo_grinds_with_the_scenarios_gain_and_queue(tmp_path, cli):
    """A scenario named `__gain=2__queue=1`: the axis moves twice what the profile says and one
    part waits between grinder and gauge; the demo's parts equal the replay's, part for part."""
    scenario = tmp_path / "steps__gain=2__queue=1.csv"
    scenario.write_text("part,dimension\n" + "".join(
        f"{k},{9.435 + (0.008 if k >= 4 else 0.0) - (0.012 if k >= 11 else 0.0):.3f}\n"
        for k in range(1, 17)))
    proc = cli("demo", "--scenario", scenario, "--law", "ptype", "--speed", "4",
                      "--chart", tmp_path / "c.png", "--json", timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    demo = json.loads(proc.stdout)
    assert (demo["gain"], demo["queue"]) == (2.0, 1)
    rows = tmp_path / "replay.csv"
    replayed = cli("replay", scenario, "--law", "ptype", "--gain", "2", "--queue", "1",
                          "-o", rows)
    assert replayed.returncode == 0, replayed.stderr
    dims = [float(r["dimension"]) for r in csv.DictReader(rows.open())]
    assert demo["with"] == capability(dims, 9.435, 0.005).to_dict()
    assert demo["with"]["in_tolerance"] > demo["without"]["in_tolerance"]


@pytest.mark.slow
def test_the_parts_left_in_the_queue_at_the_end_are_re_measured_too(tmp_path, cli):
    """Two parts wait between grinder and gauge; the last two go to the gauge after the loop,
    each once the one before is decided, so part 7's re-measure is not taken for part 8."""
    rows = load_series(scenario_path("gauge_outliers")).head(8)
    errors = rows.gauge_error[:6] + (0.02,) + rows.gauge_error[7:]
    scenario = tmp_path / "tail__queue=2.csv"
    write_series(scenario, Series(rows.parts, rows.dimension, errors))
    demo, decisions = demo_and_history(cli, "--scenario", scenario, "--law", "robust",
                                       "--chart", tmp_path / "c.png")
    assert demo["queue"] == 2
    out = tmp_path / "replay.csv"
    replayed = cli("replay", scenario, "--law", "robust", "--queue", "2", "-o", out)
    assert replayed.returncode == 0, replayed.stderr
    replay_rows = list(csv.DictReader(out.open()))
    assert_same_parts(decisions, replay_rows, [2, 7], queue=2)
    assert demo["remeasured"] == [2, 7]
    dims = [float(r["dimension"]) for r in replay_rows]
    assert demo["with"] == capability(dims, 9.435, 0.005).to_dict()


def test_the_summary_names_the_parts_re_measured_only_when_there_were_any():
    without = capability([9.44, 9.436], 9.435, 0.005)
    with_comp = capability([9.436, 9.435], 9.435, 0.005)
    result = DemoResult(without, with_comp, Path("c.png"), Path("f"), "robust", "s",
                        remeasured=(2, 13))
    rows = summary_table(result, paper=False)
    assert rows[-1] == ("parts re-measured", "", "2: 2, 13")
    assert result.to_dict()["remeasured"] == [2, 13]
    plain = summary_table(replace(result, remeasured=()), paper=False)
    assert plain == rows[:-1] and plain[-1][0] == "Cpk"

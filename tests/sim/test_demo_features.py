"""`ncpost demo --scenario stepped_shaft`: three diameters through the real loop (emulated
gauge on a pty, `ncpost serve`, the simulated grinder reading each section's shift from the
dropped program) agree with each feature's replay, part for part."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from support.demo import assert_no_false_master_alarm

from ncpost.laws import make_law
from ncpost.loop.store import Store
from ncpost.profile import load_profile
from ncpost.sim.replay import replay
from ncpost.sim.scenarios import feature_dir
from ncpost.sim.series import load_series


@pytest.mark.slow
def test_the_stepped_shaft_demo_agrees_with_each_features_replay(tmp_path: Path, cli) -> None:
    chart = tmp_path / "shaft.png"
    done = cli("demo", "--scenario", "stepped_shaft", "--speed", "4", "--json", "--keep",
               "--chart", chart, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout)
    folder = Path(result["folder"])
    try:
        assert list(result["features"]) == ["od1", "od2", "od3"]
        profile = load_profile("stepped_shaft_fanuc")
        with Store(folder / "state", create=False) as store:
            finals = {f: store.final_decisions(feature=f) for f in result["features"]}
        for feature, got in result["features"].items():
            series = load_series(feature_dir() / "stepped_shaft.csv", feature)
            expected = replay(series, make_law(profile.for_feature(feature)))
            summary = expected.summary()
            assert got["law"] == summary["law"]
            assert got["with"]["in_tolerance"] == summary["in_tolerance"], feature
            assert got["with"]["max_abs_error"] == summary["max_abs_error"], feature
            assert got["remeasured"] == [r.part for r in expected.rows
                                         if r.action == "remeasure"]
            assert [d.applied for d in finals[feature]] == [r.compensation
                                                            for r in expected.rows]
        assert result["features"]["od2"]["remeasured"]  # the chips were measured again
        assert chart.stat().st_size > 0
        assert_no_false_master_alarm(folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)

"""`ncpost demo --control linuxcnc`: a real headless LinuxCNC executes every part's program."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.demo import assert_same_parts
from support.run import ROOT, processes_naming, require_tool, run_ncpost

from ncpost.controls.linuxcnc.grinding import finish_pass_line
from ncpost.sim.demo import scenario_path
from ncpost.sim.grinder import with_noise
from ncpost.sim.series import load_series, write_series

PARTS = 3  # the first from the master, two from decided programs: part for part


@pytest.mark.slow
@pytest.mark.parametrize("output", ["program", "tool-offset"])
def test_linuxcnc_demo_equals_the_replay_part_for_part(tmp_path, output, no_linuxcnc):
    require_tool("linuxcnc")
    proc = run_ncpost("demo", "--control", "linuxcnc", "--output", output, "--parts", PARTS,
                      "--noise", "0.001", "--seed", "7", "--chart", tmp_path / "chart.png",
                      "--keep", "--json", timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    demo = json.loads(proc.stdout)
    try:
        history = run_ncpost("history", "--state", f"{demo['folder']}/state", "--json")
        jobs = sorted(p.name for p in (Path(demo["folder"]) / "jobs").iterdir())
    finally:
        shutil.rmtree(demo["folder"], ignore_errors=True)
    noisy = with_noise(load_series(scenario_path("table2")).head(PARTS), 0.001, 7)
    write_series(tmp_path / "noisy.csv", noisy)
    out = tmp_path / "replay.csv"
    assert run_ncpost("replay", tmp_path / "noisy.csv", "--law", "smtilc", "-o", out,
                      ).returncode == 0
    rows = list(csv.DictReader(out.open()))
    assert_same_parts(json.loads(history.stdout), rows, [])
    replay = json.loads(run_ncpost("replay", tmp_path / "noisy.csv", "--json").stdout)
    assert demo["with"]["in_tolerance"] == replay["in_tolerance"]
    assert demo["with"]["max_abs_error"] == replay["max_abs_error"]
    assert (demo["control"], demo["output"]) == ("linuxcnc", output)
    # the tool-offset output leaves the job folder empty: LinuxCNC ran the released master
    assert jobs == ([] if output == "tool-offset" else ["insert35.ngc"])
    assert demo["seconds_per_part"] >= 3.0  # the master's G4 P3 spark-out really ran


@pytest.mark.parametrize(("text", "line"), [
    ("G1 X1\nG4 P3\n", 1),
    ("%\n(NCPOST PART=2)\nG1 X1\nG1 X2 C5\nG4 P3 (spark out)\nG4 P1\n", 4),
    ("G1 X1\nN20 G04 P2\n", 1),
    ("G1 X1\nG40\nG4 P1\n", 2),  # G40 is not a dwell
])
def test_the_finish_pass_is_the_block_before_the_first_dwell(text, line):
    assert finish_pass_line(text) == line


def test_a_program_without_a_dwell_is_refused():
    with pytest.raises(ValueError, match="no spark-out dwell"):
        finish_pass_line("G1 X1\nG40\nM2\n")


def test_the_shipped_linuxcnc_master_has_its_finish_pass_before_the_spark_out():
    text = (ROOT / "sample_programs" / "insert_35deg_linuxcnc.ngc").read_text()
    assert text.splitlines()[finish_pass_line(text) - 1] == "G1 X14.7579 C360.0"


@pytest.mark.parametrize(("args", "said"), [
    (["--output", "tool-offset"], "--output tool-offset needs --control linuxcnc"),
    (["--control", "linuxcnc", "--output", "tool-table"], "'tool-table'"),
])
def test_a_bad_output_choice_is_exit_2_before_anything_starts(tmp_path, args, said):
    proc = run_ncpost("demo", *args, "--parts", 1, "--chart", tmp_path / "chart.png")
    assert proc.returncode == 2
    assert said in proc.stderr and "--output" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "chart.png").exists()


@pytest.mark.slow
def test_a_linuxcnc_demo_terminated_halfway_stops_its_linuxcnc_and_leaves_nothing(
        tmp_path, no_linuxcnc):
    """SIGTERM unwinds the demo like Ctrl-C (the command's own handler): the service, the
    headless LinuxCNC (in its own session) and the folders all go."""
    require_tool("linuxcnc")
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    demo = subprocess.Popen([sys.executable, "-m", "ncpost", "demo", "--control", "linuxcnc",
                             "--parts", "40", "--chart", str(tmp_path / "chart.png")],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 300
        while not list(tmp_path.glob("ncpost-demo-*/jobs/*.ngc")):  # LinuxCNC runs parts
            assert time.monotonic() < deadline
            assert demo.poll() is None, demo.communicate()[1][-2000:]
            time.sleep(0.1)
        [folder] = tmp_path.glob("ncpost-demo-*")
        assert len(processes_naming(folder)) >= 2  # the service and LinuxCNC's own
        demo.send_signal(signal.SIGTERM)
        demo.communicate(timeout=120)
    finally:
        if demo.poll() is None:
            demo.kill()
    assert demo.returncode == 143
    assert not folder.exists() and not (tmp_path / "chart.png").exists()
    assert processes_naming(folder) == []

"""Run chart and HTML report: a valid PNG of the right size, and a page Chromium really shows."""

import subprocess

import numpy as np
import pytest
from support.demo import png_size
from support.run import require_tool

from ncpost.errors import BadInput
from ncpost.sim.report import Run, chart_png, report_html, summary_rows, write_report

RUN = Run(
    parts=(1, 2, 3, 4, 5),
    measured=(9.422, 9.434, 9.438, 9.431, 9.436),
    compensation=(0.0, 0.01, 0.01, 0.01, 0.0058),
    desired=9.435, tolerance=0.005, e_lim=0.003,
    uncompensated=(9.422, 9.424, 9.428, 9.421, 9.430),
    alarms=((4, "out of tolerance"),),
)
TOLERANCE_GREEN = np.array([0xD8, 0xF0, 0xD8]) / 255


@pytest.mark.slow
def test_chart_is_a_png_of_1000_by_600():
    assert png_size(chart_png(RUN)) == (1000, 600)


def test_report_suffix_is_checked_and_nothing_written(tmp_path):
    with pytest.raises(BadInput, match="must end in .png or .html"):
        write_report(RUN, tmp_path / "chart.pdf")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_html_report_shows_the_chart_in_chromium(tmp_path):
    chromium = require_tool("chromium")
    page = tmp_path / "report.html"
    write_report(RUN, page)
    text = page.read_text()
    assert "<th>in tolerance</th><td>4 (80.0%)</td>" in text
    assert "part 4: out of tolerance" in text
    shot = tmp_path / "shot.png"
    subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}",
         "--window-size=1100,900", page.as_uri()],
        capture_output=True, timeout=90, check=True,
    )
    from matplotlib.image import imread

    pixels = imread(shot)[..., :3]
    assert pixels.shape[:2] == (900, 1100)
    # the tolerance band of the chart is on screen: the image loaded, not its alt text
    band = np.all(np.abs(pixels - TOLERANCE_GREEN) < 0.02, axis=-1)
    assert band.sum() > 20_000
    # and it sits inside the chart area (below the heading, left part of the page)
    rows, cols = np.nonzero(band)
    assert rows.min() > 60 and cols.max() < 1030


@pytest.mark.slow
def test_the_chart_marks_the_first_reading_of_a_re_measured_part(tmp_path):
    from dataclasses import replace

    from matplotlib.image import imread

    from ncpost.sim.report import REMEASURED_COLOR

    orange = np.array([int(REMEASURED_COLOR[i:i + 2], 16) for i in (1, 3, 5)]) / 255

    def orange_pixels(run: Run) -> int:
        png = tmp_path / "chart.png"
        png.write_bytes(chart_png(run))
        return int(np.all(np.abs(imread(png)[..., :3] - orange) < 0.02, axis=-1).sum())

    assert orange_pixels(RUN) == 0
    assert orange_pixels(replace(RUN, remeasured=((3, 9.452),))) > 40  # marker and legend


@pytest.mark.slow
def test_run_from_state_takes_the_re_measures_from_the_store(tmp_path):
    from dataclasses import replace

    from support.store import decision, reading

    from ncpost.loop.store import Store
    from ncpost.sim.report import report_html, run_from_state

    with Store(tmp_path) as store, store.transaction():
        rid = store.add_reading(reading("a.json", 1))
        store.add_decision(rid, decision(1, 0.0, "0"))
        rid = store.add_reading(reading("b.json", 2, "9.4571"))
        store.add_decision(rid, replace(decision(2, 0.0, "0", final=False), measured=9.4571,
                                        action="remeasure"))
        rid = store.add_reading(reading("c.json", 2, "9.4352"))
        store.add_decision(rid, replace(decision(2, 0.0, "0"), measured=9.4352, action="hold"))
    run = run_from_state(tmp_path)
    assert run.parts == (1, 2) and run.measured == (9.4362, 9.4352)
    assert run.remeasured == ((2, 9.4571),)
    assert "<li>part 2: first reading 9.4571, measured again</li>" in report_html(run)


@pytest.mark.slow
def test_events_are_marked_and_the_sawtooth_index_reported(tmp_path):
    """Two dressings: a dotted marker between the parts on the chart, a list in the page, and
    the capability table gives the sawtooth index beside Cpk and says it applies."""
    levels = (9.432, 9.431, 9.433)
    measured = tuple(level + 0.0005 * x + (0.001 if x % 2 else -0.001)
                     for level in levels for x in range(10))
    worn = Run(parts=tuple(range(1, 31)), measured=measured, compensation=(0.0,) * 30,
               desired=9.435, tolerance=0.005, e_lim=0.003,
               events=((11, "dress"), (21, "dress")))
    plain = Run(**{**worn.__dict__, "events": ()})
    assert chart_png(worn) != chart_png(plain)
    page = report_html(worn)
    assert "<li>before part 11: dress</li><li>before part 21: dress</li>" in page
    rows = dict(summary_rows(worn.capability(), worn.wear()))
    assert rows["applies"].startswith("the sawtooth index: 2 dressings or restarts")
    assert float(rows["wear: Cp within"]) > 1.5 > float(rows["Cpk"])
    assert "Montgomery" in rows["wear: method"] and "ISO 22514-2" in rows["wear: method"]
    assert dict(summary_rows(plain.capability(), plain.wear()))["applies"] == (
        "Cpk: no dressing recorded")

"""`ncpost serve --port` with the emulated counter on a real pseudo-terminal: the listener, the
watcher and the drop together, as docs/service.md shows them."""

from __future__ import annotations

from decimal import Decimal

import pytest
from support.service import (
    Serve,
    emulated_gauge,
    history,
    program_header,
    wait_until,
    write_profile,
    write_series,
)

# request mode: the emulator creates the trigger file when a part is ready, as the machine does
REQUEST = {"mode": "request", "trigger": "file", "trigger_file": "part-ready"}


@pytest.mark.slow
def test_serve_with_an_emulated_gauge(tmp_path):
    values = ["9.4391", "9.4372", "9.4330", "9.4401", "9.4356", "9.4388", "9.4362", "9.4410"]
    series = write_series(tmp_path / "series.csv", values)
    profile = write_profile(tmp_path / "shop", service={"hold_on": []}, gauge=REQUEST)
    with emulated_gauge(series, "--on-request", "--profile", str(profile),
                            "--trigger-file", str(profile.parent / "part-ready")) as port, \
            Serve(profile, "--port", port) as serve:
        wait_until(lambda: len(serve.events("drop")) == len(values), timeout=20,
                   what="a program per reading")
        readings = serve.events("gauge.reading")
        assert serve.stop() == 0
    assert [r["dimension"] for r in readings] == values
    hist = history(tmp_path / "shop" / "state")
    assert [h["part"] for h in hist] == list(range(1, len(values) + 1))
    assert [Decimal(str(h["measured"])) for h in hist] == [Decimal(v) for v in values]
    assert program_header(tmp_path / "shop" / "jobs" / "O1234.nc")[0] == len(values) + 1
    assert (tmp_path / "shop" / "state" / "gauge").is_dir()  # the listener's part counter


@pytest.mark.slow
def test_a_lost_gauge_count_goes_on_from_the_store(tmp_path):
    """The listener's part count lives in state/gauge/gauge-state.json; lost (or restored from an
    older backup), the count would start again at 1 and the service refuse every part as seen."""
    profile = write_profile(tmp_path / "shop", service={"hold_on": []}, gauge=REQUEST)
    state = tmp_path / "shop" / "state"
    for values in (["9.4391", "9.4372", "9.4330"], ["9.4401", "9.4356"]):
        series, count = write_series(tmp_path / "series.csv", values), len(values)
        with emulated_gauge(series, "--on-request", "--profile", str(profile),
                            "--trigger-file", str(profile.parent / "part-ready")) as port, \
                Serve(profile, "--port", port) as serve:
            wait_until(lambda n=count: len(serve.events("drop")) == n, timeout=20,
                       what="a program per reading")
            assert serve.stop() == 0
        (state / "gauge" / "gauge-state.json").unlink()
    assert [h["part"] for h in history(state)] == [1, 2, 3, 4, 5]
    assert [str(h["measured"]) for h in history(state)][3:] == ["9.4401", "9.4356"]

"""Every law on every scenario, side by side (docs/interface.md, section 5).

A scenario is a series CSV; its file name may carry how the plant differs from the profile
(`NAME__gain=G__queue=Q.csv`, see ncpost.sim.scenarios). Each law runs with the profile's shared
settings and its own documented default parameters (the profile's own law with the profile's
parameters), in closed loop through ncpost.sim.replay, so the figures are the replay's figures.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from rich.table import Table

from ncpost.errors import BadInput
from ncpost.laws import LAWS, Law, Param, dec, law_class, make_law, settings_from_profile
from ncpost.sim.replay import Result, replay
from ncpost.sim.scenarios import default_dir
from ncpost.sim.series import Series, load_series

METRICS = ("in_tolerance_after_first", "max_abs_error_after_first", "rms_error")
PLANT_KEYS = {"gain": float, "queue": int}


@dataclass(frozen=True)
class Scenario:
    """A series and the plant it runs on."""

    name: str
    series: Series
    gain: float = 1.0
    queue: int = 0

    def head(self, n: int) -> Scenario:
        return Scenario(self.name, self.series.head(n), self.gain, self.queue)


def plant_of(path: Path) -> dict[str, float | int]:
    """Gain and queue from a file name `NAME__gain=G__queue=Q.csv` (either part optional)."""
    plant: dict[str, float | int] = {"gain": 1.0, "queue": 0}
    for token in path.stem.split("__")[1:]:
        key, sep, text = token.partition("=")
        kind = PLANT_KEYS.get(key)
        if not sep or kind is None:
            raise BadInput(f"file name part '{token}' is not gain=G or queue=Q", source=path)
        try:
            value = kind(text)
        except ValueError:
            raise BadInput(f"{key} '{text}' in the file name is not a number", source=path,
                           key=key) from None
        if kind is float and (not math.isfinite(value) or value == 0):
            raise BadInput("gain in the file name must be a finite number other than 0",
                           source=path, key=key)
        if kind is int and not 0 <= value <= 10:
            raise BadInput("queue in the file name must be a whole number 0..10", source=path,
                           key=key)
        plant[key] = value
    return plant


def load_scenarios(directory: str | Path | None = None) -> tuple[Scenario, ...]:
    """Every `*.csv` of a folder (default: the shipped suite), in file name order."""
    folder = Path(directory) if directory is not None else default_dir()
    if not folder.is_dir():
        raise BadInput("not a folder of scenario CSVs", source=folder)
    paths = sorted(folder.glob("*.csv"))
    if not paths:
        raise BadInput("no *.csv scenario files in this folder", source=folder)
    scenarios = []
    for path in paths:
        plant = plant_of(path)
        scenarios.append(Scenario(path.stem, load_series(path), float(plant["gain"]),
                                  int(plant["queue"])))
    return tuple(scenarios)


def bench_law(profile: Any, name: str) -> Law:
    """A law with the profile's settings and its own defaults (the profile's law: its params)."""
    if name == profile.law.name:
        return make_law(profile, name)
    return law_class(name)(settings_from_profile(profile))


Figures = dict[str, float | int]
Results = dict[str, dict[str, Figures]]
# extra columns beside the laws: robust not told the events, and the causal bound
WITHOUT_EVENTS = "robust w/o events"
BOUND = "bound"


def _figures(result: Result) -> Figures:
    summary = result.summary()
    return {key: summary[key] for key in
            ("in_tolerance_after_first", "parts", "max_abs_error_after_first", "rms_error")}


def run_bench(
    scenarios: Iterable[Scenario],
    profile: Any,
    laws: Sequence[str] | None = None,
    gain: float | None = None,
    events: bool = True,
) -> Results:
    """scenario -> law -> figures; `gain` replaces every scenario's own plant gain; `events`
    tells the laws the series' process events (the peers ignore them)."""
    names = list(laws) if laws is not None else list(LAWS)
    results: Results = {}
    for scenario in scenarios:
        plant_gain = scenario.gain if gain is None else gain
        results[scenario.name] = {
            name: _figures(replay(scenario.series, bench_law(profile, name), gain=plant_gain,
                                  queue=scenario.queue, events=events))
            for name in names
        }
    return results


class CausalBound(Law):
    """What a law could do that is told, after each part, that part's noise-free size and the
    true plant gain: it sets the next compensation to cancel that size, within the machine's
    limits (X resolution, c_max, com_limit). It cannot see the future, so a step or a dressing
    costs it the part where it happens; no law learning only from the gauge can expect to beat
    it. Not a registered law: it needs what only a generator knows."""

    name = "bound"
    PARAMS = {"g": Param(1.0, "the true plant gain", not_zero=True)}

    def _propose(self, measured: float, error: float, applied: float) -> tuple[float, str]:
        return applied + error / self.params["g"], "told the noise-free size and the gain"


def bound_result(scenario: Scenario, profile: Any, gain: float | None = None) -> Result:
    """The causal bound on `scenario`: the noise-free size where the series has it (else the
    part's true size), no dead band, no events."""
    series = scenario.series
    plant_gain = scenario.gain if gain is None else gain
    truth = series.noise_free if series.noise_free is not None else series.dimension
    bias = [dec(t) - dec(d) for t, d in zip(truth, series.dimension, strict=True)]
    settings = replace(settings_from_profile(profile), e_lim=0.0)
    return replay(series, CausalBound(settings, g=plant_gain), gain=plant_gain,
                  queue=scenario.queue, events=False,
                  tell=lambda i, dimension, _measured: dimension + bias[i])


def run_limits(scenarios: Iterable[Scenario], profile: Any,
               gain: float | None = None) -> Results:
    """scenario -> {robust without events, bound} -> figures: the extra columns of the table."""
    results: Results = {}
    for scenario in scenarios:
        plant_gain = scenario.gain if gain is None else gain
        plain = replay(scenario.series, bench_law(profile, "robust"), gain=plant_gain,
                       queue=scenario.queue, events=False)
        results[scenario.name] = {WITHOUT_EVENTS: _figures(plain),
                                  BOUND: _figures(bound_result(scenario, profile, gain))}
    return results


def out_of_tolerance(figures: dict[str, float | int]) -> int:
    """Parts after the first that were out of tolerance."""
    return int(figures["parts"]) - 1 - int(figures["in_tolerance_after_first"])


def totals(results: dict[str, dict[str, dict[str, float | int]]]) -> dict[str, int]:
    """law -> out-of-tolerance parts after the first, summed over the scenarios."""
    total: dict[str, int] = {}
    for row in results.values():
        for law, figures in row.items():
            total[law] = total.get(law, 0) + out_of_tolerance(figures)
    return total


def _best(values: dict[str, float], highest: bool) -> set[str]:
    target = max(values.values()) if highest else min(values.values())
    return {law for law, value in values.items() if value == target}


def _shown(metric: str, figures: dict[str, float | int]) -> str:
    if metric == "in_tolerance_after_first":
        return f"{figures[metric]}/{int(figures['parts']) - 1}"
    digits = 1 if metric == "max_abs_error_after_first" else 2
    return f"{float(figures[metric]) * 1000:.{digits}f}"


def multiple(bad: int, bound: int) -> str:
    """A law's bad parts as a multiple of the bound's; where the bound has none, +n."""
    if bound == 0:
        return "1.00x" if bad == 0 else f"+{bad}"
    return f"{bad / bound:.2f}x"


def table(results: Results, title: str = "", limits: Results | None = None) -> Table:
    """One row per scenario and figure, one column per law; the best of each row is marked *.

    With `limits` (run_limits), robust not told the events and the causal bound are two more
    columns, never marked best, and a row per scenario gives everyone's bad parts as a multiple
    of the bound's."""
    laws = list(next(iter(results.values()))) if results else []
    extra = list(next(iter(limits.values()))) if limits else []
    grid = Table(title=title or None, show_lines=False)
    grid.add_column("scenario")
    grid.add_column("figure")
    for law in laws + extra:
        grid.add_column(law, justify="right")
    labels = {
        "in_tolerance_after_first": "good after 1st",
        "max_abs_error_after_first": "max |E| um",
        "rms_error": "RMS E um",
    }
    metrics = (*METRICS, "bound") if limits else METRICS
    for name, row in results.items():
        more = limits[name] if limits else {}
        for i, metric in enumerate(metrics):
            last = i == len(metrics) - 1
            if metric == "bound":
                bound = out_of_tolerance(more[BOUND])
                grid.add_row("", "bad, x bound", *(
                    f"{out_of_tolerance(f)} ({multiple(out_of_tolerance(f), bound)}) "
                    for f in (*row.values(), *more.values())), end_section=True)
                continue
            # errors in um, as printed: the best is decided on the figures the reader sees
            shown = {law: _shown(metric, row[law]) for law in laws}
            values = {law: float(shown[law].split("/")[0]) for law in laws}
            best = _best(values, highest=metric == "in_tolerance_after_first")
            cells = [f"[bold green]{shown[law]}*[/]" if law in best else f"{shown[law]} "
                     for law in laws]
            cells += [f"{_shown(metric, more[x])} " for x in extra]
            grid.add_row(name if i == 0 else "", labels[metric], *cells, end_section=last)
    total = totals(results)
    if total:
        best = _best({law: float(v) for law, v in total.items()}, highest=False)
        more_total = totals(limits) if limits else {}
        grid.add_row("total", "bad after 1st", *(
            f"[bold green]{total[law]}*[/]" if law in best else f"{total[law]} " for law in laws
        ), *(f"{more_total[x]} " for x in extra))
        if limits:
            bound = more_total[BOUND]
            grid.add_row("", "x bound", *(f"{multiple(v, bound)} " for v in
                                          (*total.values(), *more_total.values())))
    return grid

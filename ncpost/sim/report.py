"""Run charts and capability summaries: what a process engineer looks at before trusting ncpost."""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_bytes, atomic_write_text
from ncpost.laws import make_law
from ncpost.sim.capability import Capability, WearCapability, capability, wear_capability

CHART_SIZE_IN = (10.0, 6.0)
CHART_DPI = 100  # 1000 x 600 pixels
REMEASURED_COLOR = "#ff7f0e"
EVENT_COLOR = "#1f77b4"
# events after which the wear starts again: the segments of the sawtooth
NEW_SEGMENT = ("dress", "wheel_change", "restart")


@dataclass(frozen=True)
class Run:
    """One run as seen by the gauge: per part, what was measured and what compensation it had."""

    parts: tuple[int, ...]
    measured: tuple[float, ...]
    compensation: tuple[float, ...]
    desired: float
    tolerance: float
    e_lim: float
    uncompensated: tuple[float, ...] | None = None
    alarms: tuple[tuple[int, str], ...] = field(default_factory=tuple)
    # (part, first reading) where the law asked again before deciding: `measured` is the second
    remeasured: tuple[tuple[int, float], ...] = field(default_factory=tuple)
    # (part, kind) of each process event: it happened before that part was ground
    events: tuple[tuple[int, str], ...] = field(default_factory=tuple)
    title: str = "ncpost run chart"
    # one line per acknowledged alarm: who, when, cause, action (ncpost.loop.store.Alarm)
    acknowledgements: tuple[str, ...] = field(default_factory=tuple)
    feature: str = "main"  # the part's feature this run is of

    def capability(self) -> Capability:
        return capability(self.measured, self.desired, self.tolerance)

    def wear(self) -> WearCapability | None:
        """The sawtooth (tool-wear) index, the segments cut where the events say."""
        index = {part: i for i, part in enumerate(self.parts)}
        starts = [index[p] for p, kind in self.events if kind in NEW_SEGMENT and p in index]
        return wear_capability(self.measured, self.desired, self.tolerance, starts)


def chart_png(*runs: Run) -> bytes:
    """The run chart: dimension with tolerance and dead band above, compensation below; with
    several runs (one per feature) one chart each, stacked, 600 pixels high each."""
    if not runs or not all(run.parts for run in runs):
        raise BadInput("nothing to chart: no measured parts")
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    width, height = CHART_SIZE_IN
    fig, axes = plt.subplots(
        2 * len(runs), 1, figsize=(width, height * len(runs)), dpi=CHART_DPI,
        gridspec_kw={"height_ratios": [3, 1.3] * len(runs)}, squeeze=False,
    )
    for index, run in enumerate(runs):
        top, bottom = axes[2 * index][0], axes[2 * index + 1][0]
        bottom.sharex(top)
        _draw(top, bottom, run)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=CHART_DPI)
    plt.close(fig)
    return buffer.getvalue()


def _draw(top: Any, bottom: Any, run: Run) -> None:
    from matplotlib.ticker import MaxNLocator

    top.tick_params(labelbottom=False)
    d, t, e = run.desired, run.tolerance, run.e_lim
    top.axhspan(d - t, d + t, color="#d8f0d8", label=f"tolerance ±{t}")
    if e > 0:  # the law's own band (robust has none by default), not the profile's e_lim
        top.axhspan(d - e, d + e, color="#b8e0b8", label=f"dead band ±{e}")
    top.axhline(d, color="#2a7a2a", linewidth=0.8)
    if run.uncompensated is not None:
        top.plot(run.parts, run.uncompensated, color="#1f5fbf", linewidth=1, marker=".",
                 label="without compensation")
    top.plot(run.parts, run.measured, color="black", linewidth=1.2, marker="o", markersize=3,
             label="measured")
    if run.remeasured:
        top.plot([p for p, _ in run.remeasured], [m for _, m in run.remeasured], linestyle="none",
                 marker="x", markersize=7, markeredgewidth=1.5, color=REMEASURED_COLOR,
                 label="first reading, measured again")
    for i, (part, kind) in enumerate(run.events):
        # between the part before and the part it came before: "before part k"
        top.axvline(part - 0.5, color=EVENT_COLOR, linewidth=1.2, linestyle=":",
                    label="process event" if i == 0 else None)
        top.annotate(kind, (part - 0.5, d - t), fontsize=7, color=EVENT_COLOR, rotation=90,
                     va="bottom", ha="right")
    for part, kind in run.alarms:
        top.axvline(part, color="#d62728", linewidth=0.8, linestyle="--")
        top.annotate(kind, (part, d + t), fontsize=7, color="#d62728", rotation=90,
                     va="bottom", ha="right")
    top.set_ylabel("dimension (mm)")
    top.set_title(run.title)
    top.legend(loc="best", fontsize=8, ncol=2)  # not over a far first reading
    top.grid(alpha=0.3)
    bottom.step(run.parts, run.compensation, where="mid", color="#9467bd")
    bottom.axhline(0, color="grey", linewidth=0.6)
    bottom.set_ylabel("compensation (mm)")
    bottom.set_xlabel("part")
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    bottom.grid(alpha=0.3)


def _fmt(value: float | None, digits: int = 4) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def summary_rows(cap: Capability, wear: WearCapability | None = None) -> list[tuple[str, str]]:
    """The capability table; with `wear`, the sawtooth index beside Cpk and which applies."""
    rows = [
        ("parts", str(cap.parts)),
        ("in tolerance", f"{cap.in_tolerance} ({cap.share_in_tolerance:.1%})"),
        ("largest error (mm)", _fmt(cap.max_abs_error)),
        ("mean (mm)", _fmt(cap.mean, 5)),
        ("sigma (mm)", _fmt(cap.sigma, 5)),
        ("Cp", _fmt(cap.cp, 2)),
        ("Cpk", _fmt(cap.cpk, 2)),
    ]
    if wear is None:
        return rows
    if wear.applies:
        which = (f"the sawtooth index: {wear.segments - 1} dressings or restarts, wear "
                 f"{wear.rate * 1000:.3f} um per part (t = {wear.rate_t:.1f})")
    else:
        which = (f"Cpk: no wear between dressings (t = {wear.rate_t:.1f})" if wear.segments > 1
                 else "Cpk: no dressing recorded")
    return rows + [
        ("wear: sigma within (mm)", _fmt(wear.sigma_within, 5)),
        ("wear: Cp within", _fmt(wear.cp_within, 2)),
        ("wear: Cpk sawtooth", _fmt(wear.cpk_sawtooth, 2)),
        ("wear: mean travel / allowed (mm)",
         f"{_fmt(wear.travel)} / {_fmt(wear.allowed_travel)}"),
        ("wear: method", wear.method),
        ("applies", which),
    ]


CAPABILITY_COLUMNS = ("parts", "in tolerance", "largest error (mm)", "mean (mm)", "sigma (mm)",
                      "Cp", "Cpk")


def capability_line(run: Run) -> str:
    """One feature's capability in one line, for the command line."""
    rows = dict(summary_rows(run.capability()))
    return f"{run.feature}: " + ", ".join(f"{name} {rows[name]}" for name in CAPABILITY_COLUMNS)


def report_html(*runs: Run) -> str:
    """The report page; several runs (one per feature): one capability row and one run chart
    per feature."""
    if len(runs) > 1:
        return _features_html(runs)
    (run,) = runs
    png = base64.b64encode(chart_png(run)).decode("ascii")
    rows = "\n".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
        for k, v in summary_rows(run.capability(), run.wear())
    )
    alarms = "".join(
        f"<li>part {p}: {html.escape(kind)}</li>" for p, kind in run.alarms
    ) or "<li>none</li>"
    again = "".join(
        f"<li>part {p}: first reading {m:.4f}, measured again</li>" for p, m in run.remeasured
    ) or "<li>none</li>"
    events = "".join(
        f"<li>before part {p}: {html.escape(kind)}</li>" for p, kind in run.events
    ) or "<li>none</li>"
    acks = "".join(f"<li>{html.escape(line)}</li>" for line in run.acknowledgements
                   ) or "<li>none</li>"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(run.title)}</title>
<style>body{{font-family:sans-serif;margin:1.5em}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:.25em .6em;text-align:left}}</style></head>
<body><h1>{html.escape(run.title)}</h1>
<img id="run-chart" alt="run chart" width="1000" height="600" src="data:image/png;base64,{png}">
<h2>Capability</h2><table id="capability">{rows}</table>
<h2>Alarms</h2><ul id="alarms">{alarms}</ul>
<h2>Re-measured</h2><ul id="remeasured">{again}</ul>
<h2>Process events</h2><ul id="events">{events}</ul>
<h2>Acknowledgements</h2><ul id="acknowledgements">{acks}</ul>
</body></html>
"""


def _features_html(runs: tuple[Run, ...]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in ("feature", *CAPABILITY_COLUMNS))
    rows = []
    for run in runs:
        values = dict(summary_rows(run.capability()))
        cells = "".join(f"<td>{html.escape(values[c])}</td>" for c in CAPABILITY_COLUMNS)
        rows.append(f"<tr><th>{html.escape(run.feature)}</th>{cells}</tr>")
    charts = []
    for run in runs:
        png = base64.b64encode(chart_png(run)).decode("ascii")
        name = html.escape(run.feature)
        lists = "".join(
            f"<h3>{title}</h3><ul>{items or '<li>none</li>'}</ul>" for title, items in (
                ("Alarms", "".join(f"<li>part {p}: {html.escape(k)}</li>"
                                   for p, k in run.alarms)),
                ("Re-measured", "".join(f"<li>part {p}: first reading {m:.4f}, measured "
                                        "again</li>" for p, m in run.remeasured)),
                ("Process events", "".join(f"<li>before part {p}: {html.escape(k)}</li>"
                                           for p, k in run.events))))
        charts.append(f'<section id="feature-{name}"><h2>{name}</h2>'
                      f'<img alt="run chart of {name}" width="1000" height="600" '
                      f'src="data:image/png;base64,{png}">{lists}</section>')
    acks = "".join(f"<li>{html.escape(line)}</li>" for line in runs[0].acknowledgements
                   ) or "<li>none</li>"
    title = html.escape(runs[0].title)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:1.5em}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:.25em .6em;text-align:left}}</style></head>
<body><h1>{title}</h1>
<h2>Capability</h2><table id="capability"><tr>{head}</tr>{"".join(rows)}</table>
{"".join(charts)}
<h2>Acknowledgements</h2><ul id="acknowledgements">{acks}</ul>
</body></html>
"""


def write_report(run: Run | Sequence[Run], output: Path) -> None:
    """Write a `.png` chart or a self-contained `.html` report, atomically (one run, or one
    per feature)."""
    runs = (run,) if isinstance(run, Run) else tuple(run)
    suffix = output.suffix.lower()
    if suffix == ".png":
        atomic_write_bytes(output, chart_png(*runs))
    elif suffix in (".html", ".htm"):
        atomic_write_text(output, report_html(*runs))
    else:
        raise BadInput("report must end in .png or .html", source=output)


def run_from_state(state: Path, profile: object | None = None) -> Run:
    """What the service saw of the profile's first feature (of a profile without features:
    everything), as `runs_from_state` gives it."""
    return runs_from_state(state, profile)[0]


def runs_from_state(state: Path, profile: object | None = None) -> list[Run]:
    """What the service saw, one run per feature (in the profile's order; a feature the state
    knows but the profile does not, after them): the final decision of every part, alarms, and
    the uncompensated series when one is known (a `uncompensated.csv` beside the store, as the
    demo writes; with a `feature` column for several features)."""
    from ncpost.loop.store import Store
    from ncpost.profile import Profile, load_profile

    with Store(state, create=False, check=True) as store:
        config = store.meta("config") or {}
        if not isinstance(profile, Profile):
            source = config.get("profile") if isinstance(config, dict) else None
            profile = load_profile(source) if source and Path(source).exists() \
                else load_profile()
        known = profile.feature_names
        stored = store.decided_features()
        if not stored:
            raise BadInput("no decisions stored yet: nothing to report", source=state)
        names = [n for n in known if n in stored] + [n for n in stored if n not in known]
        alarms = store.alarms()
        acknowledgements = tuple(line for a in alarms
                                 if (line := a.acknowledgement()) is not None)
        runs = []
        for name in names:
            decisions = store.final_decisions(feature=name)
            feature = profile.feature_named(name) if name in known else None
            runs.append(Run(
                parts=tuple(d.part for d in decisions),
                measured=tuple(d.measured for d in decisions),
                compensation=tuple(d.applied for d in decisions),
                desired=feature.desired if feature else profile.process.desired,
                tolerance=feature.tolerance if feature else profile.process.tolerance,
                e_lim=make_law(profile.for_feature(name) if feature else profile).dead_band(),
                uncompensated=_uncompensated(Path(state), name, decisions),
                alarms=tuple((a.part, a.kind) for a in alarms if a.part is not None
                             and a.feature in (None, name)),
                remeasured=tuple(store.remeasured(feature=name)),
                events=tuple((e["part"], e["kind"]) for e in store.events()
                             if e["feature"] in (None, name)),
                acknowledgements=acknowledgements,
                title=f"ncpost run chart: {Path(state).resolve()}"
                      + ("" if len(names) == 1 and name == known[0] else f" ({name})"),
                feature=name,
            ))
    return runs


def _uncompensated(state: Path, feature: str, decisions: Sequence[Any]
                   ) -> tuple[float, ...] | None:
    from ncpost.sim.series import load_series, series_features

    sidecar = state / "uncompensated.csv"
    if not sidecar.exists():
        return None
    names = series_features(sidecar.read_text(encoding="utf-8"), str(sidecar))
    if names and feature not in names:
        return None
    known = load_series(sidecar, feature if names else None)
    by_part = dict(zip(known.parts, known.dimension, strict=True))
    if all(d.part in by_part for d in decisions):
        return tuple(by_part[d.part] for d in decisions)
    return None

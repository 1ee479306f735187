"""Run charts and capability summaries: what a process engineer looks at before trusting ncpost."""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass, field
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_write_bytes, atomic_write_text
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

    def capability(self) -> Capability:
        return capability(self.measured, self.desired, self.tolerance)

    def wear(self) -> WearCapability | None:
        """The sawtooth (tool-wear) index, the segments cut where the events say."""
        index = {part: i for i, part in enumerate(self.parts)}
        starts = [index[p] for p, kind in self.events if kind in NEW_SEGMENT and p in index]
        return wear_capability(self.measured, self.desired, self.tolerance, starts)


def chart_png(run: Run) -> bytes:
    """The run chart: dimension with tolerance and dead band above, compensation below."""
    if not run.parts:
        raise BadInput("nothing to chart: no measured parts")
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, (top, bottom) = plt.subplots(
        2, 1, sharex=True, figsize=CHART_SIZE_IN, dpi=CHART_DPI,
        gridspec_kw={"height_ratios": [3, 1.3]},
    )
    d, t, e = run.desired, run.tolerance, run.e_lim
    top.axhspan(d - t, d + t, color="#d8f0d8", label=f"tolerance ±{t}")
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
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=CHART_DPI)
    plt.close(fig)
    return buffer.getvalue()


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


def report_html(run: Run) -> str:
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


def write_report(run: Run, output: Path) -> None:
    """Write a `.png` chart or a self-contained `.html` report, atomically."""
    suffix = output.suffix.lower()
    if suffix == ".png":
        atomic_write_bytes(output, chart_png(run))
    elif suffix in (".html", ".htm"):
        atomic_write_text(output, report_html(run))
    else:
        raise BadInput("report must end in .png or .html", source=output)


def run_from_state(state: Path, profile: object | None = None) -> Run:
    """What the service saw: the final decision of every part, alarms, and the uncompensated
    series when one is known (a `uncompensated.csv` beside the store, as the demo writes)."""
    from ncpost.loop.store import Store
    from ncpost.profile import Profile, load_profile
    from ncpost.sim.series import load_series

    with Store(state, create=False, check=True) as store:
        decisions = store.final_decisions()
        alarms = tuple((a.part, a.kind) for a in store.alarms() if a.part is not None)
        remeasured = tuple(store.remeasured())
        events = tuple((e["part"], e["kind"]) for e in store.events())
        acknowledgements = tuple(line for a in store.alarms()
                                 if (line := a.acknowledgement()) is not None)
        config = store.meta("config") or {}
    if not decisions:
        raise BadInput("no decisions stored yet: nothing to report", source=state)
    if not isinstance(profile, Profile):
        source = config.get("profile") if isinstance(config, dict) else None
        profile = load_profile(source) if source and Path(source).exists() else load_profile()
    uncompensated = None
    sidecar = Path(state) / "uncompensated.csv"
    if sidecar.exists():
        known = load_series(sidecar)
        by_part = dict(zip(known.parts, known.dimension, strict=True))
        if all(d.part in by_part for d in decisions):
            uncompensated = tuple(by_part[d.part] for d in decisions)
    return Run(
        parts=tuple(d.part for d in decisions),
        measured=tuple(d.measured for d in decisions),
        compensation=tuple(d.applied for d in decisions),
        desired=profile.process.desired,
        tolerance=profile.process.tolerance,
        e_lim=profile.law.e_lim,
        uncompensated=uncompensated,
        alarms=alarms,
        remeasured=remeasured,
        events=events,
        acknowledgements=acknowledgements,
        title=f"ncpost run chart: {Path(state).resolve()}",
    )

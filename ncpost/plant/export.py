"""`ncpost export`: the readings of a state folder as Q-DAS AQDEF (.dfq) or CSV, atomically."""

from __future__ import annotations

import csv
import enum
import io
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.fsutil import atomic_writer
from ncpost.loop.store import Store
from ncpost.plant.dfq import dfq_bytes
from ncpost.plant.features import Feature, FeatureReading, features, readings, state_profile

CSV_COLUMNS = ("feature", "part", "value", "k0002", "use", "measured_at", "record", "reason")


class Format(enum.StrEnum):
    DFQ = "dfq"
    CSV = "csv"


def csv_bytes(chars: list[tuple[Feature, list[FeatureReading]]]) -> bytes:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for _, found in chars:
        for r in found:
            writer.writerow([r.feature, r.part, format(r.value, "f"), int(r.use),
                             r.use.name.lower(), r.measured_at.isoformat().replace("+00:00", "Z"),
                             r.record, r.why or ""])
    return out.getvalue().encode("utf-8")


def export(state: Path, fmt: str, output: Path, profile: str | Path | None = None,
           machine: str | None = None) -> int:
    """Write the export; returns the number of readings. Nothing is written on an error."""
    try:
        chosen = Format(fmt)
    except ValueError:
        raise BadInput(f"'{fmt}' is not one of {', '.join(f.value for f in Format)}",
                       key="--format") from None
    if not output.parent.is_dir():
        raise BadInput("the output's folder does not exist", source=output)
    prof = state_profile(state, profile)
    with Store(state, create=False, check=True) as store:
        found = readings(store)
    chars = [(f, [r for r in found if r.feature == f.name]) for f in features(prof)]
    if chosen is Format.DFQ:
        data = dfq_bytes(prof.nc.program_name, f"ncpost {Path(prof.source or 'profile').stem}",
                         machine, chars)
    else:
        data = csv_bytes(chars)
    with atomic_writer(output) as handle:
        handle.write(data)
    return len(found)

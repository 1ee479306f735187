"""A profile whose features have outputs of their own (a LinuxCNC tool offset, an offset
program), beside the service tests' MASTER, for `ncpost serve` as a subprocess."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from support.service import MASTER

DESIRED = 9.435


def output_profile(folder: Path, outputs: Mapping[str, Mapping[str, Any]]) -> Path:
    """`profile.toml` in `folder` with one `[[feature]]` per entry of `outputs` (feature name
    -> its `[feature.output]` keys), each desired at DESIRED; inbox, jobs and state beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "master.nc").write_text(MASTER)
    for sub in ("inbox", "jobs", "state"):
        (folder / sub).mkdir(exist_ok=True)
    features = []
    for name, output in outputs.items():
        keys = "\n".join(f"{key} = {json.dumps(value)}" for key, value in output.items())
        features.append(f'[[feature]]\nname = "{name}"\ndesired = {DESIRED}\n'
                        f"[feature.output]\n{keys}\n")
    path = folder / "profile.toml"
    path.write_text(f"""
[process]
desired = {DESIRED}
tolerance = 0.005
[law]
name = "smtilc"
[nc]
dialect = "fanuc"
master = "master.nc"
[service]
inbox = "inbox"
jobs = "jobs"
state = "state"
settle = 0.3
master_settle = 0.0
drop_retry_min = 0.1
drop_retry_max = 0.4
""" + "\n".join(features))
    return path

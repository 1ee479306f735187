"""The stepped shaft (three features) for service tests: its profile beside a test folder,
its records."""

from __future__ import annotations

import json
from decimal import Decimal
from pathlib import Path

from ncpost.profile import PROFILE_DIR
from support.run import ROOT

MASTER = ROOT / "sample_programs" / "stepped_shaft_fanuc.nc"


def shaft_profile(root: Path) -> Path:
    text = (PROFILE_DIR / "stepped_shaft_fanuc.toml").read_text()
    text = text.replace("../sample_programs/stepped_shaft_fanuc.nc", str(MASTER))
    text = text.replace("[service]\n", '[service]\ninbox = "inbox"\njobs = "jobs"\n'
                        'state = "state"\nsettle = 0\nmaster_settle = 0.0\n', 1)
    for sub in ("inbox", "jobs", "state"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    path = root / "profile.toml"
    path.write_text(text)
    return path


def record(part: int, feature: str, value: Decimal) -> str:
    return json.dumps({"part": part, "feature": feature, "dimension": float(value), "unit": "mm",
                       "gauge": "MT60K-3CH", "measured_at": f"2026-12-15T09:00:{part:02d}.000Z",
                       "raw": f"+{str(value):>10}  =A"})

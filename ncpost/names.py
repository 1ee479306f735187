"""Names that several inputs carry (a profile's feature, a record's, an event's, a master's
section): one rule, so that a name one of them takes no other refuses."""

from __future__ import annotations

import re

FEATURE_NAME = re.compile(r"[A-Za-z0-9_-]{1,32}", re.ASCII)  # whole name: fullmatch
FEATURE_RULE = "letters, digits, '_' or '-', at most 32 characters"

__all__ = ["FEATURE_NAME", "FEATURE_RULE"]

"""The learning laws by their contract names, and how to build one from a machine profile."""

from __future__ import annotations

import importlib
from dataclasses import asdict
from typing import Any

from ncpost.laws.base import ACTIONS, Decision, Law, Settings, dec
from ncpost.laws.params import Param, check_params
from ncpost.laws.registry import LAWS, check_law, law_class, register

# Importing a law's module registers it; this order is the bench's column order.
for _module in ("baseline", "smtilc", "learning", "r2r", "nullband", "robust"):
    importlib.import_module(f"ncpost.laws.{_module}")


def settings_from_profile(profile: Any) -> Settings:
    return Settings(
        desired=profile.process.desired,
        e_lim=profile.law.e_lim,
        c_max=profile.law.c_max,
        com_limit=profile.law.com_limit,
        axis_per_dimension=profile.axis.axis_per_dimension,
        resolution=profile.axis.resolution,
        tolerance=profile.process.tolerance,
    )


def make_law(profile: Any, name: str | None = None, params: dict[str, float] | None = None) -> Law:
    """Build the profile's law (or `name`), with the profile's params for that law plus `params`.

    Profile params belong to the profile's own law; when another law is asked for, only the
    parameters it knows are carried over, so `--law ptype` works with the paper's profile.
    """
    law_name = name or profile.law.name
    cls = law_class(law_name)
    merged = dict(profile.law.params)
    if law_name != profile.law.name:
        merged = {k: v for k, v in merged.items() if k in cls.PARAMS}
    merged.update(params or {})
    return cls(settings_from_profile(profile), **merged)


def law_from_state(state: dict[str, Any]) -> Law:
    """Rebuild a law exactly as it was saved."""
    cls = law_class(state["law"])
    law = cls(Settings(**state["settings"]), **state["params"])
    law.restore(state)
    return law


def under_settings(state: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """A saved law state under the machine's settings of now: the target, tolerance, dead band,
    limits and axis are facts of the machine and the part that an operator changes in the
    profile on purpose (a lower com_limit must hold from the next start); what the law learned
    and its own parameters stay as saved."""
    return {**state, "settings": asdict(settings)}


__all__ = [
    "ACTIONS", "LAWS", "Decision", "Law", "Param", "Settings", "check_law", "check_params", "dec",
    "law_class", "law_from_state", "make_law", "register", "settings_from_profile",
    "under_settings",
]

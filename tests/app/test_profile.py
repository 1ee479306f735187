"""The built-in profile defaults are the shipped paper profile, so where the file is not found
(a wheel installed without machine_profiles/) nothing the user relies on changes silently."""

import pytest

from ncpost.errors import BadInput
from ncpost.laws import make_law
from ncpost.profile import (
    DEFAULT_PROFILE_NAME,
    PROFILE_DIR,
    Profile,
    load_profile,
    profile_from_dict,
)


def test_built_in_defaults_equal_the_shipped_default_profile():
    shipped = load_profile(PROFILE_DIR / f"{DEFAULT_PROFILE_NAME}.toml")
    built_in = Profile()
    # only where the file names a neighbouring file does it differ: the master program
    assert shipped.nc.master is not None and built_in.nc.master is None
    for section in ("process", "axis", "gauge", "service", "web"):
        assert getattr(built_in, section) == getattr(shipped, section), section
    assert built_in.nc.model_copy(update={"master": shipped.nc.master}) == shipped.nc
    assert built_in.law.model_copy(update={"params": shipped.law.params}) == shipped.law
    # the file's law parameters are the law's own defaults (the paper's)
    assert make_law(built_in).state() == make_law(shipped).state()


def test_hold_on_takes_every_alarm_kind_and_the_error_lists_them():
    from ncpost.loop.alarms import KINDS, AlarmKind

    assert set(KINDS) == set(AlarmKind)  # every kind is described for the operator
    for kind in AlarmKind:
        profile = profile_from_dict({"service": {"hold_on": [kind.value]}})
        assert profile.service.hold_on == (kind,)
    with pytest.raises(BadInput) as refused:
        profile_from_dict({"service": {"hold_on": ["part_ordr"]}})
    message = refused.value.one_line()
    assert "service.hold_on" in message
    assert all(f"'{kind.value}'" in message for kind in AlarmKind)


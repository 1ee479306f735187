"""The series character of a gauge line (column 15: A actual, S min, G max, D difference,
blank single) says what the value is. Only the series the profile takes for the part's size
(`gauge.series`, "A " by default) is a reading; a min, max or spread line was filed as the
part's size before (a D line, the spread of a series, is a few um: plausibility caught it only
by luck of the band; an S or G line was learned from as the size)."""

from __future__ import annotations

import itertools
from decimal import Decimal

import pytest

from ncpost.errors import BadInput
from ncpost.gauge.protocols import find_protocol
from ncpost.gauge.records import SERIES_CHARS, format_line
from ncpost.gauge.verdict import judge
from ncpost.profile import profile_from_dict

# every setting a profile may name: the non-empty subsets of the size series, in any order
SETTINGS = [''.join(p) for n in (1, 2, 3, 4) for c in itertools.combinations("SAG ", n)
            for p in itertools.permutations(c)]


def _profile(series: str | None):
    return profile_from_dict({"gauge": {} if series is None else {"series": series}})


@pytest.mark.parametrize("series", [None, *SETTINGS])
@pytest.mark.parametrize("char", list(SERIES_CHARS))
def test_only_the_size_series_is_a_reading(series, char):
    profile = _profile(series)
    for value in ("9.4362", "9.4300", "0.0021"):
        line = format_line(Decimal(value), series=char)
        verdict = judge(line, find_protocol("nd28x"), profile)
        taken = char in (series if series is not None else "A ")
        assert verdict.final and verdict.value == Decimal(value)
        if taken and value != "0.0021":
            assert verdict.why is None
        elif not taken:
            assert verdict.why is not None and verdict.why.startswith(
                f"implausible: a series '{char}' line")
            assert f"gauge.series = {profile.gauge.series!r}" in verdict.why


@pytest.mark.parametrize(("series", "says"), [
    ("", "at least one series character"),
    ("D", "D is the difference of a series"),
    ("AD", "D is the difference of a series"),
    ("AX", "'X' is no series character"),
    ("a", "'a' is no series character"),
    ("AA", "named twice"),
])
def test_a_bad_setting_is_named_with_its_value(series, says):
    with pytest.raises(BadInput) as caught:
        _profile(series)
    message = str(caught.value)
    assert "gauge.series" in message and says in message
    assert repr(series) in message  # the value as written

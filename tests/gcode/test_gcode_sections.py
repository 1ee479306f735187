"""Feature sections: a stepped shaft with three ground diameters, each section's X moved by its
own feature's offset (exact expected output per dialect, rs274 for LinuxCNC), the bulk path equal
to the line-by-line path, and every kind of bad marker refused in one line."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.gcode import assert_shifted, canonical

from ncpost.errors import BadInput
from ncpost.gcode import rewrite_feature_lines
from ncpost.gcode.plan import build_section_plans
from ncpost.profile import profile_from_dict

OFFSETS = {"od1": Decimal("0.004"), "od2": Decimal("-0.0016"), "od3": Decimal("0.0125")}


def rewrite(text: str, dialect: str, offsets=OFFSETS, fast: bool = True, **nc: object) -> str:
    profile = profile_from_dict({"nc": {"dialect": dialect, **nc}})
    return "".join(rewrite_feature_lines(text.splitlines(keepends=True), offsets, profile,
                                         source="shaft", fast=fast))


def refusal(text: str, dialect: str = "linuxcnc", offsets=OFFSETS, **nc: object) -> str:
    with pytest.raises(BadInput) as info:
        rewrite(text, dialect, offsets, **nc)
    return info.value.one_line()


SHAFT = {
    "fanuc": """%
O2000 (STEPPED SHAFT)
G21 G90 G18 G40
G0 X40. Z2.
(NCPOST FEATURE=od1)
G1 X20. Z0. F0.2
G1 X20. Z-15.
(NCPOST END)
G0 X40.
(NCPOST FEATURE=od2)
G1 X25. Z-15.
G1 X25. Z-30.
(NCPOST END)
G0 X40.
(NCPOST FEATURE=od3)
G1 X30. Z-30.
G1 X30. Z-45.
(NCPOST END)
G0 X60. Z5.
M30
%
""",
    "sinumerik": """%_N_SHAFT_MPF
G71 G90 G18
G0 X40 Z2
; NCPOST FEATURE=od1
G1 X20 Z0 F0.2
X=AC(20) Z-15
; NCPOST END
G0 X40
; NCPOST FEATURE=od2
G1 X25 Z-15
G1 X25 Z-30
; NCPOST END
G0 X40
; NCPOST FEATURE=od3
G1 X30 Z-30
G1 X30 Z-45
; NCPOST END
G0 X60 Z5
M30
""",
    "linuxcnc": """%
G21 G90 G18 G8
G0 X40 Z2
(NCPOST FEATURE=od1)
G1 X20 Z0 F100
G1 X20 Z-15
(NCPOST END)
G0 X40
(NCPOST FEATURE=od2)
G1 X25 Z-15
G2 X25 Z-30 I0 K-7.5
(NCPOST END)
G0 X40
(NCPOST FEATURE=od3)
G1 X30 Z-30
G1 X30 Z-45
(NCPOST END)
G0 X60 Z5
M2
%
""",
}
# Written by hand: od1 +0.004, od2 -0.0016, od3 +0.0125; outside the sections nothing moves.
EXPECTED = {
    "fanuc": SHAFT["fanuc"].replace("G1 X20. Z0.", "G1 X20.004 Z0.").replace(
        "G1 X20. Z-15.", "G1 X20.004 Z-15.").replace("G1 X25. Z-15.", "G1 X24.9984 Z-15.").replace(
        "G1 X25. Z-30.", "G1 X24.9984 Z-30.").replace("G1 X30. Z-30.", "G1 X30.0125 Z-30.").replace(
        "G1 X30. Z-45.", "G1 X30.0125 Z-45."),
    "sinumerik": SHAFT["sinumerik"].replace("G1 X20 Z0", "G1 X20.004 Z0").replace(
        "X=AC(20) Z-15", "X=AC(20.004) Z-15").replace("G1 X25 Z-15", "G1 X24.9984 Z-15").replace(
        "G1 X25 Z-30", "G1 X24.9984 Z-30").replace("G1 X30 Z-30", "G1 X30.0125 Z-30").replace(
        "G1 X30 Z-45", "G1 X30.0125 Z-45"),
    "linuxcnc": SHAFT["linuxcnc"].replace("G1 X20 Z0", "G1 X20.004 Z0").replace(
        "G1 X20 Z-15", "G1 X20.004 Z-15").replace("G1 X25 Z-15", "G1 X24.9984 Z-15").replace(
        "G2 X25 Z-30", "G2 X24.9984 Z-30").replace("G1 X30 Z-30", "G1 X30.0125 Z-30").replace(
        "G1 X30 Z-45", "G1 X30.0125 Z-45"),
}


@pytest.mark.parametrize("dialect", sorted(SHAFT))
@pytest.mark.parametrize("fast", [True, False])
def test_each_section_moves_by_its_own_offset(dialect: str, fast: bool) -> None:
    out = rewrite(SHAFT[dialect], dialect, fast=fast)
    assert out == EXPECTED[dialect]
    assert out.count("\n") == SHAFT[dialect].count("\n")
    assert sum(a != b for a, b in zip(out.splitlines(), SHAFT[dialect].splitlines(),
                                      strict=True)) == 6


def test_rs274_sees_each_section_moved_by_its_offset(rs274: str, tmp_path: Path) -> None:  # noqa: F811
    master = SHAFT["linuxcnc"]
    shifted = rewrite(master, "linuxcnc")
    original = canonical(rs274, master, tmp_path, "master.ngc")
    rewritten = canonical(rs274, shifted, tmp_path, "shifted.ngc")
    # per move: which feature it belongs to (the G0 moves between sections belong to none)
    moves = [None, "od1", "od1", None, "od2", "od2", None, "od3", "od3", None]
    for feature in OFFSETS:  # compare one feature at a time: the others' moves unchanged
        statuses = [move == feature for move in moves]
        only = {name: (value if name == feature else Decimal(0))
                for name, value in OFFSETS.items()}
        alone = canonical(rs274, rewrite(master, "linuxcnc", only), tmp_path, f"{feature}.ngc")
        assert_shifted(original, alone, statuses, OFFSETS[feature])
    assert len([c for c in rewritten if c[0] in ("STRAIGHT_FEED", "STRAIGHT_TRAVERSE",
                                                  "ARC_FEED")]) == len(moves)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("G90 G0 X1\n(NCPOST END)\nM2\n", "shaft:2: NCPOST END without an open feature section"),
        ("G90 G0 X1\n(NCPOST FEATURE=od1)\nG1 X2\nM2\n",
         "shaft:2: the section of feature od1 is not closed (NCPOST END)"),
        ("G90 G0 X1\n(NCPOST FEATURE=od1)\n(NCPOST FEATURE=od2)\n(NCPOST END)\nM2\n",
         "shaft:3: feature section od2 inside the section of od1 (opened at line 2): sections "
         "do not nest"),
        ("G90 G0 X1\n(NCPOST FEATURE=bore)\nG1 X2\n(NCPOST END)\nM2\n",
         "shaft:2: unknown feature bore (features: od1, od2, od3)"),
        ("G90 G0 X1\n(NCPOST FEATURE=od1)\nG1 X2\n(NCPOST END)\nM2\n",
         "shaft: feature od2 has no section in the program (NCPOST FEATURE=od2 ... NCPOST END)"),
        ("G90 G0 X1\nG1 X2 (NCPOST FEATURE=od1)\nM2\n",
         "shaft:2: a feature marker must be a comment line of its own: NCPOST FEATURE=<name> or "
         "NCPOST END"),
        ("G90 G0 X1\n(NCPOST FEATURE=od1 extra)\nM2\n", "shaft:2: a feature marker must be"),
        ("G90 G0 X1\n; NCPOST END\nM2\n", "shaft:2: NCPOST END without an open"),
        # an arc whose start a move outside its section put there
        ("G90 G18 G0 X1 Z0\n(NCPOST FEATURE=od1)\nG2 X2 Z-1 I1 K0\n(NCPOST END)\nM2\n",
         "shaft:3: arc from a position reached by an unshifted move"),
    ],
)
def test_bad_markers_are_refused_in_one_line(text: str, problem: str) -> None:
    offsets = {"od1": OFFSETS["od1"]} if "od2 has no" not in problem and "od2" not in text \
        and "bore" not in text else OFFSETS
    assert refusal(text, offsets=offsets).startswith(problem)


def test_markers_in_the_dialects_comment_syntax_only_and_no_work_shift() -> None:
    # a SINUMERIK marker in a FANUC program is not a FANUC comment: refused as a marker
    assert refusal("G90 G0 X1.\n; NCPOST FEATURE=od1\nM30\n", "fanuc", {"od1": Decimal(1)}) \
        .startswith("shaft:2: a feature marker must be a comment line of its own")
    assert refusal(SHAFT["fanuc"], "fanuc", strategy="work-shift") == (
        "shaft: key 'nc.strategy': strategy work-shift shifts the whole program: features "
        "cannot have offsets of their own")
    with pytest.raises(BadInput, match="feature name"):
        rewrite(SHAFT["fanuc"], "fanuc", {"o d": Decimal(1)})


@st.composite
def sectioned(draw: st.DrawFn) -> tuple[str, str]:
    """Runs of plain moves (more than a chunk now and then) in and between sections."""
    dialect = draw(st.sampled_from(sorted(SHAFT)))
    point = "." if dialect == "fanuc" else ""
    comment = "; {}" if dialect == "sinumerik" else "({})"
    lines = [f"G90 G18 G0 X40{point} Z2{point}"]
    for name in draw(st.permutations(sorted(OFFSETS))):
        for _ in range(draw(st.integers(0, 3))):
            lines.append(f"G0 X{draw(st.integers(30, 60))}.5")
        lines.append(comment.format(f"NCPOST FEATURE={name}"))
        count = draw(st.sampled_from([1, 3, 50, 5000]))
        x = draw(st.integers(10, 30))
        lines += [f"G1 X{x}.{i % 10}{i % 7} Z-{i}.5" for i in range(count)]
        lines.append(comment.format("NCPOST END"))
    lines.append("M30")
    return dialect, "\n".join(lines) + "\n"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sectioned())
@pytest.mark.slow
def test_the_bulk_path_equals_the_line_by_line_path_with_sections(case) -> None:
    dialect, master = case
    assert rewrite(master, dialect) == rewrite(master, dialect, fast=False)


HEADERS = {"fanuc": ["(NCPOST PART=1 FEATURE=od1)", "(NCPOST PART=1 FEATURE=od2)"],
           "linuxcnc": ["(NCPOST PART=1 FEATURE=od1)"],
           "sinumerik": ["; NCPOST PART=1 FEATURE=od1", "; NCPOST PART=1 FEATURE=od3"]}


def streamed(master: str, dialect: str, offsets) -> str:
    profile = profile_from_dict({"nc": {"dialect": dialect}})
    try:
        return "".join(rewrite_feature_lines(master.splitlines(keepends=True), offsets, profile,
                                             source="shaft", headers=HEADERS[dialect]))
    except BadInput as exc:
        return "refused: " + exc.one_line()


def rendered(master: str, dialect: str, offsets) -> str | None:
    profile = profile_from_dict({"nc": {"dialect": dialect}})
    plans = build_section_plans(master.encode(), profile, sorted(offsets), source="shaft")
    if plans is None:
        return None
    try:
        return plans.render(offsets, HEADERS[dialect]).decode()
    except BadInput as exc:
        return "refused: " + exc.one_line()


@pytest.mark.parametrize("dialect", sorted(SHAFT))
def test_section_plans_render_the_streaming_bytes(dialect: str) -> None:
    for offsets in (OFFSETS, {"od1": Decimal(0), "od2": Decimal("1.5"), "od3": Decimal("-20")},
                    {"od1": Decimal("0.0000000001"), "od2": Decimal(0), "od3": Decimal(0)}):
        assert rendered(SHAFT[dialect], dialect, offsets) == streamed(SHAFT[dialect], dialect,
                                                                      offsets)
    bad = SHAFT[dialect].replace("NCPOST FEATURE=od3", "NCPOST FEATURE=od9")
    assert rendered(bad, dialect, OFFSETS) == streamed(bad, dialect, OFFSETS)
    assert streamed(bad, dialect, OFFSETS).startswith("refused: shaft:")


section_offsets = st.fixed_dictionaries(
    {name: st.decimals(min_value="-0.05", max_value="0.05", places=4) for name in OFFSETS})


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sectioned(), section_offsets)
@pytest.mark.slow
def test_section_plans_equal_streaming_on_generated_programs(case, offsets) -> None:
    dialect, master = case
    assert rendered(master, dialect, offsets) == streamed(master, dialect, offsets)

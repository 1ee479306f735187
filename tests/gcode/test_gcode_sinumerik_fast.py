"""SINUMERIK `X=AC(..)`/`X=IC(..)` on the fast path: the same bytes (or the same refusal) as
the line-by-line path, and the fast path really takes those blocks."""

from __future__ import annotations

import io
from decimal import Decimal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.gcode_programs import sinumerik_programs as programs

from ncpost.errors import BadInput
from ncpost.gcode.engine import CHUNK, Rewriter, text_blocks
from ncpost.profile import profile_from_dict


def profile(**nc: object):
    return profile_from_dict({"nc": {"dialect": "sinumerik", **nc}})


def outcome(master: str, offset: Decimal, nc: dict, *, fast: bool, block: int = 0) -> str:
    """The rewritten text, or the refusal's one-line message; `block` > 0: read as a file in
    text blocks of that size (the way rewrite_file reads), else as lines."""
    try:
        if block:
            handle = io.StringIO(master, newline="")
            rewriter = Rewriter(handle, offset, profile(**nc), source="t.mpf", fast=fast)
            return "".join(rewriter.pieces(text_blocks(handle, block)))
        lines = master.splitlines(keepends=True)
        return "".join(Rewriter(lines, offset, profile(**nc), source="t.mpf", fast=fast).pieces())
    except BadInput as exc:
        return "refused: " + exc.one_line()


def slow_lines(master: str, offset: str = "0.0016", **nc: object) -> tuple[str, list[str]]:
    """The output, and the lines that took the line-by-line path (only it reports edits)."""
    rewriter = Rewriter(master.splitlines(keepends=True), Decimal(offset), profile(**nc))
    slow: list[str] = []
    rewriter.on_edits = lambda content, eol, edits: slow.append(content)
    return "".join(rewriter.pieces()), slow


offsets = st.decimals(min_value="-0.05", max_value="0.05", places=4)
profiles = st.sampled_from([{}, {}, {}, {"diameter_mode": True}, {"strategy": "work-shift"}])
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.slow
@SETTINGS
@given(programs(), offsets, profiles)
def test_fast_path_gives_the_same_bytes_or_refusal_as_the_slow_path(master: str,
                                                                     offset: Decimal,
                                                                     nc: dict) -> None:
    assert outcome(master, offset, nc, fast=True) == outcome(master, offset, nc, fast=False)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs(), offsets, st.integers(min_value=1, max_value=200))
def test_file_blocks_give_the_same_bytes_or_refusal_as_the_slow_path(master: str,
                                                                     offset: Decimal,
                                                                     block: int) -> None:
    slow = outcome(master, offset, {}, fast=False)
    assert outcome(master, offset, {}, fast=True, block=block) == slow


def test_x_ac_and_x_ic_blocks_take_the_fast_path() -> None:
    # The bench's cycle: an X=AC approach per pass. More than a chunk of lines.
    passes = CHUNK // 2 + 10
    master = (
        "G90 G18 G0 X20 Z1\n"
        + "G1 X=AC(14.7779) F120\nG1 X14.7631 C2.5\n" * passes
        + "G91\n"
        + "X=AC(10.5) Z-1\nX-0.5\nx=ic(0.5) ; back\n" * 3
        + "M30\n"
    )
    out, slow = slow_lines(master)
    assert out == (
        "G90 G18 G0 X20.0016 Z1\n"
        + "G1 X=AC(14.7795) F120\nG1 X14.7647 C2.5\n" * passes
        + "G91\n"
        + "X=AC(10.5016) Z-1\nX-0.5\nx=ic(0.5) ; back\n" * 3
        + "M30\n"
    )
    assert slow == ["G90 G18 G0 X20 Z1", "G91", "M30"]


def test_x_ac_per_line_factors_under_g91_diamon_and_diam90() -> None:
    master = (
        "G90 G18 DIAMON G0 X40 Z1\nG91\nX=AC(38) Z-1\nX-1\nX=IC(-1)\n"
        "G90 DIAM90\nX=AC(36)\nX35\nDIAMOF\nX=AC(17.5)\nX17\nG91\nX=AC(17.4)\nX-1\nM30\n"
    )
    out, slow = slow_lines(master)
    assert out == (
        "G90 G18 DIAMON G0 X40.0032 Z1\nG91\nX=AC(38.0032) Z-1\nX-1\nX=IC(-1)\n"
        "G90 DIAM90\nX=AC(36.0032)\nX35.0032\nDIAMOF\nX=AC(17.5016)\nX17.0016\nG91\n"
        "X=AC(17.4016)\nX-1\nM30\n"
    )
    assert slow == ["G90 G18 DIAMON G0 X40 Z1", "G91", "G90 DIAM90", "DIAMOF", "G91", "M30"]


def test_x_ac_after_an_unshifted_move_takes_the_slow_path_once() -> None:
    # From the machine position (SUPA) an X=AC under G91 is the first shifted move: the slow
    # path checks it (an arc would be refused); the fast path takes the ones after it.
    master = "G91 G18 G0 X1 Z1\nG0 SUPA X300\nG1 X=AC(20) Z0\nX=AC(19)\nX-1\nM30\n"
    out, slow = slow_lines(master)
    assert out == "G91 G18 G0 X1 Z1\nG0 SUPA X300\nG1 X=AC(20.0016) Z0\nX=AC(19.0016)\nX-1\nM30\n"
    assert slow == ["G91 G18 G0 X1 Z1", "G0 SUPA X300", "G1 X=AC(20) Z0", "M30"]


@pytest.mark.parametrize(
    ("tail", "match"),
    [
        ("G0 SUPA X300\nG2 X=AC(20) Z0 I1 K0\n", "arc from a position reached by an unshifted"),
        ("DIAM90\nX=AC(10)\n", "ambiguous"),
    ],
)
def test_x_ac_refusals_name_their_line_after_long_plain_runs(tail: str, match: str) -> None:
    # 2 lines, 6000 plain ones (X=AC and X=IC under G91 among them), the tail's second line
    body = "X=AC(14.5) Z-1\nX=IC(0.1)\nX-0.1\n" * 2000
    master = "G90 G18 G0 X20 Z1\nG91\n" + body + tail + "M30\n"
    for fast in (True, False):
        with pytest.raises(BadInput, match=match) as info:
            list(Rewriter(master.splitlines(keepends=True), Decimal("0.0016"), profile(),
                          source="t.mpf", fast=fast).pieces())
        assert info.value.one_line().startswith("t.mpf:6004: ")

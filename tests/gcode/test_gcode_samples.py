"""The sample programs are the generator's output, and the geometry is the paper's insert."""

from __future__ import annotations

import io
from decimal import Decimal
from pathlib import Path

import pytest
from support.run import ROOT

from ncpost.errors import BadInput
from ncpost.gcode import header_comment, measure_shift, rewrite_file, rewrite_lines
from ncpost.profile import load_profile, profile_relative
from ncpost.sim import samples

SAMPLES = ROOT / "sample_programs"


@pytest.mark.parametrize("dialect", sorted(samples.NAMES))
def test_committed_samples_are_the_generators_output(dialect: str) -> None:
    committed = (SAMPLES / samples.NAMES[dialect]).read_text(encoding="utf-8")
    assert committed == "".join(samples.program(dialect))


def test_the_wheel_touches_the_flanks_at_the_inscribed_radius() -> None:
    # A flank's normal is 72.5 degrees from the long diagonal (35-degree corner).
    for angle in (72.5, 107.5, 252.5, 287.5):
        assert samples.wheel_x(angle) == pytest.approx(9.435 / 2, abs=1e-9)
    # The acute corners reach furthest; stock adds to X one for one on the flanks.
    assert samples.wheel_x(0) > samples.wheel_x(90) > samples.wheel_x(72.5)
    assert samples.wheel_x(72.5, 0.02) == pytest.approx(9.435 / 2 + 0.02, abs=1e-9)


@pytest.mark.parametrize(
    ("name", "dialect", "file"),
    [
        ("paper_insert_grinder", "fanuc", "insert_35deg_fanuc.nc"),
        ("insert_grinder_sinumerik", "sinumerik", "insert_35deg_sinumerik.mpf"),
        ("insert_grinder_linuxcnc", "linuxcnc", "insert_35deg_linuxcnc.ngc"),
    ],
)
def test_profiles_point_at_their_samples(name: str, dialect: str, file: str) -> None:
    profile = load_profile(name)
    assert profile.nc.dialect == dialect
    assert profile_relative(profile, profile.nc.master).resolve() == (SAMPLES / file).resolve()


@pytest.mark.parametrize(
    ("master", "expected", "offset", "profile"),
    [
        ("fanuc_styles.nc", "fanuc_styles.expected-0.0125.nc", "-0.0125", None),
        ("sinumerik_modes.mpf", "sinumerik_modes.expected-0.004.mpf", "0.004",
         "insert_grinder_sinumerik"),
    ],
)
def test_edge_case_samples_give_the_hand_written_output(
    tmp_path: Path, master: str, expected: str, offset: str, profile: str | None
) -> None:
    out = tmp_path / "out"
    rewrite_file(SAMPLES / "edge" / master, Decimal(offset), load_profile(profile), out)
    assert out.read_bytes() == (SAMPLES / "edge" / expected).read_bytes()


def test_the_refused_sample_names_its_line(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match=r"refused_rotation.nc:2: G68") as info:
        rewrite_file(SAMPLES / "edge" / "refused_rotation.nc", Decimal("0.004"),
                     load_profile(), tmp_path / "out")
    assert info.value.line == 2
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("file", "profile"),
    [("insert_35deg_fanuc.nc", None), ("insert_35deg_sinumerik.mpf", "insert_grinder_sinumerik"),
     ("insert_35deg_linuxcnc.ngc", "insert_grinder_linuxcnc"),
     ("edge/sinumerik_modes.mpf", "insert_grinder_sinumerik"),
     ("edge/linuxcnc_lathe.ngc", "insert_grinder_linuxcnc")],
)
@pytest.mark.parametrize("offset", ["0.004", "-0.0016", "0"])
def test_measure_shift_reads_back_the_offset(file: str, profile: str | None, offset: str) -> None:
    prof = load_profile(profile)
    master = (SAMPLES / file).read_text(encoding="utf-8")
    header = header_comment(prof.nc.dialect, 7, Decimal(offset) * 2, Decimal(offset), "smtilc")
    program = "".join(rewrite_lines(io.StringIO(master, newline=""), Decimal(offset), prof,
                                    header=header))
    assert measure_shift(master, program, prof) == Decimal(offset)

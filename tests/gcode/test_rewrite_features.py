"""`ncpost rewrite` with a features profile: one --offset NAME=X per feature, each section's X
moved by its own offset and nothing else (exact expected files per dialect, rs274 for
LinuxCNC), one header line per feature, and every bad marker or option refused in one line."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from support.gcode import canonical
from support.run import ROOT

from ncpost.cli import run
from ncpost.profile import PROFILE_DIR

SAMPLES = ROOT / "sample_programs"
EXPECTED = ROOT / "tests" / "data" / "stepped_shaft"
SHAFT = PROFILE_DIR / "stepped_shaft_fanuc.toml"
MASTERS = {"fanuc": "stepped_shaft_fanuc.nc", "sinumerik": "stepped_shaft_sinumerik.mpf",
           "linuxcnc": "stepped_shaft_linuxcnc.ngc"}
OFFSETS = {"od1": "0.002", "od2": "-0.0015", "od3": "0.0042"}
OFFSET_ARGS = [f"--offset={name}={value}" for name, value in OFFSETS.items()]


def profile_for(dialect: str, folder: Path) -> Path:
    """The shipped stepped-shaft profile, for `dialect`'s sample master."""
    master = SAMPLES / MASTERS[dialect]
    text = SHAFT.read_text().replace('dialect = "fanuc"', f'dialect = "{dialect}"').replace(
        "../sample_programs/stepped_shaft_fanuc.nc", str(master)).replace(
        'extension = ".nc"', f'extension = "{master.suffix}"')
    path = folder / f"shaft_{dialect}.toml"
    path.write_text(text)
    return path


def invoke(*args: object, capsys) -> tuple[int, str, str]:
    code = run([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("dialect", sorted(MASTERS))
def test_each_section_moves_by_its_features_offset_exactly(dialect: str, tmp_path: Path,
                                                          capsys) -> None:
    master = SAMPLES / MASTERS[dialect]
    expected = (EXPECTED / master.name.replace(".", ".expected.")).read_bytes()
    out = tmp_path / f"out{master.suffix}"
    code, stdout, err = invoke("rewrite", master, *OFFSET_ARGS, "--header-part", 8, "-p",
                               profile_for(dialect, tmp_path), "-o", out, capsys=capsys)
    assert (code, stdout, err) == (0, "", "")
    assert out.read_bytes() == expected
    # nine lines differ from the master: the three header lines and two X values per section
    changed = set(expected.decode().splitlines()) - set(master.read_text().splitlines())
    assert len(changed) == 9 and sum("FEATURE=" in line for line in changed) == 3
    code, stdout, _ = invoke("rewrite", master, *OFFSET_ARGS, "--header-part", 8, "-p",
                             profile_for(dialect, tmp_path), capsys=capsys)
    assert code == 0 and stdout.encode() == expected


def test_rs274_sees_each_features_moves_shifted_by_its_offset(rs274: str, tmp_path: Path,
                                                              capsys) -> None:
    master = SAMPLES / MASTERS["linuxcnc"]
    out = tmp_path / "shifted.ngc"
    assert invoke("rewrite", master, *OFFSET_ARGS, "-p", profile_for("linuxcnc", tmp_path),
                  "-o", out, capsys=capsys)[0] == 0
    original = canonical(rs274, master.read_text(), tmp_path, "master.ngc")
    shifted = canonical(rs274, out.read_text(), tmp_path, "out.ngc")
    # the section of each motion line of the master (one canonical move each), from its text
    expected, current = [], None
    for line in master.read_text().splitlines():
        if "NCPOST FEATURE=" in line:
            current = line.split("=")[1].rstrip(")")
        elif "NCPOST END" in line:
            current = None
        elif line.startswith(("G0 ", "G1 ", "G53 G0 ")):
            expected.append(Decimal(OFFSETS[current]) if current else Decimal(0))
    assert len(original) == len(shifted)
    got = []
    for (name, args), (new_name, new_args) in zip(original, shifted, strict=True):
        assert name == new_name
        if name in ("STRAIGHT_FEED", "STRAIGHT_TRAVERSE"):
            got.append(Decimal(new_args[0]) - Decimal(args[0]))
            assert args[1:] == new_args[1:]
        else:
            assert args == new_args, name
    assert got == expected
    assert sorted(set(expected)) == sorted({Decimal(0), *map(Decimal, OFFSETS.values())})


BAD_MARKERS = [
    ("(NCPOST FEATURE=od1)\n", "", "NCPOST END without an open feature section",
     lambda t: t.replace("(NCPOST FEATURE=od1)\n", "", 1)),
    ("", "", "the section of feature od3 is not closed",
     lambda t: t.replace("(NCPOST END)\nN210", "N210")),
    ("", "", "feature section od2 inside the section of od1",
     lambda t: t.replace("(NCPOST END)\nN110", "N110", 1)),
    ("", "", "unknown feature od9", lambda t: t.replace("FEATURE=od3", "FEATURE=od9")),
    ("", "", "feature od2 has no section in the program",
     lambda t: t.replace("(NCPOST FEATURE=od2)\n", "").replace(
         "N150 G4 X1.5\n(NCPOST END)\n", "N150 G4 X1.5\n")),
    ("", "", "a feature marker must be a comment line of its own",
     lambda t: t.replace("(NCPOST END)\nN160", "N155 G0 X18.5 (NCPOST END)\nN160")),
]


@pytest.mark.parametrize(("_a", "_b", "problem", "spoil"), BAD_MARKERS,
                         ids=["unopened-end", "unclosed", "nested", "unknown", "missing",
                              "not-own-line"])
def test_bad_markers_are_exit_2_in_one_line_and_no_file(_a, _b, problem, spoil,
                                                        tmp_path: Path, capsys) -> None:
    master = tmp_path / "bad.nc"
    master.write_text(spoil((SAMPLES / MASTERS["fanuc"]).read_text()))
    out = tmp_path / "out.nc"
    code, stdout, err = invoke("rewrite", master, *OFFSET_ARGS, "-p", SHAFT, "-o", out,
                               capsys=capsys)
    assert code == 2 and stdout == "" and not out.exists()
    [line] = err.splitlines()
    assert line.startswith(f"ncpost: {master}") and problem in line, line


@pytest.mark.parametrize(("args", "message"), [
    (["--offset", "0.002"], "key '--offset': --offset '0.002': the profile has features "
                            "(od1, od2, od3): give --offset NAME=VALUE for each"),
    (["--offset", "od1=0.002"], "key '--offset': no offset for feature od2: give --offset "
                                "NAME=X for every feature (od1, od2, od3)"),
    ([*OFFSET_ARGS, "--offset", "od4=0"], "--offset 'od4=0': no feature 'od4' with a "
                                          "program section (features: od1, od2, od3)"),
    ([*OFFSET_ARGS, "--offset", "od1=0"], "--offset 'od1=0': feature od1 is given twice"),
    (["--offset", "od1=x", "--offset", "od2=0", "--offset", "od3=0"],
     "key '--offset od1': --offset od1 'x' is not a number"),
    (["--offset", "od1=0.026", "--offset", "od2=0", "--offset", "od3=0"],
     "key '--offset od1': 0.026 mm is beyond the limit of 0.025 mm "
     "(feature.od1.law.com_limit 0.05 x |feature.od1.axis_per_dimension| 0.5 in"),
    ([*OFFSET_ARGS, "--header-part", "3", "--com", "0.1"],
     "--com '0.1': the profile has features (od1, od2, od3)"),
])
def test_bad_feature_options_are_exit_2_in_one_line(args, message, tmp_path: Path,
                                                   capsys) -> None:
    out = tmp_path / "out.nc"
    code, stdout, err = invoke("rewrite", SAMPLES / MASTERS["fanuc"], *args, "-p", SHAFT,
                               "-o", out, capsys=capsys)
    assert code == 2 and stdout == "" and not out.exists()
    [line] = err.splitlines()
    assert message in line, line


def test_header_com_and_law_per_feature_and_notes_per_feature(capsys) -> None:
    code, out, err = invoke("rewrite", SAMPLES / MASTERS["fanuc"], "--offset", "od1=0.00004",
                            "--offset", "od2=0", "--offset", "od3=0.001", "--header-part", 2,
                            "--com", "od3=0.0021", "--law", "od1=none", "-p", SHAFT,
                            capsys=capsys)
    assert code == 0
    assert out.splitlines()[2:5] == [
        "(NCPOST PART=2 COM=0 OFFSET=0.0000 LAW=none FEATURE=od1)",  # as without features
        "(NCPOST PART=2 COM=0 OFFSET=0 LAW=robust FEATURE=od2)",
        "(NCPOST PART=2 COM=0.0021 OFFSET=0.001 LAW=ewma FEATURE=od3)"]
    assert err == ("ncpost: note: --offset od1 0.00004 rounds to 0 at axis.resolution 0.0001 "
                   "mm: the program is written with its X values unchanged\n")


def test_without_features_a_named_offset_is_refused(capsys) -> None:
    code, _, err = invoke("rewrite", SAMPLES / "insert_35deg_fanuc.nc", "--offset", "od1=0.1",
                          capsys=capsys)
    assert code == 2 and "NAME=VALUE is for a profile with [[feature]] tables" in err
    code, _, err = invoke("rewrite", SAMPLES / "insert_35deg_fanuc.nc", "--offset", "0.001",
                          "--offset", "0.002", capsys=capsys)
    assert code == 2 and "--offset is given 2 times" in err

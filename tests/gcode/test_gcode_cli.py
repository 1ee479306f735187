"""`ncpost rewrite` as a user runs it: a subprocess (its bytes on stdout, exit codes, atomic -o);
its refusals of bad arguments in-process."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from support.run import ROOT

SAMPLES = ROOT / "sample_programs"


def ncpost(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run([sys.executable, "-m", "ncpost", *args], capture_output=True, cwd=cwd,
                          timeout=120, check=False)


def x_free(text: bytes) -> list[bytes]:
    """The program with its X values blanked, line by line."""
    return [re.sub(rb"(?i)(x=?(?:ac\()?)[-+]?[\d.]+", rb"\1#", line)
            for line in text.splitlines(keepends=True)]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sample", "profile"),
    [
        ("insert_35deg_fanuc.nc", None),
        ("insert_35deg_sinumerik.mpf", "insert_grinder_sinumerik"),
        ("insert_35deg_linuxcnc.ngc", "insert_grinder_linuxcnc"),
    ],
)
def test_rewrite_a_sample_differs_only_in_x_values(sample: str, profile: str | None) -> None:
    args = ["rewrite", str(SAMPLES / sample), "--offset", "0.004"]
    if profile:
        args += ["--profile", profile]
    done = ncpost(*args)
    assert done.returncode == 0, done.stderr
    master = (SAMPLES / sample).read_bytes()
    assert done.stdout != master
    assert x_free(done.stdout) == x_free(master)
    changed = sum(a != b for a, b in zip(done.stdout.splitlines(), master.splitlines(),
                                         strict=True))
    assert changed > 280


@pytest.mark.slow
def test_output_file_header_and_rounding(tmp_path: Path) -> None:
    out = tmp_path / "O1234.nc"
    done = ncpost("rewrite", str(SAMPLES / "insert_35deg_fanuc.nc"), "--offset", "0.00155",
                  "--header-part", "18", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert done.stdout == b""
    lines = out.read_text().splitlines()
    assert lines[:3] == ["%", "O1234 (INSERT 35DEG IC9.435)",
                         "(NCPOST PART=18 COM=0.0032 OFFSET=0.0016 LAW=smtilc)"]
    assert "N70 G0 X20.0016 C0." in lines  # 0.00155 rounded half-even to 0.0016
    assert sorted(p.name for p in tmp_path.iterdir()) == ["O1234.nc"]


@pytest.mark.slow
def test_negative_offset_and_explicit_law(tmp_path: Path) -> None:
    done = ncpost("rewrite", str(SAMPLES / "insert_35deg_fanuc.nc"), "--offset", "-0.0031",
                  "--header-part", "2", "--com", "-0.0062", "--law", "ewma")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.decode().splitlines()
    assert lines[2] == "(NCPOST PART=2 COM=-0.0062 OFFSET=-0.0031 LAW=ewma)"
    assert "N70 G0 X19.9969 C0." in lines


@pytest.mark.slow
def test_unsupported_program_exits_2_naming_line_and_construct(tmp_path: Path) -> None:
    master = tmp_path / "bad.nc"
    master.write_text("%\nO1\nG90 G0 X10.\nG68 X0. Y0. R15.\nM30\n%\n")
    out = tmp_path / "out.nc"
    out.write_text("the previous program\n")
    done = ncpost("rewrite", str(master), "--offset", "0.004", "-o", str(out))
    assert done.returncode == 2
    assert done.stderr.decode().strip() == (
        f"ncpost: {master}:4: G68: coordinate rotation mixes X with another axis"
    )
    assert out.read_text() == "the previous program\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.nc", "out.nc"]
    # to stdout: nothing at all, not half a program
    done = ncpost("rewrite", str(master), "--offset", "0.004")
    assert done.returncode == 2 and done.stdout == b""


# Refusals: one line on stderr and exit 2 before any output, which the in-process command line
# shows as well as a subprocess (the byte-exact outputs above stay subprocesses).
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--offset", "abc"], "--offset 'abc' is not a number"),
        (["--offset", "inf"], "not a finite number"),
        (["--offset", "0.004", "--profile", "no_such_profile"], "no such profile"),
        (["--offset", "0.004", "--header-part", "0"], "positive whole number"),
        (["--offset", "0.004", "--header-part", "1", "--law", "a(b"], "law name"),
    ],
)
def test_bad_arguments_exit_2(args: list[str], message: str, cli) -> None:
    done = cli("rewrite", SAMPLES / "insert_35deg_fanuc.nc", *args)
    assert done.returncode == 2
    assert message in done.stderr
    assert done.stdout == ""


def test_missing_program_exits_2(tmp_path: Path, cli) -> None:
    done = cli("rewrite", tmp_path / "nothing.nc", "--offset", "0.004")
    assert done.returncode == 2
    assert "cannot read NC program" in done.stderr


@pytest.mark.slow
def test_bytes_that_are_not_utf8_survive(tmp_path: Path) -> None:
    master = tmp_path / "latin1.nc"
    master.write_bytes(b"G90 G0 X1. (Schleifscheibe \xd8 350)\r\nM30\r\n")
    done = ncpost("rewrite", str(master), "--offset", "0.5", "--max-offset", "0.5")
    assert done.returncode == 0, done.stderr
    assert done.stdout == b"G90 G0 X1.5 (Schleifscheibe \xd8 350)\r\nM30\r\n"

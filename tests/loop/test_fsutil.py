"""Atomic writes: readable by the control, never partial, the old file kept on failure."""

import os
import stat

import pytest

from ncpost.fsutil import atomic_write_chunks, atomic_write_text


def test_new_file_gets_a_normal_mode_not_mkstemps_0600(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "O1234.nc", "%\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "O1234.nc").stat().st_mode) == 0o644


def test_existing_file_keeps_its_mode(tmp_path):
    target = tmp_path / "O1234.nc"
    target.write_text("old")
    target.chmod(0o640)
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640


def test_failure_mid_stream_leaves_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "O1234.nc"
    target.write_text("good program")

    def chunks():
        yield b"half a prog"
        raise ValueError("rewriter refused line 7")

    with pytest.raises(ValueError):
        atomic_write_chunks(target, chunks())
    assert target.read_text() == "good program"
    assert [p.name for p in tmp_path.iterdir()] == ["O1234.nc"]

"""Atomic writes: readable by the control, never partial, the old file kept on failure."""

import errno
import os
import stat

import pytest

from ncpost.fsutil import atomic_write_chunks, atomic_write_text, atomic_writer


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


@pytest.mark.parametrize("error", [errno.ENOSPC, errno.EIO, errno.EDQUOT])
def test_a_write_that_fails_names_the_file_it_was_for(tmp_path, error) -> None:
    """A full disk's write() says `[Errno 28] No space left on device` with no file; the
    message on exit (`ncpost export -o`, `report`, `demo --chart`) names the target."""
    target = tmp_path / "chart.png"
    with pytest.raises(OSError) as caught, atomic_writer(target) as handle:
        handle.write(b"half")
        raise OSError(error, os.strerror(error))
    assert caught.value.errno == error and caught.value.filename == str(target)
    assert str(target) in str(caught.value)
    assert list(tmp_path.iterdir()) == []  # nothing left behind

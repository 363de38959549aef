"""tic3_mav.fileio: atomic writes leave no temp file behind and give files a normal mode."""

from __future__ import annotations

import os
import stat

import pytest

from tic3_mav.fileio import atomic_open, write_text_atomic


def test_new_file_gets_the_umask_mode_not_0600(tmp_path):
    mask = os.umask(0o022)
    try:
        p = write_text_atomic(tmp_path / "a.txt", "hello\n")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o644
    assert p.read_text() == "hello\n"


def test_replacing_keeps_the_existing_mode(tmp_path):
    p = tmp_path / "b.txt"
    p.write_text("old")
    os.chmod(p, 0o640)
    write_text_atomic(p, "new")
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o640 and p.read_text() == "new"


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), atomic_open(tmp_path / "c.bin") as f:
        f.write(b"half")
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []

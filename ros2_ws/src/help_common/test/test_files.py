"""help_common.files.write_atomic: whole file or the old one, the mode from the start."""

from __future__ import annotations

import os
import stat

import pytest

from help_common.files import write_atomic


def test_writes_text_and_bytes_with_the_mode(tmp_path):
    target = tmp_path / "sub" / "a.json"
    write_atomic(target, '{"x": 1}')
    assert target.read_text() == '{"x": 1}'
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
    write_atomic(target, b"secret", mode=0o600)
    assert target.read_bytes() == b"secret"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "a.txt"
    write_atomic(target, "old")

    def broken_fsync(fd: int) -> None:
        raise OSError("disk gone")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="disk gone"):
        write_atomic(target, "new")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]

"""Atomic writes: content and permissions, parent creation, a failed write changes nothing."""

from __future__ import annotations

import os
import stat

import pytest

from posenet.atomic_io import atomic_destination, write_atomic


def test_write_atomic_writes_bytes_and_utf8_text_into_new_directories(tmp_path):
    target = tmp_path / "a" / "b" / "file.bin"
    assert write_atomic(target, b"\x00\x01\xff") == target
    assert target.read_bytes() == b"\x00\x01\xff"
    write_atomic(target, "größe\n")
    assert target.read_bytes() == "größe\n".encode()
    assert os.listdir(target.parent) == ["file.bin"]
    # mkstemp's owner-only mode is widened to the ordinary one.
    assert stat.S_IMODE(target.stat().st_mode) == 0o644


def test_failed_block_keeps_the_previous_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "kept.txt"
    write_atomic(target, "old")
    with pytest.raises(RuntimeError, match="interrupted"):
        with atomic_destination(target) as tmp:
            assert tmp.parent == tmp_path and tmp.name.startswith(".kept.txt.")
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["kept.txt"]


def test_atomic_destination_renames_what_the_block_wrote(tmp_path):
    target = tmp_path / "archive.zip"
    with atomic_destination(target) as tmp:
        assert tmp.is_file() and not target.exists()
        tmp.write_bytes(b"complete")
    assert target.read_bytes() == b"complete"
    assert os.listdir(tmp_path) == ["archive.zip"]

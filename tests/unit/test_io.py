"""Outputs written atomically: a file appears whole or not at all, with the mode a file
written in place would have."""

import os
import stat
from pathlib import Path

import pytest

from tiltrack.io import text_writer, write_atomically, write_file_atomically


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_file_written_atomically_has_the_umasks_mode_and_its_text(tmp_path: Path) -> None:
    path = write_file_atomically(tmp_path / "deep" / "run.mcap", text_writer("whole"))
    assert path.read_text() == "whole"
    # As open() would create it (0o666 less the umask), not mkstemp's owner-only 0o600.
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()
    assert [p.name for p in path.parent.iterdir()] == ["run.mcap"]  # no temporary left


def test_a_failed_write_leaves_neither_the_file_nor_a_temporary(tmp_path: Path) -> None:
    def fails(path: Path) -> None:
        path.write_text("half")
        raise OSError("disk full")

    (tmp_path / "run.mcap").write_text("before")
    with pytest.raises(OSError, match="disk full"):
        write_file_atomically(tmp_path / "run.mcap", fails)
    assert (tmp_path / "run.mcap").read_text() == "before"  # the old file, untouched
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]


def test_a_folder_written_atomically_holds_every_file_or_none(tmp_path: Path) -> None:
    def fails(path: Path) -> None:
        raise ValueError("no")

    with pytest.raises(ValueError):
        write_atomically(tmp_path / "out", {"a.txt": text_writer("a"), "b.txt": fails})
    assert list(tmp_path.iterdir()) == []
    written = write_atomically(tmp_path / "out", {"a.txt": text_writer("a")})
    assert [p.read_text() for p in written] == ["a"]
    assert stat.S_IMODE(written[0].stat().st_mode) == 0o666 & ~_umask()

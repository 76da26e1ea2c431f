"""Atomic outputs and their modes (``shrinkfold.errors``)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from shrinkfold import errors
from shrinkfold.errors import ShrinkfoldError, publish_mode, staged_files


def test_the_umask_is_read_without_setting_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    old = os.umask(0o027)
    try:
        monkeypatch.setattr(os, "umask", _no_umask)  # setting it is what a reader must not do
        assert errors._umask() == 0o027
        path = tmp_path / "f"
        path.write_text("x")
        publish_mode(path)
        assert path.stat().st_mode & 0o777 == 0o640
    finally:
        monkeypatch.undo()
        os.umask(old)


def _no_umask(mask: int) -> int:
    raise AssertionError("os.umask called")


def test_staged_files_replace_on_success_and_leave_all_on_failure(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "keep.txt").write_text("kept")
    with staged_files(tmp_path) as stage:
        (stage / "a.txt").write_text("new a")
        (stage / "b.txt").write_text("new b")
    assert (tmp_path / "a.txt").read_text() == "new a"
    assert (tmp_path / "b.txt").read_text() == "new b"
    assert (tmp_path / "keep.txt").read_text() == "kept"
    with pytest.raises(ShrinkfoldError, match="half-way"), staged_files(tmp_path) as stage:
        (stage / "a.txt").write_text("newer a")
        raise ShrinkfoldError("failed half-way")
    assert (tmp_path / "a.txt").read_text() == "new a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt", "keep.txt"]

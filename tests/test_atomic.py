"""The one atomic writer (bayesgran.io.atomic): whole or nothing, never silently over."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bayesgran.errors import ResultExistsError
from bayesgran.io.atomic import atomic_open, atomic_write


def _text(content):
    """A ``write(tmp)`` callback writing ``content``."""
    return lambda tmp: Path(tmp).write_text(content)


def test_a_failed_write_leaves_the_earlier_file_and_no_temporary(tmp_path):
    path = tmp_path / "result.nc"
    path.write_bytes(b"earlier")

    def broken(tmp):
        with open(tmp, "wb") as fh:
            fh.write(b"half of the new")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, broken, force=True)
    assert path.read_bytes() == b"earlier" and os.listdir(tmp_path) == ["result.nc"]


def test_an_existing_result_is_replaced_only_with_force(tmp_path):
    path = tmp_path / "sub" / "report.html"
    atomic_write(path, _text("one"))     # makes the folder
    with pytest.raises(ResultExistsError, match="--force"):
        atomic_write(path, _text("two"))
    assert path.read_text() == "one"
    atomic_write(path, _text("two"), force=True)
    assert path.read_text() == "two"


def test_permissions_are_kept_and_new_files_follow_the_umask(tmp_path):
    old = tmp_path / "kept.csv"
    old.write_text("x")
    os.chmod(old, 0o640)
    atomic_write(old, _text("y"), force=True)
    assert os.stat(old).st_mode & 0o777 == 0o640
    umask = os.umask(0o027)
    try:
        new = atomic_write(tmp_path / "new.csv", _text("z"))
    finally:
        os.umask(umask)
    assert os.stat(new).st_mode & 0o777 == 0o640      # 0o666 & ~0o027, not mkstemp's 0o600


def test_atomic_open_writes_the_text_as_given_or_nothing(tmp_path):
    path = tmp_path / "curves.csv"
    with atomic_open(path) as fh:
        fh.write("a,b\r\n1,2\r\n")
    assert path.read_bytes() == b"a,b\r\n1,2\r\n"      # no newline translation
    with pytest.raises(ValueError):
        with atomic_open(path) as fh:
            fh.write("partial")
            raise ValueError("row 3")
    assert path.read_bytes() == b"a,b\r\n1,2\r\n" and os.listdir(tmp_path) == ["curves.csv"]

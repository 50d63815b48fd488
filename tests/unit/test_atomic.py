"""common.atomic.write_atomic: the one atomic file write (FC state, keys, `.parm`/`.plan`
files, downloaded logs). A failed write leaves the old file and no temporary file; a mode is
on the file before the data; a stale temporary file never receives a secret."""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import pytest

from common import atomic
from common.atomic import temp_path, write_atomic


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_text_and_bytes_replace_the_file_whole(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    write_atomic(path, "first\n")
    assert path.read_text() == "first\n"
    write_atomic(path, "zweite \u00e9\r\n")  # UTF-8, line ends as given
    assert path.read_bytes() == "zweite \u00e9\r\n".encode()
    write_atomic(path, b"\x00\xff raw")
    assert path.read_bytes() == b"\x00\xff raw"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]


def test_a_full_disk_leaves_the_old_file_and_no_temp_file(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    write_atomic(path, "old")
    tmp = temp_path(path)
    tmp.symlink_to("/dev/full")  # the temporary file's writes fail with ENOSPC
    with pytest.raises(OSError) as err:
        write_atomic(path, "new" * 10_000)
    assert err.value.errno == errno.ENOSPC
    assert path.read_text() == "old"
    assert not tmp.exists() and not tmp.is_symlink()
    write_atomic(path, "new")  # the disk is fine again
    assert path.read_text() == "new"


def test_a_failing_fsync_or_rename_leaves_the_old_file_and_no_temp_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "mission.json"
    write_atomic(path, "old")

    def eio(*_args: object) -> None:
        raise OSError(errno.EIO, "Input/output error")

    for name in ("fsync", "replace"):
        with monkeypatch.context() as m:
            m.setattr(atomic.os, name, eio)
            with pytest.raises(OSError, match="Input/output"):
                write_atomic(path, "new")
        assert path.read_text() == "old", name
        assert sorted(p.name for p in tmp_path.iterdir()) == ["mission.json"], name


def test_an_interrupt_mid_write_removes_the_temp_file(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "gains.parm"

    def interrupted(_fd: int) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, "SMC_K_Z 1.0\n")
    assert not path.exists() and not temp_path(path).exists()


def test_a_missing_directory_is_an_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "nowhere" / "x.plan"
    with pytest.raises(FileNotFoundError) as err:
        write_atomic(path, "{}")
    assert "nowhere" in str(err.value)


def test_the_mode_is_applied_before_the_data(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "signing-key.bin"
    seen: list[int] = []
    real_fsync = os.fsync

    def fsync_seeing_mode(fd: int) -> None:  # the data is written by now: what mode had it?
        if stat.S_ISREG(os.fstat(fd).st_mode):  # not the directory's fsync after the rename
            seen.append(stat.S_IMODE(os.fstat(fd).st_mode))
        real_fsync(fd)

    old_umask = os.umask(0)  # a umask that would leave a plain file world-readable
    try:
        monkeypatch.setattr(atomic.os, "fsync", fsync_seeing_mode)
        write_atomic(path, b"k" * 32, mode=0o600)
    finally:
        os.umask(old_umask)
    assert seen == [0o600], seen
    assert _mode(path) == 0o600 and path.read_bytes() == b"k" * 32


def test_a_secret_never_goes_into_a_stale_temp_file(tmp_path: Path) -> None:
    path = tmp_path / "signing-key.bin"
    other = tmp_path / "readable-by-all"
    other.write_bytes(b"")
    other.chmod(0o644)
    temp_path(path).symlink_to(other)  # a temp file left over, pointing elsewhere
    write_atomic(path, b"s" * 32, mode=0o600)
    assert other.read_bytes() == b"" and _mode(other) == 0o644
    assert path.read_bytes() == b"s" * 32 and _mode(path) == 0o600
    assert not temp_path(path).is_symlink()


def test_without_a_mode_the_umask_decides_as_for_open(tmp_path: Path) -> None:
    old_umask = os.umask(0o027)
    try:
        write_atomic(tmp_path / "a.parm", "x")
        with open(tmp_path / "b.parm", "w") as f:
            f.write("x")
    finally:
        os.umask(old_umask)
    assert _mode(tmp_path / "a.parm") == _mode(tmp_path / "b.parm") == 0o640

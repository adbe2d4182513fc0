"""`util.read_user_text`: the one reader of user-supplied files (issue 25, section 4).

Regular files only, of bounded size, UTF-8, every problem one line of the caller's error;
a FIFO or a device is refused by its type before it is opened, so nothing here can hang.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.util import read_json_file, read_user_text


def _line(path: Path | str, **kw: int) -> str:
    with pytest.raises(ConfigError) as info:
        read_user_text(path, "test file", ConfigError, **kw)
    msg = str(info.value)
    assert "\n" not in msg and msg
    return msg


def test_a_regular_utf8_file_is_read(tmp_path: Path) -> None:
    (tmp_path / "ok.txt").write_text("größe\n", encoding="utf-8")
    assert read_user_text(tmp_path / "ok.txt", "test file", ConfigError) == "größe\n"


@pytest.mark.timeout(30)
def test_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe")  # no writer: a blocking open would wait forever
    assert "not a regular file" in _line(tmp_path / "pipe")


@pytest.mark.timeout(30)
def test_a_device_is_refused_without_reading(tmp_path: Path) -> None:
    assert "not a regular file" in _line("/dev/zero")
    (tmp_path / "zero.json").symlink_to("/dev/zero")
    assert "not a regular file" in _line(tmp_path / "zero.json")


def test_missing_folder_and_not_utf8(tmp_path: Path) -> None:
    assert "does not exist" in _line(tmp_path / "nope")
    assert "is a folder" in _line(tmp_path)
    (tmp_path / "latin1.txt").write_bytes("café".encode("latin-1"))
    assert "is not UTF-8 text (byte 3)" in _line(tmp_path / "latin1.txt")


def test_size_limit_by_stat_and_by_reading(tmp_path: Path) -> None:
    (tmp_path / "big.txt").write_text("x" * 11)
    assert "larger than 10 bytes" in _line(tmp_path / "big.txt", max_bytes=10)
    assert read_user_text(tmp_path / "big.txt", "t", ConfigError, max_bytes=11) == "x" * 11
    # /proc files report size 0: the read itself stops one byte past the limit
    assert Path("/proc/self/status").stat().st_size == 0
    assert "larger than 10 bytes" in _line("/proc/self/status", max_bytes=10)


def test_json_errors_stay_one_line(tmp_path: Path) -> None:
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ConfigError, match=r"cannot read test file .*RecursionError"):
        read_json_file(tmp_path / "deep.json", "test file", ConfigError)

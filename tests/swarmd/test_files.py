"""swarmd.files: every named file is read bounded and checked; the error names the field and path."""

import os
import threading

import pytest

from swarmd.errors import ConfigError
from swarmd.files import check_file, read_bytes, read_text


def _refused(path, reason_part, limit=1024):
    with pytest.raises(ConfigError) as info:
        read_text(path, "some.field", limit)
    err = info.value
    assert err.field == "some.field" and err.value == str(path)
    assert reason_part in err.reason, err.reason
    assert "\n" not in str(err)
    return err


def test_a_regular_file_is_read(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("héllo\n")
    assert read_text(p, "f") == "héllo\n"
    assert read_bytes(p, "f") == "héllo\n".encode()
    assert check_file(p, "f") == p


def test_missing_directory_and_bad_parent(tmp_path):
    _refused(tmp_path / "nope.txt", "no such file")
    _refused(tmp_path, "is a directory")
    (tmp_path / "file").write_text("x")
    _refused(tmp_path / "file" / "below", "no such file")


def test_dev_zero_is_refused_unopened():
    _refused("/dev/zero", "is a character device, not a regular file")


def test_symlink_to_a_device(tmp_path):
    link = tmp_path / "law.json"
    link.symlink_to("/dev/zero")
    _refused(link, "character device")


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    done = threading.Event()
    result = {}

    def attempt():
        try:
            read_text(fifo, "f")
        except ConfigError as exc:
            result["err"] = exc
        done.set()

    threading.Thread(target=attempt, daemon=True).start()
    assert done.wait(5), "reading a FIFO blocked"
    assert "is a FIFO" in result["err"].reason


def test_over_the_limit_is_refused_before_reading(tmp_path):
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 5000)
    err = _refused(big, "more than the 1.0 KiB allowed", limit=1024)
    assert "4.9 KiB" in err.reason
    assert read_bytes(big, "f", limit=5000) == b" " * 5000  # exactly at the limit is fine


def test_not_utf8_names_the_offset_not_the_bytes(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'password = "s3cr\xff\xfe"\n')
    err = _refused(bad, "not UTF-8 text (invalid byte at offset 16)")
    assert "s3cr" not in str(err)

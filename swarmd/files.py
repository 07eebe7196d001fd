"""Bounded, checked reads of the files a config or a command line names.

Every file the project reads because a user named it (a law, a robot config, a campaign spec, a
world, a map and its image, a gas calibration, a Zenoh config and the credentials or certificates
it names, a password file) goes through `read_bytes` or `read_text`. They refuse, with one
ConfigError naming the field and the path:

* a missing or unreadable path, and a directory;
* anything that is not a regular file: a character device such as /dev/zero or a serial port
  (never opened: opening a tty can reset the board behind it), a FIFO (which may never end), a
  socket;
* a file larger than the caller's limit (checked before reading, and again while reading, so a
  file that grows under us cannot exhaust memory);
* for text, bytes that are not UTF-8 (the message gives the byte offset, never the bytes: the file
  may hold a secret).

The error never contains any of the file's content.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from swarmd.errors import ConfigError

KIB = 1024
MIB = 1024 * KIB

#: default limit: far above any config this project writes (the largest, a campaign spec, is a few KiB)
DEFAULT_LIMIT = 1 * MIB


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _size(n: int) -> str:
    if n >= MIB:
        return f"{n / MIB:.1f} MiB"
    if n >= KIB:
        return f"{n / KIB:.1f} KiB"
    return f"{n} bytes"


def _os_error(field: str, path: str, exc: OSError) -> ConfigError:
    if isinstance(exc, FileNotFoundError):
        return ConfigError(field, path, "no such file")
    if isinstance(exc, NotADirectoryError):
        return ConfigError(field, path, "no such file (a part of the path is not a directory)")
    if isinstance(exc, PermissionError):
        return ConfigError(field, path, "permission denied")
    return ConfigError(field, path, f"cannot read ({exc.strerror or type(exc).__name__})")


def _refuse_kind(field: str, path: str, mode: int) -> None:
    if not stat.S_ISREG(mode):
        kind = _kind(mode)
        if kind == "a directory":
            raise ConfigError(field, path, "is a directory, not a file")
        raise ConfigError(field, path, f"is {kind}, not a regular file")


def check_file(path: str | os.PathLike, field: str, limit: int = DEFAULT_LIMIT) -> Path:
    """Check that `path` names a regular file of at most `limit` bytes, without reading it."""
    text = str(path)
    try:
        st = os.stat(text)
    except OSError as exc:
        raise _os_error(field, text, exc) from None
    _refuse_kind(field, text, st.st_mode)
    if st.st_size > limit:
        raise ConfigError(field, text, f"is {_size(st.st_size)}, more than the {_size(limit)} allowed")
    return Path(text)


def read_bytes(path: str | os.PathLike, field: str, limit: int = DEFAULT_LIMIT) -> bytes:
    """The bytes of a regular file of at most `limit` bytes; a ConfigError naming `field` otherwise."""
    text = str(path)
    check_file(text, field, limit)  # refuse devices and FIFOs before opening them
    try:
        fd = os.open(text, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise _os_error(field, text, exc) from None
    try:
        st = os.fstat(fd)  # the file opened is the file checked (the path may have been swapped)
        _refuse_kind(field, text, st.st_mode)
        if st.st_size > limit:
            raise ConfigError(field, text, f"is {_size(st.st_size)}, more than the {_size(limit)} allowed")
        chunks, total = [], 0
        while True:
            try:
                chunk = os.read(fd, min(limit + 1 - total, MIB))
            except OSError as exc:
                raise _os_error(field, text, exc) from None
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise ConfigError(field, text, f"grew past the {_size(limit)} allowed while being read")
        return b"".join(chunks)
    finally:
        os.close(fd)


def decode_text(data: bytes, path: str | os.PathLike, field: str) -> str:
    """UTF-8 text of `data` (read from `path`); the error gives the byte offset, never the bytes."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(field, str(path), f"is not UTF-8 text (invalid byte at offset {exc.start})") from None


def read_text(path: str | os.PathLike, field: str, limit: int = DEFAULT_LIMIT) -> str:
    """The UTF-8 text of a regular file of at most `limit` bytes; a ConfigError naming `field` otherwise."""
    return decode_text(read_bytes(path, field, limit), path, field)

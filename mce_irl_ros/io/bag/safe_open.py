"""Opening the files of a bag that may be hostile: only regular files are ever opened for
reading. ``open(path)`` of a FIFO blocks until a writer comes (it hung bag_info, bag_repair, the
learner and replay); a device reads forever; a symlink loop raised a bare OSError. Here a file
is opened with ``O_NONBLOCK`` (a FIFO opens at once instead of waiting), checked with ``fstat``
on the open descriptor (no check-then-open race) and refused, naming the path, unless it is a
regular file. Symlinks to regular files are followed (``follow_symlinks=False`` refuses them,
``O_NOFOLLOW``); a loop is refused with the path named."""

from __future__ import annotations

import errno
import hashlib
import os
import stat
from pathlib import Path

from mce_irl_ros.io.bag.errors import BagFormatError

__all__ = ["NotRegularFileError", "open_regular", "read_regular", "file_kind", "fingerprint"]

_FLAGS = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)


class NotRegularFileError(BagFormatError):
    """A bag path is a FIFO, a device, a directory, a socket or a symlink loop."""


def file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISDIR, "a directory"), (stat.S_ISLNK, "a symlink")):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path: str | os.PathLike, *, follow_symlinks: bool = True) -> int:
    """A read-only descriptor of ``path`` (blocking mode restored), which is a regular file;
    else :class:`NotRegularFileError` naming the path (OSErrors other than a loop propagate,
    e.g. FileNotFoundError)."""
    flags = _FLAGS | (0 if follow_symlinks else getattr(os, "O_NOFOLLOW", 0))
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            what = "a symlink loop" if follow_symlinks else "a symlink (not followed)"
            raise NotRegularFileError(f"{path}: refusing to open {what}", file=path) from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise NotRegularFileError(f"{path}: refusing to open {file_kind(st.st_mode)} "
                                      "(only regular files are read)", file=path)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def read_regular(path: str | os.PathLike, max_bytes: int, *, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``; :class:`NotRegularFileError` for anything else,
    :class:`BagFormatError` if it is over ``max_bytes`` (checked before reading)."""
    fd = open_regular(path)
    with os.fdopen(fd, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > max_bytes:
            raise BagFormatError(f"{path}: {what} is {size} bytes, over the limit of "
                                 f"{max_bytes} bytes", file=path)
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:  # grew while we read
        raise BagFormatError(f"{path}: {what} is over the limit of {max_bytes} bytes", file=path)
    return data


def fingerprint(path: Path, edge: int = 64 * 1024) -> tuple[int, str]:
    """``(size, sha256 of the first and last `edge` bytes)`` of a regular file: two files with
    the same fingerprint are taken to be copies of each other."""
    fd = open_regular(path)
    with os.fdopen(fd, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        h = hashlib.sha256(fh.read(edge))
        if size > edge:
            fh.seek(max(edge, size - edge))
            h.update(fh.read(edge))
    return size, h.hexdigest()

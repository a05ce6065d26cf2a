"""Writing files safely, and the one JSON encoder of the project.

Every file the project writes (bag metadata, reward models, checkpoints, reward nets, policies,
JSON summaries) goes through :func:`atomic_write_bytes` / :func:`atomic_write_text` or, for
writers that need a path of their own (torch, stable-baselines3), :func:`atomic_path`: the data
goes to a fresh temporary file in the same directory (``O_EXCL``, unguessable name), is fsynced,
renamed over the target and the directory is fsynced, so a crash leaves either the old file or
the new one, never a torn one, and two writers never share a temporary name.
"""
from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_path", "fsync_dir",
           "json_default", "json_dumps"]

PathLike = str | os.PathLike


def fsync_dir(directory: PathLike) -> None:
    """fsync a directory so that a rename inside it is durable (a no-op where unsupported)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _temp_name(path: Path) -> Path:
    return path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp"


def _unlink_quietly(p: Path) -> None:
    try:
        os.unlink(p)
    except FileNotFoundError:
        pass


def atomic_write_bytes(path: PathLike, data: bytes, *, mode: int = 0o666) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same directory, fsync, rename,
    fsync of the directory).  Creates the parent directory.  Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_text(path: PathLike, text: str, *, mode: int = 0o666) -> Path:
    """:func:`atomic_write_bytes` of ``text`` encoded as UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"), mode=mode)


@contextmanager
def atomic_path(path: PathLike, *, suffix: str = "") -> Iterator[Path]:
    """For writers that insist on a file name: yields a fresh temporary path in the target's
    directory (ending in ``suffix``, for libraries that add or check extensions); when the
    block succeeds the file is fsynced and renamed to ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path).with_suffix(".tmp" + suffix)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise
    fsync_dir(path.parent)


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)``: numpy scalars and arrays as plain numbers and lists, paths
    as strings; anything else is refused (``TypeError``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _lenient_default(o: Any) -> Any:
    try:
        return json_default(o)
    except TypeError:
        return str(o)


def json_dumps(obj: Any, *, lenient: bool = False, **kwargs: Any) -> str:
    """``json.dumps`` with :func:`json_default`; ``lenient=True`` writes any other object as
    its ``str()`` (for metadata that records settings, never for data read back as numbers)."""
    return json.dumps(obj, default=_lenient_default if lenient else json_default, **kwargs)

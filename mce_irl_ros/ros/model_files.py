"""The MJCF file policy (docs/reliability.md): what a node checks before MuJoCo sees a model
file. ROS-free."""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET

from mce_irl_ros.ros.params import ConfigError

__all__ = ["MAX_MODEL_BYTES", "check_model_file"]

#: Largest MJCF file (and each file it includes) a node accepts; the packaged model is ~3 KiB.
MAX_MODEL_BYTES = 4 * 1024 * 1024
_MAX_INCLUDES = 64
_ASSET_TAGS = ("mesh", "texture", "hfield", "skin", "model")
_DIR_ATTRS = {"mesh": "meshdir", "skin": "meshdir", "texture": "texturedir",
              "hfield": "assetdir", "model": "assetdir"}


def check_model_file(path: str, *, max_bytes: int = MAX_MODEL_BYTES) -> None:
    """Refuse (ConfigError, one line) an MJCF path before MuJoCo sees it.

    Policy (docs/reliability.md): a regular file of at most ``max_bytes``; well-formed XML
    without a DTD or entity declarations; root element ``<mujoco>``; every ``<include
    file=...>`` and every asset file (``mesh``/``texture``/``hfield``/``skin`` ``file=``,
    ``compiler`` ``meshdir``/``texturedir``/``assetdir``) resolves -- symlinks followed --
    inside the directory of the top-level model; included files obey the same rules (at
    most 64 files in all).
    """
    top = os.path.realpath(os.fspath(path))
    root_dir = os.path.dirname(top)
    seen: set = set()

    def inside(p: str) -> bool:
        return os.path.commonpath([root_dir, p]) == root_dir

    def check(fpath: str, shown: str, depth: int) -> None:
        if fpath in seen:
            raise ConfigError(f"MJCF model {shown!r} is included twice (include cycle?)")
        seen.add(fpath)
        if len(seen) > _MAX_INCLUDES:
            raise ConfigError(f"MJCF model {path!r} includes more than {_MAX_INCLUDES} files")
        if not os.path.exists(fpath):
            raise ConfigError(f"MJCF model file not found: {shown!r}")
        if os.path.isdir(fpath):
            raise ConfigError(f"MJCF model path {shown!r} is a directory, not a file")
        if not os.path.isfile(fpath):
            raise ConfigError(f"MJCF model path {shown!r} is not a regular file")
        size = os.path.getsize(fpath)
        if size > max_bytes:
            raise ConfigError(f"MJCF model file {shown!r} is {size} bytes, over the limit of "
                              f"{max_bytes} bytes")
        try:
            with open(fpath, "rb") as fh:
                data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise ConfigError(f"cannot read MJCF model file {shown!r}: {exc}") from None
        if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
            raise ConfigError(f"MJCF model file {shown!r} has a DTD / entity declarations "
                              "(not allowed)")
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise ConfigError(f"{shown!r} is not an MJCF file: not well-formed XML ({exc})") \
                from None
        if depth == 0 and root.tag != "mujoco":
            raise ConfigError(f"{shown!r} is XML but not an MJCF file (root element "
                              f"<{root.tag}>, expected <mujoco>)")
        dirs = {"meshdir": "", "texturedir": "", "assetdir": ""}
        for el in root.iter("compiler"):
            for k in dirs:
                v = el.get(k)
                if v is not None:
                    d = os.path.realpath(os.path.join(root_dir, v))
                    if os.path.isabs(v) or not inside(d):
                        raise ConfigError(f"MJCF model {shown!r}: compiler {k}={v!r} points "
                                          "outside the model's directory (not allowed)")
                    dirs[k] = v
        for el in root.iter():
            tag = el.tag if isinstance(el.tag, str) else ""
            f = el.get("file")
            if f is None or tag not in ("include",) + _ASSET_TAGS:
                continue
            base = root_dir if tag == "include" else os.path.join(
                root_dir, dirs.get(_DIR_ATTRS.get(tag, "assetdir"), "") or
                dirs.get("assetdir", ""))
            target = os.path.realpath(os.path.join(base, f))
            if os.path.isabs(f) or not inside(target):
                raise ConfigError(f"MJCF model {shown!r}: <{tag} file={f!r}> points outside "
                                  "the model's directory (not allowed)")
            if tag == "include":
                check(target, f, depth + 1)
            elif os.path.isfile(target) and os.path.getsize(target) > 64 * max_bytes:
                raise ConfigError(f"MJCF model {shown!r}: asset {f!r} is "
                                  f"{os.path.getsize(target)} bytes, over the limit of "
                                  f"{64 * max_bytes} bytes")

    check(top, os.fspath(path), 0)

"""Reading the benchmarks' results JSONs, loose or packed into a JSON Lines archive.

A bench run writes one JSON per run (``bench/results/``, not in the repository).  The files an
investigation publishes are kept in ``docs/results/`` as ONE archive per investigation,
``docs/results/<investigation>.jsonl``: one line per original file, ``{"file": <its name>,
"data": <its content>}``, in name order.  Every reader of results goes through
:func:`read_result`, which takes the original path: a file that exists is read as it is; a
path whose file is not there is looked up by its name in the ``*.jsonl`` archives of its
folder.  So a command quoted with ``docs/results/<name>.json`` works unchanged, and
:func:`expand_paths` expands a shell pattern (``*``, ``?``, ``[...]``) that matched no file
on disk against the archives' names too.

    .venv/bin/python -m bench.result_files list docs/results/airl_seals.jsonl
    .venv/bin/python -m bench.result_files pack docs/results/airl_seals.jsonl F.json [F.json ...]
    .venv/bin/python -m bench.result_files unpack docs/results/airl_seals.jsonl OUT_DIR [NAME ...]
"""
from __future__ import annotations

import argparse
import fnmatch
import glob
import json
import sys
from collections.abc import Iterable, Sequence
from functools import lru_cache
from pathlib import Path

from mce_irl_ros.io.files import atomic_write_text, json_dumps

__all__ = ["read_result", "expand_paths", "archive_names", "pack", "unpack"]


@lru_cache(maxsize=16)
def _index(archive: str, mtime_ns: int, size: int) -> dict:
    """name -> the JSON text of its record's line (parsed again by every read, so a caller that
    edits what it reads never changes what the next read returns)."""
    out = {}
    with open(archive, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            name = json.loads(line).get("file") if line.startswith("{") else None
            if not isinstance(name, str) or name in out:
                raise ValueError(f"{archive}:{n}: not a record of a JSON Lines results archive "
                                 f"(one {{\"file\": NAME, \"data\": ...}} per line, each name once)")
            out[name] = line
    return out


def _archive(path: Path) -> dict:
    st = path.stat()
    return _index(str(path), st.st_mtime_ns, st.st_size)


def _archives(folder: Path) -> list:
    return sorted(folder.glob("*.jsonl")) if folder.is_dir() else []


def archive_names(folder) -> list:
    """The names of the files packed in ``folder``'s archives."""
    return sorted(name for a in _archives(Path(folder)) for name in _archive(a))


def read_result(path) -> dict:
    """The content of the results JSON ``path``: the file if it exists, else the record of
    that name in a ``*.jsonl`` archive of its folder (``FileNotFoundError`` if neither)."""
    p = Path(path)
    if p.is_file():
        return json.loads(p.read_text())
    for archive in _archives(p.parent):
        line = _archive(archive).get(p.name)
        if line is not None:
            return json.loads(line)["data"]
    raise FileNotFoundError(f"{path}: no such file, nor a record of that name in "
                            f"{', '.join(map(str, _archives(p.parent))) or f'an archive (*.jsonl) of {p.parent}'}")


def expand_paths(paths: Iterable) -> list:
    """``paths`` with each shell pattern that matched no file (the shell then passes it on as it
    is) expanded against the files of its folder and the names in its archives, sorted; a path
    without a pattern is kept as it is.  A pattern that matches nothing is refused."""
    out = []
    for p in map(str, paths):
        if Path(p).exists() or not glob.has_magic(p):
            out.append(p)
            continue
        folder, pattern = Path(p).parent, Path(p).name
        names = {Path(f).name for f in glob.glob(p)}
        names.update(fnmatch.filter(archive_names(folder), pattern))
        if not names:
            raise FileNotFoundError(f"{p}: matches no file and no record of the archives of {folder}")
        out += [str(folder / n) for n in sorted(names)]
    return out


def pack(archive, files: Sequence) -> Path:
    """Write the JSON ``files`` (by their names, sorted; each name once) as the archive."""
    files = sorted(map(Path, files), key=lambda f: f.name)
    names = [f.name for f in files]
    if len(set(names)) != len(names):
        raise ValueError(f"pack: a name given twice in {names}")
    lines = [json_dumps({"file": f.name, "data": json.loads(f.read_text())}) + "\n" for f in files]
    return atomic_write_text(archive, "".join(lines))


def unpack(archive, out_dir, names: Sequence = ()) -> list:
    """Write the archive's records (or those of ``names``) back as files in ``out_dir`` (indented
    by 1, as bench_airl writes them); returns their paths."""
    index = _archive(Path(archive))
    missing = sorted(set(names) - set(index))
    if missing:
        raise FileNotFoundError(f"unpack: not in {archive}: {', '.join(missing)}")
    return [atomic_write_text(Path(out_dir) / n, json_dumps(json.loads(index[n])["data"], indent=1))
            for n in (names or sorted(index))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="the names packed in an archive").add_argument("archive")
    p = sub.add_parser("pack", help="write results JSONs as one archive")
    p.add_argument("archive")
    p.add_argument("files", nargs="+")
    u = sub.add_parser("unpack", help="write an archive's records back as files")
    u.add_argument("archive")
    u.add_argument("out_dir")
    u.add_argument("names", nargs="*")
    args = ap.parse_args(argv)
    if args.cmd == "list":
        print("\n".join(_archive(Path(args.archive))))
    elif args.cmd == "pack":
        print(f"wrote {pack(args.archive, args.files)} ({len(args.files)} files)")
    else:
        print(f"wrote {len(unpack(args.archive, args.out_dir, args.names))} files to {args.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

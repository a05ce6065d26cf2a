"""Console entries of the bag tools: ``bag_info`` (summary of a bag) and ``bag_repair`` (rebuild a
readable bag from a killed / truncated one); argparse and printing around
:func:`mce_irl_ros.io.bag.info` and :func:`mce_irl_ros.io.bag.repair`.  ``bag_info`` on a bag
of another tool in a storage the project does not write (rosbag2 SQLite3, ROS 1 ``.bag``) lists
its topics through :func:`mce_irl_ros.io.sources.foreign_bag_info` (rosbags).

``python -m mce_irl_ros.cli.bag_tools {info,repair} PATH ...`` runs either.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from mce_irl_ros.io.bag import BagError, format_info, info, repair
from mce_irl_ros.io.files import json_dumps


def _foreign_storage(path: str) -> bool:
    """A ROS 1 bag, a SQLite3 file, or a rosbag2 directory in SQLite3 storage."""
    p = Path(path)
    if p.suffix in (".bag", ".db3"):
        return p.is_file()
    if not p.is_dir():
        return False
    meta = p / "metadata.yaml"
    return any(f.is_file() for f in p.glob("*.db3")) or (
        meta.is_file() and meta.stat().st_size < (1 << 20)
        and "storage_identifier: sqlite3" in meta.read_text(errors="replace"))


def _foreign_info_main(args: argparse.Namespace) -> int:
    from mce_irl_ros.cli.bag_check import format_topics
    from mce_irl_ros.io.sources import foreign_bag_info

    try:
        d = foreign_bag_info(args.path)
    except (BagError, OSError) as exc:
        print(f"bag_info: error: {exc}", file=sys.stderr)
        return 1
    print(json_dumps(d, indent=2) if args.json else format_topics(d))
    return 0


def info_main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bag_info",
                                 description="Summarise a bag: the project's MCAP bags in full, any rosbag2 "
                                             "(SQLite3) or ROS 1 bag by its topics.")
    ap.add_argument("path", help="bag directory or .mcap file")
    ap.add_argument("--verify", action="store_true", help="check every chunk's CRC")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--strict", action="store_true", help="exit 2 if the bag is not complete")
    args = ap.parse_args(argv)
    if _foreign_storage(args.path):
        return _foreign_info_main(args)
    try:
        bi = info(args.path, verify=args.verify)
    except BagError as exc:
        print(f"bag_info: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"bag_info: error: {args.path}: {exc}", file=sys.stderr)
        return 1
    print(json_dumps(bi.to_dict(), indent=2) if args.json else format_info(bi))
    if args.strict and not bi.complete:
        return 2
    return 0


def repair_main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bag_repair",
                                 description="Rebuild a readable bag from a truncated/killed one.")
    ap.add_argument("path", help="bag directory or .mcap file")
    ap.add_argument("-o", "--output", help="write the repaired bag here (input untouched)")
    ap.add_argument("--no-backup", action="store_true",
                    help="in-place: do not keep the broken originals as *.broken")
    ap.add_argument("--dry-run", action="store_true", help="report only, change nothing")
    args = ap.parse_args(argv)
    try:
        rep = repair(args.path, args.output, backup=not args.no_backup, dry_run=args.dry_run)
    except BagError as exc:
        print(f"bag_repair: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"bag_repair: error: {args.path}: {exc}", file=sys.stderr)
        return 1
    print(rep.summary())
    if not rep.changed:
        print("  nothing to repair")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("info", "repair"):
        return (info_main if argv[0] == "info" else repair_main)(argv[1:])
    print("usage: python -m mce_irl_ros.cli.bag_tools {info,repair} PATH ...", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""``bag_check``: inspect demonstrations before learning (issue #32).

``bag_check --source SPEC BAG [BAG ...]`` reads the bags as the source spec says and reports
the episodes found and their lengths, gaps, NaN / inf values, unpaired ticks, skipped
messages, value ranges per state / action dimension and states outside the grid: a table, or
JSON with ``--json``. ``SPEC`` is a YAML file or ``builtin:transition`` (the project's own
Transition bags). Without ``--source`` it lists the topics of any bag (types, counts, rates,
whether the definitions are stored): what a spec is written from.

Exit status: 0 fine, 1 error (bad spec, a topic or field the bag lacks, unreadable bag),
2 with ``--strict`` when the check finds something (no episode, unpaired ticks, NaN / inf,
skipped messages, states outside the grid, episodes shorter than ``--horizon``, damage).

``python -m mce_irl_ros.cli.bag_check ...`` runs it too.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mce_irl_ros.io.bag import BagError
from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.io.sources import (
    SourceReport,
    SpecError,
    foreign_bag_info,
    format_report,
    source_report,
)

__all__ = ["main", "problems", "format_topics"]


def problems(rep: SourceReport) -> list[str]:
    """What ``--strict`` fails on (:meth:`SourceReport.problems`)."""
    return rep.problems()


def format_topics(info: dict) -> str:
    lines = [f"bag {info['path']} [{info['storage']}]: {info['messages']} messages over "
             f"{info['duration_s']:.3f} s"]
    lines.append(f"  {'topic':<28} {'type':<40} {'count':>8} {'rate_hz':>8} definition")
    for t in info["topics"]:
        rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.3g}"
        lines.append(f"  {t['topic']:<28} {t['type'] or '?':<40} {t['count']:>8} {rate:>8} "
                     f"{'stored' if t['definition_stored'] else 'MISSING'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bag_check", description=__doc__.split("\n\n")[1])
    ap.add_argument("bags", nargs="+", help="bags: rosbag2 directories (MCAP / SQLite3), "
                                            ".mcap / .db3 files or ROS 1 .bag files")
    ap.add_argument("--source", default="", help="source spec YAML, or builtin:transition; "
                                                 "omitted: list the bags' topics")
    ap.add_argument("--horizon", type=int, default=0,
                    help="count episodes shorter than this many steps")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--strict", action="store_true",
                    help="exit 2 when the check finds a problem (see the module doc)")
    args = ap.parse_args(argv)
    try:
        if not args.source:
            infos = [foreign_bag_info(b) for b in args.bags]
            print(json_dumps(infos if len(infos) > 1 else infos[0], indent=2) if args.json
                  else "\n".join(format_topics(i) for i in infos))
            return 0
        # the report alone: episodes are counted and dropped as they are read (memory flat in
        # the bags' length)
        rep = source_report(args.source, args.bags, horizon=args.horizon)
    except (SpecError, BagError) as exc:
        print(f"bag_check: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"bag_check: error: {exc}", file=sys.stderr)
        return 1
    found = problems(rep)
    if args.json:
        d = rep.to_dict()
        d["problems"] = found
        print(json_dumps(d, indent=2))
    else:
        print(format_report(rep))
        print("problems: " + ("none" if not found else f"{len(found)}"))
        for p in found:
            print(f"  - {p}")
    return 2 if args.strict and found else 0


if __name__ == "__main__":
    sys.exit(main())

"""Console entry ``export_demos``: demonstrations (Transition bags and / or dataset directories)
to an `imitation` trajectory dataset or a LeRobot v3.0 dataset directory; argparse and printing
around :mod:`mce_irl_ros.io.export`.

    export_demos BAG_OR_DATASET... --format imitation|lerobot -o OUT [--fps N] [--task TEXT]
    export_demos BAG... --source SPEC.yaml --format ... -o OUT   # any bag, through a source spec

``python -m mce_irl_ros.cli.export_demos ...`` runs it too. Exit status 0 written, 1 error.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mce_irl_ros.io.bag import BagError
from mce_irl_ros.io.export import FORMATS, DatasetError, read_demonstrations, write_dataset
from mce_irl_ros.io.files import json_dumps
from mce_irl_ros.io.sources import SpecError, read_source

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="export_demos",
        description="Export demonstrations (Transition bags, imitation / LeRobot dataset "
                    "directories) to an imitation trajectory dataset or a LeRobot v3.0 dataset.")
    ap.add_argument("sources", nargs="+", help="bag directories / .mcap files / dataset dirs")
    ap.add_argument("-f", "--format", required=True, choices=FORMATS, help="dataset format")
    ap.add_argument("-o", "--output", required=True, help="dataset directory to write")
    ap.add_argument("--source", default=None, metavar="SPEC",
                    help="read the bags through this source spec (YAML, see config/sources/; "
                         "io.sources.read_source) instead of as Transition bags")
    ap.add_argument("--topic", default=None, help="Transition topic (default: every one)")
    ap.add_argument("--finite", action="store_true",
                    help="drop transitions whose state / action / next_state is not finite")
    ap.add_argument("--no-split-gaps", action="store_true",
                    help="do not cut an episode where a step or a state is missing")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing OUTPUT")
    ap.add_argument("--discrete", choices=("auto", "yes", "no"), default="auto",
                    help="imitation: actions as int64 indices (auto: when every action is "
                         "one integer value)")
    ap.add_argument("--fps", type=int, default=None,
                    help="lerobot: frames per second (default: from the header stamps)")
    ap.add_argument("--task", default="demonstration", help="lerobot: the task text")
    ap.add_argument("--robot-type", default=None, help="lerobot: info.json robot_type")
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.fps is not None and args.fps < 1:
        print("export_demos: error: --fps must be >= 1", file=sys.stderr)
        return 1
    try:
        if args.source:
            cols = read_source(args.source, args.sources).columns
        else:
            cols = read_demonstrations(args.sources, topic=args.topic, finite=args.finite)
        options: dict = {"split_gaps": not args.no_split_gaps, "overwrite": args.overwrite}
        if args.format == "imitation":
            options["discrete"] = {"auto": None, "yes": True, "no": False}[args.discrete]
        else:
            options.update(fps=args.fps, task=args.task, robot_type=args.robot_type)
        report = write_dataset(cols, args.output, args.format, **options)
    except (BagError, DatasetError, SpecError) as exc:
        print(f"export_demos: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"export_demos: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json_dumps({"path": report.path, "format": report.format,
                          "episodes": report.episodes, "frames": report.frames,
                          "notes": report.notes}))
    else:
        print(report.summary())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

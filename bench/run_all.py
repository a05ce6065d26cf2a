#!/usr/bin/env python
"""Run every benchmark in bench/ (what `make bench` calls).

    .venv/bin/python -m bench.run_all [--quick] [extra args for each bench]   # from the repo root
    BENCH_ARGS=--quick make bench

Each bench/bench_*.py is run in its own process with this interpreter, as
``python -m bench.<name>`` from the repo root, in name order, and must accept
``--quick``.  Arguments given here (or in BENCH_ARGS) are
passed to every one.  Output is printed as it comes; the exit status is non-zero
if any benchmark failed.  Benchmarks print tables; they assert nothing about time.
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv=None):
    args = list(sys.argv[1:] if argv is None else argv) + shlex.split(os.environ.get("BENCH_ARGS", ""))
    if any(a in ("-h", "--help") for a in args):
        print(__doc__)
        return 0
    failed = []
    for script in sorted(HERE.glob("bench_*.py")):
        module = f"{HERE.name}.{script.stem}"
        print(f"==> python -m {module} {' '.join(args)}".rstrip(), flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, "-m", module, *args], cwd=HERE.parent)
        print(f"==> {script.name}: exit {rc}, {time.perf_counter() - t0:.0f} s", flush=True)
        if rc != 0:
            failed.append(script.name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

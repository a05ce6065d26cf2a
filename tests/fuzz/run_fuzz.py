"""The long fuzz run (``make fuzz``): each target of tests/fuzz/targets.py for FUZZ_SECONDS
(default 600) with atheris (coverage-guided libFuzzer; the mce_irl_ros modules instrumented),
starting from the committed seed corpus; new interesting inputs go to a scratch corpus
(build/fuzz/<target>/corpus), crashes to build/fuzz/<target>/crash-*. Without atheris it
falls back to hypothesis for the same time (property-based, NOT coverage-guided: said so in
its output). Prints one JSON line per target: executions, exec/s, seconds, coverage, crashes,
engine, date and load average.

Environment: FUZZ_SECONDS (time per target), FUZZ_RUNS (stop a target after this many
executions, whichever comes first; 0 = no limit), FUZZ_MAX_LEN (largest input; default the
largest seed, except :data:`MAX_LEN`), FUZZ_OUT (scratch folder, default build/fuzz).

    .venv/bin/python -m tests.fuzz.run_fuzz [TARGET ...]      # all targets by default
    .venv/bin/python -m tests.fuzz.run_fuzz --one TARGET [libFuzzer args]   (internal)
"""
from __future__ import annotations

import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(os.environ.get("FUZZ_OUT") or ROOT / "build" / "fuzz")
#: largest input per target where the largest seed is not the right bound: metadata.yaml and
#: params files are parsed by pure-Python PyYAML (~4 us a byte); the 3-4 KB real seeds are cut,
#: the compact real ones (make_corpus.compact_metadata / compact_params) hold every field.
MAX_LEN = {"metadata": 2048, "params": 1024}


def _one(name: str, args: list[str]) -> None:
    import atheris

    with atheris.instrument_imports(include=["mce_irl_ros"]):
        import mce_irl_ros.io.bag  # noqa: F401
        import mce_irl_ros.io.bag.format  # noqa: F401
        import mce_irl_ros.io.bag.reader  # noqa: F401
        import mce_irl_ros.io.bag.scan  # noqa: F401
        import mce_irl_ros.ros.conversions  # noqa: F401
        import mce_irl_ros.ros.params  # noqa: F401
    from tests.fuzz import targets

    if name == "params":
        targets._checkers()
    targets._work()

    def test_one(data: bytes) -> None:
        targets.run_one(name, data)

    atheris.Setup([sys.argv[0], *args], test_one)
    atheris.Fuzz()


def _atheris(name: str, seconds: int) -> dict:
    from tests.fuzz.targets import CORPUS

    work = OUT / name
    shutil.rmtree(work, ignore_errors=True)
    (work / "corpus").mkdir(parents=True)
    runs_limit = int(os.environ.get("FUZZ_RUNS", "0"))
    max_len = int(os.environ.get("FUZZ_MAX_LEN", "0")) or MAX_LEN.get(name, 0)
    t0 = time.monotonic()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    scratch = tempfile.mkdtemp(prefix="mce_fuzz_run_",
                               dir="/dev/shm" if os.access("/dev/shm", os.W_OK) else None)
    with open(work / "log.txt", "wb") as logf:   # written as it runs: tail -f to follow
        p = subprocess.run(
            [sys.executable, "-m", "tests.fuzz.run_fuzz", "--one", name,
             f"-max_total_time={seconds}", "-timeout=20", "-rss_limit_mb=4096",
             "-print_final_stats=1", *([f"-runs={runs_limit}"] if runs_limit else []),
             *([f"-max_len={max_len}"] if max_len else []),
             f"-artifact_prefix={work}/", str(work / "corpus"), str(CORPUS / name)],
            cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT,
            env={**os.environ, "MCE_FUZZ_SCRATCH": scratch})
    shutil.rmtree(scratch, ignore_errors=True)
    seconds_run = time.monotonic() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    log = (work / "log.txt").read_text(errors="replace")
    runs = re.findall(r"stat::number_of_executed_units:\s*(\d+)", log) or \
        re.findall(r"Done (\d+) runs", log)
    crashes = sorted(str(c) for c in work.glob("crash-*")) + \
        sorted(str(c) for c in work.glob("timeout-*")) + sorted(str(c) for c in work.glob("oom-*"))
    cov = re.findall(r"cov: (\d+)", log)
    ft = re.findall(r"ft: (\d+)", log)
    execs = int(runs[-1]) if runs else None
    rate = re.findall(r"stat::average_exec_per_sec:\s*(\d+)", log)   # fuzzing time only
    return {"target": name, "engine": "atheris (coverage-guided)", "executions": execs,
            "exec_per_s": int(rate[-1]) if rate else None,
            # CPU seconds of the fuzzing process (start-up included): on a shared machine the
            # executions per CPU second say more about the target than exec/s
            "cpu_seconds": round(cpu, 1), "exec_per_cpu_s": round(execs / cpu) if execs and cpu
            else None,
            "seconds": round(seconds_run, 1), "coverage_edges": int(cov[-1]) if cov else None,
            "features": int(ft[-1]) if ft else None, "corpus_units": len(list(
                (work / "corpus").iterdir())), "max_len": max_len or None, "crashes": crashes,
            "exit_code": p.returncode, "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
            "loadavg": [round(x, 2) for x in os.getloadavg()], "log": str(work / "log.txt")}


def _hypothesis(name: str, seconds: int) -> dict:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from tests.fuzz.targets import run_one

    n = [0]
    runs_limit = int(os.environ.get("FUZZ_RUNS", "0")) or 10 ** 12
    t0 = time.monotonic()
    crashes: list[str] = []

    @settings(max_examples=10 ** 9, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.binary(max_size=4096))
    def prop(data):
        n[0] += 1
        if time.monotonic() - t0 > seconds or n[0] > runs_limit:
            raise _Stop
        run_one(name, data)

    class _Stop(Exception):
        pass

    try:
        prop()
    except _Stop:
        pass
    except Exception as exc:  # noqa: BLE001 - a crash: reported
        crashes.append(repr(exc))
    return {"target": name, "engine": "hypothesis (property-based, not coverage-guided)",
            "executions": n[0], "seconds": round(time.monotonic() - t0, 1), "crashes": crashes}


def main(argv: list[str]) -> int:
    if argv[:1] == ["--one"]:
        _one(argv[1], argv[2:])
        return 0
    from tests.fuzz.targets import TARGETS

    seconds = int(os.environ.get("FUZZ_SECONDS", "600"))
    try:
        import atheris  # noqa: F401
        run = _atheris
    except ImportError:
        run = _hypothesis
    bad = 0
    for name in argv or sorted(TARGETS):
        r = run(name, seconds)
        bad += bool(r["crashes"])
        print(json.dumps(r), flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

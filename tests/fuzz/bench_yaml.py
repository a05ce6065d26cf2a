"""io.safe_yaml's libyaml path against its pure-Python path (docs/reliability.md, Fuzzing):
prints figures, asserts nothing about time.

    .venv/bin/python -m tests.fuzz.bench_yaml [--mutations N] [--compare N]

Both measured under atheris' instrumentation of mce_irl_ros (as ``make fuzz`` runs it) unless
``--plain`` (or no atheris):

1. CPU ms to parse each metadata seed (median of 5 rounds of 20 parses), pure vs libyaml;
2. the ``metadata`` target: CPU ms per execution over the seeds, the previous run's
   scratch corpus (build/fuzz/metadata/corpus, where there is one) and N mutations, with
   ``io.bag.format.safe_yaml_load`` the pure path, the libyaml path, or free (memo pre-filled),
   interleaved, median of 3;
3. ``--compare N``: N short random YAML-ish texts and N/25 mutated seeds through both paths;
   the number that differ (0 expected) and the first few."""
from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _instrument() -> str:
    try:
        import atheris
    except ImportError:
        return "not instrumented (no atheris)"
    with atheris.instrument_imports(include=["mce_irl_ros"]):
        import mce_irl_ros.io.bag  # noqa: F401
        import mce_irl_ros.io.bag.format  # noqa: F401
        import mce_irl_ros.io.bag.reader  # noqa: F401
        import mce_irl_ros.io.bag.scan  # noqa: F401
    return "instrumented by atheris"


def _mutate(rng: random.Random, data: bytes, alpha: bytes) -> bytes:
    d = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op, j = rng.randrange(4), rng.randrange(len(d) + 1)
        if op == 0 and d:
            d[min(j, len(d) - 1)] = rng.randrange(256)
        elif op == 1:
            d[j:j] = bytes([rng.choice(alpha)])
        elif op == 2 and d:
            del d[j:j + rng.randint(1, 8)]
        else:
            k = rng.randrange(len(d) + 1)
            d[j:j] = d[k:k + rng.randint(1, 16)]
    return bytes(d)


def _seeds(target: str, max_len: int) -> list[bytes]:
    dirs = [ROOT / "tests" / "fuzz" / "corpus" / target, ROOT / "build" / "fuzz" / target / "corpus"]
    return [p.read_bytes()[:max_len] for d in dirs if d.is_dir()
            for p in sorted(d.iterdir()) if p.is_file()]


def parse_seeds(how: str) -> None:
    from mce_irl_ros.io import safe_yaml as sy

    for p in sorted((ROOT / "tests" / "fuzz" / "corpus" / "metadata").iterdir()):
        text, r = p.read_text(), {}
        for name, fn in (("pure", sy._load_pure), ("libyaml", sy.safe_yaml_load)):
            rounds = []
            for _ in range(5):
                t0 = time.process_time()
                for _ in range(20):
                    fn(text)
                rounds.append((time.process_time() - t0) / 20 * 1000)
            r[name] = statistics.median(rounds)
        print(f"parse ({how}) {p.name} ({len(text)} B): pure {r['pure']:.2f} ms, libyaml "
              f"{r['libyaml']:.2f} ms ({r['pure'] / r['libyaml']:.1f}x)")


def metadata_target(how: str, n_mut: int) -> None:
    from mce_irl_ros.io import safe_yaml as sy
    from mce_irl_ros.io.bag import format as fmt
    from tests.fuzz import targets

    seeds = _seeds("metadata", 2048)
    rng = random.Random(0)
    inputs = seeds + [_mutate(rng, rng.choice(seeds), b":-[]{}&*!# \n'\"0123456789x")
                      for _ in range(n_mut)]
    targets._work()
    saved = fmt.safe_yaml_load, targets._MEMO_SIZE

    def run(fn, warm: bool = False) -> float:
        fmt.safe_yaml_load = fn
        targets._MEMO.clear()
        targets._MEMO_SIZE = 10 ** 6 if warm else saved[1]
        if warm:
            for x in inputs:
                targets.run_one("metadata", x)
        t0 = time.process_time()
        for x in inputs:
            targets.run_one("metadata", x)
        return (time.process_time() - t0) * 1000 / len(inputs)

    res: dict[str, list[float]] = {"pure": [], "libyaml": [], "yaml free": []}
    try:
        for _ in range(3):
            res["pure"].append(run(sy._load_pure))
            res["libyaml"].append(run(sy.safe_yaml_load))
            res["yaml free"].append(run(sy.safe_yaml_load, warm=True))
    finally:
        fmt.safe_yaml_load, targets._MEMO_SIZE = saved
        targets._MEMO.clear()
    med = {k: statistics.median(v) for k, v in res.items()}
    print(f"metadata target, {how}, {len(inputs)} inputs ({len(seeds)} seeds / corpus units, "
          f"{n_mut} mutations), CPU ms per execution, median of 3: pure {med['pure']:.2f}, "
          f"libyaml {med['libyaml']:.2f} ({med['pure'] / med['libyaml']:.2f}x), YAML free "
          f"{med['yaml free']:.2f}; rounds {({k: [round(x, 2) for x in v] for k, v in res.items()})}")


def compare(n: int) -> None:
    from mce_irl_ros.io import safe_yaml as sy

    def result(fn, text):
        try:
            return "ok", fn(text)
        except Exception as exc:  # noqa: BLE001 - compared
            return type(exc).__name__, str(exc)

    rng = random.Random(1)
    alpha = list(":-[]{}&*!#|>?,%@` \n\t\r'\"0129xe.+~\\") + [
        "\x85", "a", "b", "- ", ": ", "\n  ", "\u2028", "\ufeff", "---", "...", "!!str",
        "%YAML 1.1\n", "%TAG ! x\n", "|-", ">2"]
    texts = ["".join(rng.choice(alpha) for _ in range(rng.randint(1, 16))) for _ in range(n)]
    seeds = _seeds("metadata", 2048) + _seeds("params", 2048)
    texts += [_mutate(rng, rng.choice(seeds), b":-[]{}&*!#|>?,%@` \t\r\n'\"0123456789x")
              .decode("utf-8", "replace") for _ in range(n // 25)]
    bad = [t for t in texts if result(sy._load_pure, t) != result(sy.safe_yaml_load, t)]
    print(f"compared {len(texts)} texts ({n} short random, {n // 25} mutated seeds): "
          f"{len(bad)} differ {[t[:80] for t in bad[:5]]}")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mutations", type=int, default=100)
    ap.add_argument("--compare", type=int, default=0)
    ap.add_argument("--plain", action="store_true", help="no atheris instrumentation")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    how = "not instrumented" if a.plain else _instrument()
    parse_seeds(how)
    metadata_target(how, a.mutations)
    if a.compare:
        compare(a.compare)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

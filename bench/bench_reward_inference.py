"""Per-call cost of a learned reward at inference, one state (or a few) at a time: what a
gymnasium wrapper pays per environment step when PPO is retrained on the reward, and what the
learner node pays per live transition (docs/adversarial.md, "Inference").

    .venv/bin/python -m bench.bench_reward_inference            # ours; + imitation if its venv exists
    .venv/bin/python -m bench.bench_reward_inference --no-imitation
    .venv/bin/python -m bench.bench_reward_inference --quick    # 5 x 500 calls (make bench's --quick)

Ours: a Hopper-sized AIRL ``g`` (12 inputs, MLP (32, 32), float64), raw and with
``input_norm``, through the torch module (``net.reward_test`` under ``no_grad``) and through
``RewardNet.reward_test_numpy`` (what ``adversarial_pipeline.reward_test_fn`` now returns).
imitation 1.0.1 (in ``.venv-imitation``): its ``BasicRewardNet`` with the same layers and its
default ``RunningNorm`` on the inputs, through ``RewardNet.predict`` (numpy in / out), the call
its own wrappers make.  Each figure is the median over 7 repeats of 2000 calls, in
microseconds per call; the ratios are per call (this machine is shared: compare ratios).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
IMITATION_PY = REPO / ".venv-imitation" / "bin" / "python"
OBS, HIDDEN, CALLS, REPEATS = 12, (32, 32), 2000, 7


def median_us(fn, x) -> float:
    for _ in range(min(200, CALLS)):
        fn(x)
    ts = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        for _ in range(CALLS):
            fn(x)
        ts.append((time.perf_counter() - t) / CALLS * 1e6)
    return float(np.median(ts))


def ours(batches) -> dict:
    import torch

    from mce_irl_ros.core.reward_nets import MLPStateFn, ShapedRewardNet

    torch.set_num_threads(1)
    torch.manual_seed(0)
    out = {}
    rng = np.random.default_rng(0)
    for norm in (False, True):
        net = ShapedRewardNet(MLPStateFn(OBS, HIDDEN, input_norm=norm), MLPStateFn(OBS, HIDDEN, input_norm=norm), 0.99)
        net.update_input_norm(torch.as_tensor(rng.normal(size=(512, OBS)) * 3))

        def torch_fn(x, net=net):
            with torch.no_grad():
                return net.reward_test(torch.as_tensor(x)).numpy()
        fast = net.reward_test_numpy()
        for b in batches:
            x = rng.normal(size=(b, OBS))
            assert np.allclose(torch_fn(x), fast(x), rtol=1e-12, atol=1e-12)
            key = "norm" if norm else "raw"
            out[f"ours torch ({key}), batch {b}"] = median_us(torch_fn, x)
            out[f"ours numpy ({key}), batch {b}"] = median_us(fast, x)
    return out


IMITATION_SNIPPET = r"""
import json, sys, time
import numpy as np, torch, gymnasium as gym
from imitation.rewards.reward_nets import BasicRewardNet
from imitation.util.networks import RunningNorm
torch.set_num_threads(1)
OBS, CALLS, REPEATS = %d, %d, %d
space = gym.spaces.Box(-np.inf, np.inf, (OBS,), dtype=np.float64)
act = gym.spaces.Box(-1, 1, (3,), dtype=np.float32)
net = BasicRewardNet(space, act, use_action=False, use_next_state=False, use_done=False,
                     hid_sizes=%r, normalize_input_layer=RunningNorm)
out = {}
rng = np.random.default_rng(0)
for b in %r:
    x = rng.normal(size=(b, OBS)); a = np.zeros((b, 3)); d = np.zeros(b, dtype=bool)
    fn = lambda: net.predict(x, a, x, d)
    for _ in range(200): fn()
    ts = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        for _ in range(CALLS): fn()
        ts.append((time.perf_counter() - t) / CALLS * 1e6)
    out["imitation predict (RunningNorm), batch %%d" %% b] = float(np.median(ts))
print(json.dumps(out))
"""


def imitation(batches) -> dict:
    code = IMITATION_SNIPPET % (OBS, CALLS, REPEATS, HIDDEN, tuple(batches))
    res = subprocess.run([str(IMITATION_PY), "-c", code], capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        raise SystemExit(f"imitation side failed (rc {res.returncode}):\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--no-imitation", action="store_true")
    ap.add_argument("--quick", action="store_true", help="5 repeats of 500 calls")
    args = ap.parse_args(argv)
    global CALLS, REPEATS
    if args.quick:
        CALLS, REPEATS = 500, 5
    res = ours(args.batches)
    if not args.no_imitation:
        if IMITATION_PY.exists():
            res.update(imitation(args.batches))
        else:
            print(f"(no {IMITATION_PY}: imitation's figures left out; bench_airl.py builds that venv)")
    print(f"{'reward call':<42} {'us / call':>10}")
    for k, v in res.items():
        print(f"{k:<42} {v:>10.1f}")
    for b in args.batches:
        raw = res[f"ours torch (raw), batch {b}"] / res[f"ours numpy (raw), batch {b}"]
        line = [f"batch {b}: torch / numpy, raw {raw:.1f}x",
                f"norm {res[f'ours torch (norm), batch {b}'] / res[f'ours numpy (norm), batch {b}']:.1f}x"]
        key = f"imitation predict (RunningNorm), batch {b}"
        if key in res:
            line.append(f"imitation predict / ours numpy (norm) {res[key] / res[f'ours numpy (norm), batch {b}']:.1f}x")
        print("; ".join(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())

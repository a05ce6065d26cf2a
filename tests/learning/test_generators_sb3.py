"""SB3Generator (stable-baselines3 PPO / SAC behind the Generator protocol) and AIRL with it
on the continuous point mass, from demonstrations written to and read back from a bag.

Budgets are small (the machine has 2 shared cores); the AIRL test asserts what was measured
on seeds 0-3 with margin (docs/benchmarks.md, "AIRL on continuous control").
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
gym = pytest.importorskip("gymnasium")

from mce_irl_ros.core.generators import Generator, GeneratorReward  # noqa: E402
from mce_irl_ros.learning.sb3.generator import SB3Generator, load_policy, save_policy  # noqa: E402

torch.set_num_threads(1)
EXPERT = Path(__file__).resolve().parents[1] / "data" / "point_mass_expert_ppo.safetensors"


class ToyEnv(gym.Env):
    """Fixed-length toy task: obs = [t / L, previous action]; reward r = -|a - target|^2."""

    def __init__(self, length=5, low=-1.0, high=1.0, dim=1, terminate_at=None, truncate_at=None):
        self.L, self.dim = length, dim
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(1 + dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(np.full(dim, low, np.float32), np.full(dim, high, np.float32))
        self.terminate_at, self.truncate_at = terminate_at, truncate_at
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1 + self.dim, np.float32), {}

    def step(self, a):
        self.t += 1
        obs = np.concatenate([[self.t / self.L], np.asarray(a, np.float32)]).astype(np.float32)
        r = -float(np.sum((np.asarray(a) - 0.5) ** 2))
        term = self.terminate_at is not None and self.t >= self.terminate_at
        trunc = self.t >= (self.truncate_at or self.L)
        return obs, r, term, trunc, {}


def _toy(algo="ppo", **kw):
    env_kw = {k: kw.pop(k) for k in ("low", "high", "dim", "terminate_at", "truncate_at", "length") if k in kw}
    length = env_kw.get("length", 5)
    algo_kwargs = kw.pop("algo_kwargs", {})
    if algo == "ppo":
        algo_kwargs = {"learning_rate": 3e-3, "n_epochs": 10, "batch_size": 40, **algo_kwargs}
    else:
        algo_kwargs = {"learning_rate": 3e-3, "batch_size": 64, "buffer_size": 20_000,
                       "policy_kwargs": {"net_arch": [32, 32]}, **algo_kwargs}
    return SB3Generator(lambda: ToyEnv(**env_kw), algo=algo, length=length, discount=0.9, n_envs=4,
                        algo_kwargs=algo_kwargs, **kw)


def _target_reward(obs, acts, next_obs, dones):
    return -((acts - 0.5) ** 2).sum(-1)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_protocol_fixed_length_and_log_probs(algo):
    gen = _toy(algo, seed=1)
    assert isinstance(gen, Generator)
    r = gen.sample(6)                      # 6 > n_envs: two lockstep batches
    assert r.obs.shape == (6, 5, 2) and r.acts.shape == (6, 5, 1) and r.log_probs.shape == (6, 5)
    assert not r.dones.any()              # truncation is never a termination
    assert torch.all(r.acts.abs() <= 1.0)
    # the recorded acting log-probs are the current policy's density of the same actions
    assert torch.allclose(gen.log_prob(r), r.log_probs, atol=2e-3)
    assert r.info["env_reward"].shape == (6, 5)
    assert gen.env_steps == 30


def test_log_prob_is_a_density_in_the_env_action_space():
    """exp(log_prob) integrates to 1 over the environment's Box [-3, 1] (not [-1, 1])."""
    gen = _toy(low=-3.0, high=1.0, seed=0)
    r = gen.sample(1)
    a = np.linspace(-3.0, 1.0, 20001)[1:-1]
    obs = r.obs[:1, :1].expand(a.size, 1, 2).reshape(a.size, 1, 2)
    roll = type(r)(obs=obs, acts=torch.as_tensor(a, dtype=torch.float64).reshape(-1, 1, 1),
                   next_obs=obs, dones=torch.zeros(a.size, 1, dtype=torch.bool))
    dens = torch.exp(gen.log_prob(roll)).reshape(-1).numpy()
    integral = float(np.sum(dens) * (a[1] - a[0]))
    assert integral == pytest.approx(1.0, abs=0.02)
    # the acting log-probs use the same convention
    assert torch.allclose(gen.log_prob(r), r.log_probs, atol=2e-3)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_improve_relabels_with_fn_minus_log_pi(algo):
    """improve(fn - c log pi): the policy moves to the reward's optimum a = 0.5; with the entropy
    term (c = 1, the soft-optimal pi ∝ exp(-(a - .5)^2) on [-1, 1]) it stays wide, without it
    (c = 0) it narrows -- the relabelling, not the env's reward, drives the learner."""
    out = {}
    for c in (1.0, 0.0):
        kw = {} if algo == "ppo" else {"algo_kwargs": {"ent_coef": "auto" if c == 0 else 1.0},
                                       "gradient_steps_per_env_step": 0.5}
        gen = _toy(algo, seed=0, **kw)
        reward = GeneratorReward(_target_reward, c)
        a0 = gen.sample(40).acts.numpy().reshape(-1)
        for _ in range(25 if algo == "ppo" else 10):
            gen.sample(8)
            stats = gen.improve(reward)
        assert stats["env_steps"] == gen.env_steps
        a = gen.sample(40).acts.numpy().reshape(-1)
        out[c] = (a0.mean(), a.mean(), a.std())
    # measured (seed 0): mean 0 -> 0.24 (ppo) / 0.17 (sac) with c = 1, -> 0.57 / 0.35 with c = 0;
    # std 0.50 / 0.49 with c = 1, 0.29 / 0.34 with c = 0
    for c in (1.0, 0.0):
        assert out[c][1] > 0.1 and out[c][1] > out[c][0] + 0.15, out     # towards a = 0.5
    assert out[1.0][2] > 0.4, out                       # the entropy term keeps it wide ...
    assert out[0.0][2] < out[1.0][2] - 0.1, out         # ... without it, it narrows


def test_fixed_length_is_enforced():
    with pytest.raises(ValueError, match="terminated at step 2"):
        _toy(terminate_at=2).sample(1)
    with pytest.raises(ValueError, match="truncated at step 3"):
        _toy(truncate_at=3).sample(1)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_state_round_trip_continues_identically(tmp_path, algo):
    reward = GeneratorReward(_target_reward, 1.0)
    a = _toy(algo, seed=3, normalize_obs=True)
    for _ in range(3):
        a.sample(4)
        a.improve(reward)
    a.save(tmp_path / "gen.safetensors")
    ra = a.sample(4)
    a.improve(reward)
    # a fresh generator (other seed) loaded from the file continues exactly like `a` did:
    # the same episodes (policy, normaliser, env and torch / numpy RNG states restored) and
    # the same update (optimiser states, SAC replay buffer)
    b = _toy(algo, seed=99, normalize_obs=True).load(tmp_path / "gen.safetensors")
    assert b.env_steps == a.env_steps - 20 and b.improvements == a.improvements - 1
    rb = b.sample(4)
    assert torch.allclose(ra.acts, rb.acts) and torch.allclose(ra.log_probs, rb.log_probs)
    b.improve(reward)
    assert torch.allclose(a.log_prob(ra), b.log_prob(ra), atol=1e-6)
    # the saved file is safetensors (no pickle)
    assert (tmp_path / "gen.safetensors").read_bytes()[8:9] == b"{"


def test_saved_policy_acts_and_scores_like_the_generator(tmp_path):
    gen = _toy(low=-2.0, high=2.0, dim=2, seed=0, normalize_obs=True)
    gen.sample(4)
    r = gen.sample(3)
    save_policy(tmp_path / "p.safetensors", gen, metadata={"note": "test"})
    actor = load_policy(tmp_path / "p.safetensors", seed=0)
    obs, acts = r.obs.reshape(-1, 3).numpy(), r.acts.reshape(-1, 2).numpy()
    np.testing.assert_allclose(actor.log_prob(obs, acts), gen.log_prob(r).reshape(-1).numpy(), atol=1e-5)
    np.testing.assert_allclose(actor.act(obs, deterministic=True), gen.act(obs, deterministic=True), atol=1e-6)
    a = actor.act(obs)
    assert a.shape == (15, 2) and np.all(np.abs(a) <= 2.0)


def test_files_are_written_atomically_and_the_split_modules_are_one_api(tmp_path, monkeypatch):
    """Generator and policy files go through io.files (a failed rename leaves the old file and no
    temporary); the names importable from generators_sb3 are those of the modules it was split into."""
    import os

    from mce_irl_ros.learning.sb3 import bc_policy, optimizer_state
    from mce_irl_ros.learning.sb3 import generator as gs
    from mce_irl_ros.learning.sb3 import policy as sb3_policy
    from mce_irl_ros.learning.sb3 import support as sb3_support

    assert gs.GaussianBCPolicy is bc_policy.GaussianBCPolicy
    assert gs.optimizer_tensors is optimizer_state.optimizer_tensors
    assert gs.save_policy is sb3_policy.save_policy and gs.PolicyActor is sb3_policy.PolicyActor
    assert gs.RunningNormalizer is sb3_support.RunningNormalizer and gs.ALGOS == ("ppo", "sac")
    gen = _toy(seed=0)
    gen.sample(4)
    gen.save(tmp_path / "gen.safetensors")
    save_policy(tmp_path / "p.safetensors", gen)
    before = {f: (tmp_path / f).read_bytes() for f in ("gen.safetensors", "p.safetensors")}
    gen.improve(GeneratorReward(_target_reward, 1.0))

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        gen.save(tmp_path / "gen.safetensors")
    with pytest.raises(OSError, match="disk full"):
        save_policy(tmp_path / "p.safetensors", gen)
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == ["gen.safetensors", "p.safetensors"]
    assert {f: (tmp_path / f).read_bytes() for f in before} == before


# ----------------------------------------------------------------- AIRL on the point mass
def _expert_bag(path, n_episodes, seed=0):
    """Roll the SB3 expert (trained on the true reward) out in the point mass and write the
    Transitions into a bag with mce_irl_ros.io.bag (the recorder's format)."""
    pytest.importorskip("rclpy")
    pytest.importorskip("mce_irl_interfaces")
    from mce_irl_ros.io.bag import BagWriter
    from mce_irl_ros.ros.conversions import transition_msg
    from mce_irl_ros.tasks.gym_env import PointMassRiskyEnv

    expert = load_policy(EXPERT, seed=seed)
    env = PointMassRiskyEnv(continuous=True)
    returns = []
    with BagWriter(path) as w:
        k = 0
        for e in range(n_episodes):
            o, _ = env.reset(seed=10_000 + e)
            ret = 0.0
            for t in range(env.episode_length):
                a = np.clip(expert.act(o)[0], -1.0, 1.0)
                o2, r, _, trunc, _ = env.step(a)
                ret += r
                stamp = 1_000_000_000 + k * 1_000_000
                w.write("/transition", transition_msg(e, t, o, a, o2, truncated=trunc, stamp_ns=stamp), stamp)
                o, k = o2, k + 1
            returns.append(ret)
    return float(np.mean(returns))


def _read_bag(path):
    from mce_irl_ros.io.bag import BagReader
    from mce_irl_ros.ros.conversions import transition_from_msg

    cols = {k: [] for k in ("state", "action", "next_state", "episode_id", "step")}
    with BagReader(path) as r:
        for m in r.messages(["/transition"]):
            td = transition_from_msg(m.msg)
            for k, v in zip(cols, (td.state, td.action, td.next_state, td.episode_id, td.step)):
                cols[k].append(v)
    return {k: np.asarray(v) for k, v in cols.items()}


def test_airl_learns_from_bagged_expert_demonstrations(tmp_path):
    """AIRL (PPO generator, f - log pi, g on the position) from 30 bagged expert episodes,
    36 iterations of 16 episodes = 28.8k environment steps.

    Measured on seeds 0-3 (same demonstrations): the discriminator first separates (mean
    accuracy peaks at 0.84-0.93), then the generator catches up (mean of the last 5
    iterations 0.66-0.72); the learned g(x, y) on the 12 x 12 grid correlates with the true
    reward on the cells the expert visits (Pearson 0.61-0.70).  On all free cells it does not
    (-0.2 .. 0): the expert never enters the pit, and g does not learn how bad it is.
    """
    from mce_irl_ros.learning import adversarial_pipeline as ap
    from mce_irl_ros.tasks.grid import default_discretiser, true_reward_on_grid
    from mce_irl_ros.tasks.point_mass import default_task

    bag = tmp_path / "expert"
    expert_return = _expert_bag(bag, 30)
    assert expert_return > 60                       # the expert takes the safe path to the goal
    arrays = _read_bag(bag)
    demos, info = ap.rollouts_from_transitions(arrays["state"], arrays["action"], arrays["next_state"],
                                               arrays["episode_id"], arrays["step"], horizon=50)
    assert info["n_episodes"] == 30 and demos.acts.shape == (30, 50, 2)
    cfg = ap.AdversarialConfig(iterations=36, seed=0, reward_obs_indices=(0, 1))
    run = ap.AdversarialRun("airl", demos, ap.point_mass_env_factory(), cfg)
    run.train()
    h = run.history
    acc = (np.asarray(h["disc_acc_expert"]) + np.asarray(h["disc_acc_gen"])) / 2
    assert run.env_steps == 36 * 16 * 50 and len(acc) == 36
    assert acc.max() >= 0.8, acc                      # separates ...
    assert acc[-5:].mean() <= 0.8, acc                # ... then the generator catches up
    disc = default_discretiser()
    task = default_task()
    visited = np.zeros(disc.n_states, bool)
    visited[disc.index(demos.obs.numpy().reshape(-1, 4)[:, :2])] = True
    g = ap.grid_reward(run.net, disc)
    corr = ap.grid_correlation(g, true_reward_on_grid(task, disc), visited)
    assert corr > 0.5, corr


def _expert_demos(n_episodes, seed=0):
    from mce_irl_ros.learning import adversarial_pipeline as ap
    from mce_irl_ros.tasks.gym_env import PointMassRiskyEnv

    expert = load_policy(EXPERT, seed=seed)
    env = PointMassRiskyEnv(continuous=True)
    cols = {k: [] for k in ("state", "action", "next_state", "episode_id", "step")}
    for e in range(n_episodes):
        o, _ = env.reset(seed=20_000 + e)
        for t in range(env.episode_length):
            a = np.clip(expert.act(o)[0], -1.0, 1.0)
            o2, *_ = env.step(a)
            for k, v in zip(cols, (o, a, o2, e, t)):
                cols[k].append(v)
            o = o2
    return ap.rollouts_from_transitions(*[np.asarray(cols[k]) for k in cols], horizon=env.episode_length)[0]


@pytest.mark.parametrize("algorithm", ["airl", "airl_replay", "airl_norm", "gcl", "gan_gcl"])
def test_checkpoint_resume_continues_exactly(tmp_path, algorithm):
    """3 iterations straight == 2 iterations, checkpoint, a fresh run resumed for 1 more: the
    same history and the same reward net (every RNG, optimiser and buffer state restored;
    ``airl_replay``: also AIRL's buffer of past generator episodes; ``airl_norm``: the reward
    net's input statistics)."""
    from mce_irl_ros.learning import adversarial_pipeline as ap

    demos = _expert_demos(3)
    extra = {}
    if algorithm == "airl_replay":
        algorithm, extra = "airl", {"replay_episodes": 3, "potential_penalty": 0.1}
    if algorithm == "airl_norm":
        algorithm, extra = "airl", {"reward_input_norm": True}
    cfg = ap.AdversarialConfig(iterations=3, gen_episodes=2, n_envs=2, disc_batch_size=64,
                               reward_obs_indices=(0, 1), seed=4, **extra)
    env_fn = ap.point_mass_env_factory()
    a = ap.AdversarialRun(algorithm, demos, env_fn, cfg)
    a.train()
    b = ap.AdversarialRun(algorithm, demos, env_fn, cfg)
    b.train(2, checkpoint_path=str(tmp_path / "ck.safetensors"))
    with pytest.raises(ValueError, match="reward net|demonstrations"):
        ap.AdversarialRun(algorithm, _expert_demos(2), env_fn, cfg).load_checkpoint(tmp_path / "ck.safetensors")
    c = ap.AdversarialRun(algorithm, demos, env_fn, cfg)
    assert c.load_checkpoint(tmp_path / "ck.safetensors")["iteration"] == 2
    if "replay_episodes" in extra:
        assert c.trainer.replay.n_episodes == 3
        assert torch.equal(c.trainer.replay.obs, b.trainer.replay.obs)
    if "reward_input_norm" in extra:   # 2 iterations x 4 steps x (s, s') of 64 + 64 transitions
        assert float(c.net.g.norm.count) == float(c.net.h.norm.count) == 2 * 4 * 4 * 64
    c.train()
    assert c.iteration == a.iteration == 3 and c.env_steps == a.env_steps
    for k in a.history:
        if k not in ("wall_time", "gen_improve_seconds"):
            np.testing.assert_allclose(c.history[k], a.history[k], rtol=1e-9, atol=1e-12, err_msg=k)
    for (k, v), (_, w) in zip(a.net.state_dict().items(), c.net.state_dict().items()):
        assert torch.equal(v, w), k
    # the reward net alone from the file scores states as the run that saved it did
    x = demos.obs.reshape(-1, demos.obs.shape[2]).numpy()[:50]
    alone = ap.reward_test_fn(ap.AdversarialRun.reward_net_from_checkpoint(tmp_path / "ck.safetensors"))(x)
    np.testing.assert_array_equal(alone, b.reward_test_fn()(x))
    assert not np.array_equal(alone, a.reward_test_fn()(x))     # 2 iterations, not 3
    if "reward_input_norm" in extra:
        with pytest.raises(ValueError, match="reward_input_norm is an AIRL option"):
            ap.AdversarialRun("gcl", demos, env_fn, cfg)


def test_seals_mujoco_fixed_horizon():
    """seals' fixed-horizon MuJoCo variants fit the protocol as they are (1000 steps, never done)."""
    pytest.importorskip("seals")
    pytest.importorskip("imageio")
    gen = SB3Generator("seals/Swimmer-v1", algo="ppo", n_envs=1, discount=0.99, normalize_obs=True,
                       algo_kwargs={"n_epochs": 1, "batch_size": 500}, seed=0)
    assert gen.length == 1000 and gen.act_dim == 2
    r = gen.sample(1)
    assert r.obs.shape == (1, 1000, 10) and not r.dones.any()
    assert torch.allclose(gen.log_prob(r), r.log_probs, atol=2e-3)
    stats = gen.improve(GeneratorReward(lambda o, a, n, d: n[:, 0] - o[:, 0], 1.0))
    assert stats["env_steps"] == 1000 and math.isfinite(stats["value_loss"])

"""RiskyPath on real physics (primer section 3.3, Figure 1).

The soft-optimal (MCE) policy, planned on the *estimated* T with the *true*
reward and rolled out in the MuJoCo physics, goes round the divider (the sure
long path) and almost never falls into the pit.  A planner with ME IRL's
optimistic backup ``V_t(s) = logsumexp_a [r(s) + log E_{s'} exp V_{t+1}(s')]`` (the
core's ME trajectory model, ``core.me_irl.me_partition``)
("pay a log cost to choose the outcome") takes the risky shortcut along the
ledge instead, and falls in the pit a large fraction of the time.
"""
import numpy as np
import pytest

soft_vi = pytest.importorskip("mce_irl_ros.core.soft_vi")

from mce_irl_ros.core.me_irl import me_partition  # noqa: E402
from mce_irl_ros.tasks import true_reward_on_grid  # noqa: E402

N_EPISODES = 50


def rollout(task, disc, policy, n_episodes=N_EPISODES, seed=0):
    """Run a tabular time-indexed policy in the real physics; classify each episode."""
    rng = np.random.default_rng(seed)
    out = {"goal": 0, "pit": 0, "shortcut": 0, "safe": 0, "over_divider": 0}
    div = task.walls["wall_divider"]
    for ep in range(n_episodes):
        task.reset(seed=10_000 * seed + ep)
        shortcut = over = goal = False
        while not task.done:
            s = int(disc.index(task.position))
            a = int(rng.choice(task.n_actions, p=policy[task.t, s]))
            _, _, info = task.step(a)
            p = task.position
            shortcut |= info["in_noisy"] or info["in_pit"] or bool(task.in_region("noisy", p))
            over |= bool(div.low[0] <= p[0] <= div.high[0] and p[1] > div.high[1])
            goal |= info["at_goal"]
        out["goal"] += goal
        out["pit"] += task.in_pit
        out["shortcut"] += shortcut
        out["over_divider"] += over
        out["safe"] += goal and over and not shortcut
    return {k: v / n_episodes for k, v in out.items()}


@pytest.fixture(scope="module")
def planned(estimated):
    task, disc, mdp, info, _ = estimated
    r = true_reward_on_grid(task, disc)
    mce = soft_vi.soft_value_iteration(mdp, r)
    assert mce.policy.shape == (mdp.horizon, mdp.n_states, mdp.n_actions)
    return task, disc, mdp, r, mce.policy, me_partition(mdp, r).policy   # the ME model's optimistic planner


def reach_probability(mdp, policy, cells):
    """P(the chain under `policy` ever visits `cells`) on the estimated MDP."""
    _S, _A = mdp.n_states, mdp.n_actions
    d = mdp.initial.copy()
    hit = 0.0
    for t in range(mdp.horizon):
        hit += d[cells].sum()
        d[cells] = 0.0  # absorb what has arrived
        d = mdp.push_forward(d[:, None] * policy[t])
    return hit + d[cells].sum()


def test_mce_expert_takes_the_safe_path_in_real_physics(planned):
    task, disc, mdp, r, mce_pi, _ = planned
    st = rollout(task, disc, mce_pi, seed=1)
    print("MCE expert in physics:", st)
    assert st["goal"] >= 0.9
    assert st["safe"] >= 0.85
    assert st["shortcut"] <= 0.1
    assert st["pit"] <= 0.06


def test_optimistic_me_planner_takes_the_shortcut(planned):
    task, disc, mdp, r, mce_pi, me_pi = planned
    st_me = rollout(task, disc, me_pi, seed=2)
    print("ME-optimistic planner in physics:", st_me)
    assert st_me["shortcut"] >= 0.7
    assert st_me["over_divider"] <= 0.2
    assert st_me["pit"] >= 0.3           # the risk it ignores is real


def test_model_level_shortcut_probabilities(planned):
    """Same contrast computed exactly on the estimated MDP (no sampling)."""
    task, disc, mdp, r, mce_pi, me_pi = planned
    risky = np.nonzero(task.in_region("noisy", disc.centres()) | task.in_region("pit", disc.centres()))[0]
    p_mce = reach_probability(mdp, mce_pi, risky)
    p_me = reach_probability(mdp, me_pi, risky)
    assert p_mce < 0.05
    assert p_me > 0.8

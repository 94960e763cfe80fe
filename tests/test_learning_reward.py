"""The reward that learns is the task's: its terms are computed by the env, checked here
against plain-numpy oracles, and every training adapter passes it through unchanged.

- ``geometric``, ``precision`` and ``proximity`` run in the compiled per-robot step (both
  step paths); ``spacing_precision`` in the formation pass beside ``spacing``;
- the v2 tasks weight them (``formation_env.config.LEARNING_REWARD_WEIGHTS``), the v1
  tasks keep their reward bit for bit (a term of weight 0 adds ±0.0);
- the SB3 adapter's reward is the PettingZoo env's, step by step, for the same seeds and
  actions.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_env import formation_v1, formation_v2, rewards
from formation_env.config import LEARNING_REWARD_WEIGHTS, RewardWeights, TaskConfig
from formation_env.core.sim import FormationCore
from formation_env.task.registry import TASKS, get_task
from formation_env.task.success import success_criterion
from tests.numpy_oracle import oracle_terms
from tests.reference_core import make_core


def _run(config: TaskConfig, steps: int, B: int = 3, fast: bool = True) -> FormationCore:
    core = make_core(config, B, fast)
    core.reset([np.random.default_rng(10 + b) for b in range(B)])
    rng = np.random.default_rng(0)
    for _ in range(steps):
        core.step(rng.uniform(-1, 1, (B, config.n_robots, 2)))
    return core


@pytest.mark.parametrize("fast", [True, False], ids=["fused", "reference"])
def test_the_learning_terms_equal_their_numpy_oracles(fast: bool) -> None:
    """A dense swarm (pairs closer than the proximity margin) on the star, both paths."""
    cfg = TaskConfig.from_kwargs(
        task="Star6-v2",
        n_robots=120,
        spawn={"low": (-1.3, -1.3), "high": (1.3, 1.3), "min_separation": 0.0},
    )
    core = _run(cfg, 30, fast=fast)
    want, want_reward = oracle_terms(core)
    for k in ("geometric", "precision", "proximity"):
        np.testing.assert_allclose(core.terms[k], want[k], rtol=1e-12, atol=1e-12)
    assert (core.terms["proximity"] < 0).any(), "the scenario has no close pair"
    assert (core.terms["precision"] > 1e-3).any(), "no robot near the curve"
    # the link bonus from its definition: exp(−e/(τ/2)), τ the criterion's link tolerance
    limit = success_criterion(cfg).gap_limit(core.desired_gap)
    bonus = np.exp(-core.gap_error / (0.5 * limit[:, None]))
    np.testing.assert_allclose(core.terms["spacing_precision"], bonus, rtol=1e-14)
    # the reward is Σ w·term over all ten terms of the task
    w = cfg.rewards.as_dict()
    total = sum(w[k] * core.terms[k] for k in rewards.term_names(cfg))
    np.testing.assert_allclose(core.reward, total, rtol=1e-12, atol=1e-12)
    del want_reward


def test_terms_at_closed_form_positions() -> None:
    """Two robots 0.03 apart and one alone: proximity −(1 − 0.03/0.06) = −0.5 each for the
    pair, 0 for the third; a robot on the curve gets precision 1 and geometric 0."""
    from formation_env.shapes import load_shape

    star = load_shape("star")
    on_curve = tuple(float(v) for v in star.efd(np.array([0.3]))[0])
    cfg = TaskConfig.from_kwargs(
        task="Star6-v2",
        n_robots=3,
        spawn_positions=((0.0, 0.0), (0.03, 0.0), on_curve),
    )
    core = FormationCore(cfg, 1)
    core.reset([np.random.default_rng(0)])
    np.testing.assert_allclose(core.terms["proximity"][0, :2], [-0.5, -0.5], rtol=1e-12)
    assert core.terms["proximity"][0, 2] == 0.0
    assert core.terms["geometric"][0, 2] == pytest.approx(0.0, abs=1e-9)
    assert core.terms["precision"][0, 2] == pytest.approx(1.0, abs=1e-6)
    d = core.curve_dist[0, 0]
    assert core.terms["precision"][0, 0] == pytest.approx(np.exp(-d / 0.01), rel=1e-12)


def test_the_v2_tasks_weight_the_learning_terms_and_v1_keeps_its_reward() -> None:
    for t in TASKS.values():
        cfg = TaskConfig.from_kwargs(task=t.name)
        if t.version == 2:
            assert cfg.rewards == RewardWeights(**LEARNING_REWARD_WEIGHTS), t.name
        elif t.version == 1:
            w = cfg.rewards
            assert (w.distance, w.spring, w.spacing) == (1.0, 0.0, 1.0), t.name
            assert w.geometric == w.precision == w.proximity == w.spacing_precision == 0.0
            assert w.collision == 0.0
    v1 = _run(TaskConfig.from_kwargs(task="Star6-v1"), 20)
    w = v1.config.rewards
    np.testing.assert_array_equal(
        v1.reward, w.distance * v1.terms["distance"] + w.spacing * v1.terms["spacing"]
    )


@pytest.mark.parametrize("task", ["Star6-v2", "Ellipse5Chain-v2", "Moving-v2"])
def test_the_sb3_adapter_reward_is_the_pettingzoo_reward(task: str) -> None:
    """Same seed and actions: the adapter's per-slot reward is the env's, step by step, and
    the terms it reports at the end of an episode are the env's episode means."""
    pytest.importorskip("stable_baselines3")
    from gymnasium.utils import seeding

    from formation_env.training.vec_adapter import FormationSB3VecEnv

    kwargs = {**get_task(task).env_kwargs, "max_cycles": 40}
    venv = FormationSB3VecEnv(num_swarms=1, **kwargs)
    penv = formation_v2.parallel_env(**kwargs)
    obs_p, _ = penv.reset(seed=7)
    venv._rngs = [seeding.np_random(7)[0]]  # the PettingZoo env's reset(seed=7) stream
    obs_v = venv.reset()
    agents = penv.possible_agents
    np.testing.assert_array_equal(obs_v, np.stack([obs_p[a] for a in agents]))
    rng = np.random.default_rng(1)
    sums = np.zeros((len(agents), len(penv.config.rewards.as_dict())))
    for step in range(40):
        act = rng.uniform(-1, 1, (len(agents), 2)).astype(np.float32)
        obs_p, rew_p, _, trunc, infos_p = penv.step(dict(zip(agents, act)))
        obs_v, rew_v, dones, infos_v = venv.step(act)
        np.testing.assert_allclose(rew_v, [rew_p[a] for a in agents], rtol=1e-6, atol=1e-7)
        sums += [[infos_p[a][rewards.info_key(k)] for k in rewards.term_names(penv.config)]
                 for a in agents]  # fmt: skip
        if step < 39:
            np.testing.assert_array_equal(obs_v, np.stack([obs_p[a] for a in agents]))
    assert dones.all() and all(trunc.values())
    got = [[infos_v[i]["reward_terms"][k] for k in rewards.term_names(penv.config)]
           for i in range(len(agents))]  # fmt: skip
    np.testing.assert_allclose(got, sums / 40, rtol=1e-12, atol=1e-12)


def test_formation_v1_and_v2_modules_build_their_versions() -> None:
    v1 = formation_v1.parallel_env(shape="star", n_robots=6)
    v2 = formation_v2.parallel_env(shape="star", n_robots=6)
    assert v1.config == TaskConfig.from_kwargs(task="Star6-v1")
    assert v2.config == TaskConfig.from_kwargs(task="Star6-v2")
    assert v1.config.rewards != v2.config.rewards

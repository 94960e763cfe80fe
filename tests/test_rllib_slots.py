"""RLlib on the batched core: the robot-slot env in RLlib, the recipe on it, and the
observation normalisation its PPO module carries.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from formation_env.cli import main  # noqa: E402
from formation_env.ray_backend import init_ray  # noqa: E402
from formation_env.training.rllib_env import (  # noqa: E402
    make_multi_agent_env,
    make_robot_slots_env,
)


@pytest.fixture(scope="module")
def local_ray():
    init_ray(num_cpus=2)
    yield
    ray.shutdown()


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("task", ["Star6-v2", "Ellipse5Chain-v2"])
def test_the_two_rllib_routes_see_the_same_episode(task):
    """One swarm through the robot slots and through RLlib's ParallelPettingZooEnv: the
    same observations and rewards for the same actions, bit for bit (rewards as float32)."""
    cfg = {"task": task, "max_cycles": 30}
    slots = make_robot_slots_env({**cfg, "num_envs": 6 if "Star" in task else 5})
    multi = make_multi_agent_env(cfg)
    obs, _ = slots.reset(seed=11)
    mobs, _ = multi.reset(seed=11)
    agents = sorted(mobs, key=lambda a: int(a.split("_")[-1]))
    np.testing.assert_array_equal(obs, np.stack([mobs[a] for a in agents]))
    rng = np.random.default_rng(1)
    for _ in range(30):
        act = rng.uniform(-1, 1, (len(agents), 2)).astype(np.float32)
        obs, reward, _, truncated, _ = slots.step(act)
        mobs, mrew, _, mtrunc, _ = multi.step({a: act[i] for i, a in enumerate(agents)})
        np.testing.assert_array_equal(obs, np.stack([mobs[a] for a in agents]))
        np.testing.assert_array_equal(reward, np.array([mrew[a] for a in agents], np.float32))
        np.testing.assert_array_equal(truncated, [mtrunc[a] for a in agents])
    assert truncated.all() and mtrunc["__all__"]


_SMALL = [
    "--task", "ellipse5_v2", "--train-batch-size", "1000", "--minibatch-size", "250",
    "--num-epochs", "1", "--num-env-runners", "1", "--num-envs-per-runner", "4",
    "--train-max-cycles", "50", "--eval-every", "2", "--eval-episodes", "2",
    "--checkpoint-every", "1",
]  # fmt: skip


def test_slots_recipe_trains_checkpoints_resumes_and_evaluates(local_ray, tmp_path):
    from formation_env.baselines.evaluate import compare

    out = ["--out", str(tmp_path), "--run-name", "run"]
    assert main(["train", "--backend", "rllib", *_SMALL, "--timesteps", "2000", *out]) == 0
    run = tmp_path / "run"
    rows = _rows(run / "progress.csv")
    # 4 swarms x 5 robots = 20 slots x 50 steps = 1000 robot-steps per iteration
    assert [int(r["robot_steps"]) for r in rows] == [1000, 2000]
    assert [int(r["swarm_steps"]) for r in rows] == [200, 400]
    meta = json.loads((run / "final" / "formation_env.json").read_text())
    assert meta["env_layout"] == "slots"
    assert meta["policy_id"] == "default_policy"
    assert [int(r["iteration"]) for r in _rows(run / "eval.csv")] == [2]

    last = run / "checkpoints" / "last"
    assert main(["train", "--backend", "rllib", *_SMALL, "--timesteps", "3000",
                 "--resume", str(last)]) == 0  # fmt: skip
    rows = _rows(run / "progress.csv")
    assert [(int(r["iteration"]), int(r["robot_steps"])) for r in rows][-1] == (3, 3000)

    from ray.rllib.core.rl_module.rl_module import RLModule

    from formation_env.training.rllib_policy import module_path

    module = RLModule.from_checkpoint(str(module_path(run / "final")))
    # the normaliser saw every trained observation (3 iterations of 1000), and no other
    assert float(module.obs_count) == 3000.0

    spec = f"rllib:{run / 'final'}"
    batch = compare([spec], "ellipse5_v2", [0, 1], max_cycles=40, backend="batch")
    env = compare([spec], "ellipse5_v2", [0, 1], max_cycles=40, backend="env")
    (label,) = batch
    assert batch[label].episodes == env[label].episodes


def test_runners_act_with_the_learners_normaliser_and_checkpoint_keeps_it(local_ray, tmp_path):
    """After an update the env runners' module copy (weights and normaliser) acts as the
    learner's module does, and a saved checkpoint loaded as a policy acts the same."""
    import torch

    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_policy import RLlibPolicy
    from formation_env.training.rllib_ppo import Args, build_config

    register_rllib_envs()
    args = Args(
        task="Star6-v2", train_batch_size=960, minibatch_size=480, num_epochs=1,
        num_env_runners=1, num_envs_per_runner=4, train_max_cycles=40,
    )  # fmt: skip
    algo = build_config(args).build_algo()
    try:
        for _ in range(2):
            algo.train()
        learner_module = algo.get_module()
        obs = np.random.default_rng(0).normal(size=(256, 29)).astype(np.float32)

        def act(module):
            with torch.no_grad():
                out = module.forward_inference({"obs": torch.from_numpy(obs)})
            return out["action_dist_inputs"].numpy()

        (runner_out,) = algo.env_runner_group.foreach_env_runner(
            lambda r: act(r.module), local_env_runner=False
        )
        np.testing.assert_array_equal(runner_out, act(learner_module))
        assert float(learner_module.obs_count) == 1920.0
        path = tmp_path / "ckpt"
        algo.save_to_path(str(path))
        (path / "formation_env.json").write_text(json.dumps({"policy_id": "default_policy"}))
    finally:
        algo.stop()
    import formation_env

    env = formation_env.parallel_env(task="Star6-v2")
    loaded = RLlibPolicy(str(path), env)
    live = RLlibPolicy(learner_module, env)
    raw = np.random.default_rng(2).normal(size=(3, 6, 29)).astype(np.float32)
    np.testing.assert_array_equal(loaded.act_batch(raw), live.act_batch(raw))


def test_normaliser_statistics_are_the_running_moments():
    """The module's statistics after folding in two batches are the mean and population
    variance of their union, and its input is clip((x - mean)/sqrt(var + 1e-8), -10, 10)
    of the observation with its fine features tanh(x/0.025) appended."""
    import dataclasses

    import gymnasium as gym
    import torch
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from formation_env.training.rllib_module import ObsNormPPOModule, _moments, merge_moments

    rng = np.random.default_rng(3)
    a = rng.normal(2.0, 3.0, (500, 6))
    b = rng.normal(-1.0, 0.5, (300, 6))
    both = np.concatenate([a, b])
    m = merge_moments(_moments(a), _moments(b))
    np.testing.assert_allclose(m.mean, both.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(m.m2 / m.count, both.var(axis=0), rtol=1e-12)

    config = dataclasses.asdict(DefaultModelConfig(fcnet_hiddens=[8], free_log_std=True))
    module = ObsNormPPOModule(
        observation_space=gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
        action_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
        model_config={**config, "fine_feature_columns": [0, 2], "log_std_init": -0.5},
    )
    assert module.env_observation_space.shape == (4,)  # what the env gives
    assert module.observation_space.shape == (6,)  # what the networks read
    assert module.get_ctor_args_and_kwargs()[1]["observation_space"].shape == (4,)
    assert torch.all(module.pi.log_std == -0.5)
    x = torch.from_numpy(rng.normal(size=(7, 4)).astype(np.float32) * 0.04)
    feats = module.features(x).numpy()
    want_feats = np.concatenate([x.numpy(), np.tanh(x.numpy()[:, [0, 2]] / 0.025)], axis=1)
    np.testing.assert_allclose(feats, want_feats, rtol=1e-6)
    assert torch.equal(module.normalize(module.features(x)), module.features(x))  # no stats yet
    module.fold_in(_moments(a))
    module.fold_in(_moments(b))
    assert float(module.obs_count) == 800.0
    want = np.clip((feats - both.mean(0)) / np.sqrt(both.var(0) + 1e-8), -10, 10)
    np.testing.assert_allclose(
        module.normalize(module.features(x)).numpy(), want, rtol=2e-6, atol=2e-6
    )


def test_reward_scale_is_the_running_std_of_the_discounted_return():
    """The learner's reward scale: R_t = gamma R_(t-1) + r_t along each episode, carried
    across train batches, its running variance over every real step, rewards divided by
    sqrt(var + 1e-8) and clipped to 10 (SB3's VecNormalize), checked on two chunks of one
    episode against a direct computation."""
    import dataclasses

    import gymnasium as gym
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    from formation_env.training.rllib_module import ObsNormPPOModule, RewardScaleConnector

    config = dataclasses.asdict(DefaultModelConfig(fcnet_hiddens=[8], free_log_std=True))
    module = ObsNormPPOModule(
        observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float32),
        action_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
        model_config=config,
    )
    multi = MultiRLModule(rl_module_specs={})
    multi.add_module("default_policy", module)
    gamma = 0.9
    connector = RewardScaleConnector(gamma=gamma)
    rng = np.random.default_rng(4)
    rewards = rng.normal(1.0, 2.0, 30)
    episode = SingleAgentEpisode(observations=[np.zeros(3, np.float32)])
    for r in rewards:
        episode.add_env_step(np.zeros(3, np.float32), np.zeros(2, np.float32), float(r))
    chunks = [episode[:12], episode[12:]]  # one episode in two train batches
    returns = np.zeros(30)
    acc = 0.0
    for t, r in enumerate(rewards):
        acc = gamma * acc + r
        returns[t] = acc
    seen: list[float] = []
    for chunk, rows in zip(chunks, (slice(0, 12), slice(12, 30))):
        r = torch.as_tensor(rewards[rows], dtype=torch.float32)
        batch = {"default_policy": {Columns.REWARDS: r}}
        out = connector(rl_module=multi, batch=batch, episodes=[chunk])
        seen.extend(returns[rows])
        scale = np.sqrt(np.var(seen) + 1e-8)
        np.testing.assert_allclose(
            out["default_policy"][Columns.REWARDS].numpy(),
            np.clip(rewards[rows] / scale, -10, 10),
            rtol=1e-5,
        )
    assert float(module.return_count) == 30.0


def test_the_slots_module_id_is_rllibs_default():
    from ray.rllib.core import DEFAULT_MODULE_ID

    from formation_env.training.rllib_ppo import SLOTS_MODULE_ID

    assert SLOTS_MODULE_ID == DEFAULT_MODULE_ID


def test_bad_layout_and_batch_are_refused():
    from formation_env.training.rllib_ppo import Args, validate_args

    with pytest.raises(ValueError, match="--env-layout must be one of"):
        validate_args(Args(task="Star6-v2", env_layout="grouped"))
    with pytest.raises(ValueError, match="--minibatch-size \\(5000\\) must not exceed"):
        validate_args(Args(task="Star6-v2", train_batch_size=4000, minibatch_size=5000))
    with pytest.raises(ValueError, match="multiple of the 6 robots"):
        make_robot_slots_env({"task": "Star6-v2", "num_envs": 7})


def test_batched_runner_gives_rllibs_own_episodes(local_ray):
    """The batched env runner and RLlib's SingleAgentEnvRunner, on the same env seed and
    torch seed, return the same episode chunks over three sample calls that cross two
    episode ends: observations, actions, rewards, log-probs, distribution inputs, start
    times, truncation flags, and chunk ids that continue where an episode continues."""
    import torch
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_ppo import Args, build_config

    register_rllib_envs()
    args = Args(task="Star6-v2", num_env_runners=0, num_envs_per_runner=2, train_max_cycles=25)
    runs = {}
    for name, cls in (("rllib", SingleAgentEnvRunner), ("batched", None)):
        config = build_config(args)
        if cls is not None:
            config = config.env_runners(env_runner_cls=cls)
        algo = config.build_algo()
        try:
            chunks = []
            for call in range(3):
                torch.manual_seed(100 + call)
                chunks.append(algo.env_runner.sample(num_timesteps=12 * 16, explore=True))
            runs[name] = chunks
        finally:
            algo.stop()
    for ours, theirs in zip(runs["batched"], runs["rllib"], strict=True):
        key = lambda e: (e.t_started, e.get_observations(0).tobytes())  # noqa: E731
        ours, theirs = sorted(ours, key=key), sorted(theirs, key=key)
        assert len(ours) == len(theirs)
        for a, b in zip(ours, theirs, strict=True):
            assert (len(a), a.t_started, a.is_truncated, a.is_terminated) == (
                len(b), b.t_started, b.is_truncated, b.is_terminated
            )  # fmt: skip
            np.testing.assert_array_equal(a.get_observations(), b.get_observations())
            np.testing.assert_array_equal(a.get_actions(), b.get_actions())
            np.testing.assert_array_equal(a.get_rewards(), b.get_rewards())
            for col in ("action_logp", "action_dist_inputs"):
                np.testing.assert_allclose(
                    a.get_extra_model_outputs(col), b.get_extra_model_outputs(col), rtol=1e-6
                )
    # a chunk that continues an episode keeps its id: 16 steps per call, 25-step episodes
    first, second = runs["batched"][0], runs["batched"][1]
    continued = {e.id_ for e in first if not e.is_done} & {e.id_ for e in second}
    assert len(continued) == 12  # every slot's episode runs on into the second call

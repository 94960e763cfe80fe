"""Tests of the PPO recipe on the v1 formation tasks: the spacing reward reaches training,
the centralised critic (trains, reloads, acts on local observations only), training on a
mix of swarm sizes, and a checkpoint trained at N = 6 acting at N = 24."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from tiny_runs import tiny_args  # noqa: E402

from formation_env.training.ppo import Args, make_env, train, validate_args  # noqa: E402

torch.set_num_threads(1)


def tiny_v1_args(tmp_path: Path, **changes: object) -> Args:
    """A run of a few seconds on Star6-v1: 4 swarms of 6 robots, 16-step rollouts."""
    v1 = {"task": "Star6-v1", "total_timesteps": 768, "seed": 5, "batch_size": 192}
    return tiny_args(tmp_path, **{**v1, **changes})


def _inner(venv: object) -> object:
    while hasattr(venv, "venv"):
        venv = venv.venv  # type: ignore[attr-defined]
    return venv


def test_v1_training_reward_carries_the_spacing_weight(tmp_path: Path) -> None:
    """Without ``w_spacing`` the recipe replaced the task's weights and trained v1 tasks
    with a spacing weight of 0."""
    venv = make_env(tiny_v1_args(tmp_path, w_spacing=2.5), seed=0)
    assert _inner(venv).config.rewards.spacing == 2.5
    v0 = make_env(tiny_v1_args(tmp_path, task="star6"), seed=0)
    assert _inner(v0).config.spacing is None


def test_bad_critic_and_sizes_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--critic must be one of"):
        validate_args(tiny_v1_args(tmp_path, critic="global"))
    with pytest.raises(ValueError, match="--train-sizes must be integers >= 1"):
        validate_args(tiny_v1_args(tmp_path, train_sizes=(6, 0)))
    with pytest.raises(ValueError, match="one swarm size"):
        validate_args(tiny_v1_args(tmp_path, critic="central", train_sizes=(3, 6)))


def test_central_critic_trains_reloads_and_acts_on_local_obs(tmp_path: Path) -> None:
    from formation_env.baselines.tasks import make_env as make_task_env
    from formation_env.baselines.tasks import resolve_task
    from formation_env.training.central_critic import CentralCriticPolicy
    from formation_env.training.policy import PPOPolicy, augment_obs, read_extras

    res = train(tiny_v1_args(tmp_path, critic="central", eval_freq=384, eval_episodes=2))
    assert isinstance(res.model.policy, CentralCriticPolicy)
    inner = _inner(res.model.get_env())
    local, state = inner.local_dim, 6 * 29 + 1
    assert res.model.observation_space.shape == (local + state,)
    assert read_extras(res.final_path)["central_critic"] == {"local_dim": local, "state_dim": state}
    # the critic reads the swarm state, the actor does not
    x = torch.zeros((1, local + state))
    y = x.clone()
    y[0, local:] = 3.0
    pol = res.model.policy
    with torch.no_grad():
        assert torch.equal(
            pol.get_distribution(x).distribution.mean, pol.get_distribution(y).distribution.mean
        )
        assert not torch.equal(pol.predict_values(x), pol.predict_values(y))
    # reloaded from the zip: the same policy class, the same actions as the live model
    env = make_task_env(resolve_task("star6_v1")[1])
    obs, _ = env.reset(seed=4)
    policy = PPOPolicy(res.final_path, env)
    assert isinstance(policy.model.policy, CentralCriticPolicy)
    assert policy.obs_dim == 29
    stacked = np.stack([obs[a] for a in env.possible_agents])
    got = policy.act_batch(stacked)
    padded = np.concatenate([augment_obs(stacked), np.zeros((6, state), np.float32)], axis=1)
    want, _ = res.model.policy.predict(
        res.model.get_env().normalize_obs(padded), deterministic=True
    )
    np.testing.assert_allclose(got, np.clip(want, -1, 1), rtol=1e-5, atol=1e-6)


def test_mixed_sizes_train_and_seed_deterministically(tmp_path: Path) -> None:
    from formation_env.training.mixed_sizes import MixedSizeVecEnv, split_swarms

    assert split_swarms(8, (3, 6, 12)) == [8, 4, 2]
    args = tiny_v1_args(tmp_path, train_sizes=(3, 6, 12), num_swarms=4, batch_size=192)
    a, b = make_env(args, seed=1), make_env(args, seed=1)
    mix = _inner(a)
    assert isinstance(mix, MixedSizeVecEnv)
    assert [p.n_robots for p in mix.parts] == [3, 6, 12]
    assert mix.num_envs == 4 * 3 + 2 * 6 + 1 * 12
    np.testing.assert_array_equal(mix.reset(), _inner(b).reset())
    assert not np.allclose(_inner(make_env(args, seed=2)).reset(), mix.reset())
    res = train(args)
    assert res.num_timesteps >= 768


def test_checkpoint_trained_at_six_runs_at_twenty_four(tmp_path: Path) -> None:
    from formation_env.baselines.evaluate import evaluate
    from formation_env.task.registry import get_task

    res = train(tiny_v1_args(tmp_path))
    task = {**get_task("star6_v1").env_kwargs, "n_robots": 24}
    out = evaluate(f"ppo:{res.final_path}", task, episodes=1, max_cycles=10)
    assert len(out.episodes) == 1
    assert np.isfinite(out.episodes[0]["final_mean_distance"])


def test_a_spacing_weight_on_a_task_without_spacing_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="needs a task with a spacing"):
        validate_args(tiny_v1_args(tmp_path, task="star6", w_spacing_precision=1.0))


_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["ellipse5_v1", "star6_v1", "star6chain_v1"])
def test_shipped_v1_checkpoint_loads_and_acts(name: str) -> None:
    path = _ROOT / "training" / "checkpoints" / f"{name}.zip"
    if not path.is_file():
        pytest.skip(f"{path.name} not trained yet")
    from formation_env.baselines.specs import load_policy_spec
    from formation_env.baselines.tasks import make_env as make_task_env
    from formation_env.baselines.tasks import resolve_task
    from formation_env.task.registry import get_task
    from formation_env.training.policy import read_extras

    assert path.stat().st_size < 600_000
    extras = read_extras(path)
    assert extras["vecnormalize"]["norm_obs"] is True
    assert get_task(extras["task"]).name == name
    env = make_task_env(resolve_task(name)[1])
    obs, _ = env.reset(seed=0)
    policy = load_policy_spec(f"ppo:{name}", env)  # the bare name finds the shipped file
    act = policy.act(obs)
    assert set(act) == set(env.possible_agents)
    assert all(np.all(np.abs(a) <= 1) for a in act.values())


def test_cli_evaluates_the_shipped_star6_v1_checkpoint(tmp_path: Path) -> None:
    path = _ROOT / "training" / "checkpoints" / "star6_v1.zip"
    if not path.is_file():
        pytest.skip("star6_v1.zip not trained yet")
    from formation_env.cli import main

    rc = main(
        [
            "evaluate",
            "--policy",
            f"ppo:{path}",
            "--task",
            "Star6-v1",
            "--episodes",
            "1",
            "--max-cycles",
            "20",
            "--out",
            str(tmp_path),
            "--no-figures",
        ]
    )
    assert rc == 0


def test_seed_stats_mean_iqm_and_intervals() -> None:
    from formation_env.training.seed_report import median_seed, seed_stats

    st = seed_stats([0.0, 0.9, 0.92, 0.94, 1.0])
    assert st["n"] == 5
    assert st["mean"] == pytest.approx(0.752)
    # the IQM drops a quarter of the mass at each end: the outlying 0.0 counts for little
    assert st["iqm"] == pytest.approx(0.92, abs=1e-9)
    assert st["mean_low"] <= st["mean"] <= st["mean_high"]
    assert st["iqm_low"] <= st["iqm"] <= st["iqm_high"]
    assert seed_stats([0.5, 0.5, 0.5])["mean_low"] == 0.5  # no spread: a zero-width interval
    assert seed_stats([float("nan")])["n"] == 0
    recs = {
        s: {"success_rate": r, "final_spacing_error": e}
        for s, r, e in [
            (0, 0.9, 0.01),
            (1, 1.0, 0.02),
            (2, 0.8, 0.01),
            (3, 0.9, 0.005),
            (4, 1.0, 0.01),
        ]
    }
    # order: s4 (1.0, .01), s1 (1.0, .02), s3 (.9, .005), s0 (.9, .01), s2 (.8): the middle is s3
    assert median_seed(recs) == 3

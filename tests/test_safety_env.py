"""The barrier filter through the environments: infos, batched = single, the guarantee
on the registered tasks, and the reference still solving its task."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium as gym
import numpy as np
import pytest

import formation_env  # noqa: F401  (registers the ids)
from formation_env.baselines.evaluate import evaluate
from formation_env.envs.pettingzoo_env import parallel_env
from formation_env.envs.vector_env import FormationVectorEnv

D = 0.05  # the default safety distance: two robot radii


def _random_episode(env, seed, steps):
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    frames = [np.stack([obs[a] for a in env.possible_agents])]
    for _ in range(steps):
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, _, _, _, infos = env.step(act)
        frames.append(np.stack([obs[a] for a in env.possible_agents]))
    return np.stack(frames), infos


def test_pettingzoo_infos_carry_the_filter_per_robot():
    env = parallel_env(task="Star6-v2", safety_filter="barrier")
    _, infos = env.reset(seed=0)
    assert infos["robot_0"]["safety_active"] is False
    assert infos["robot_0"]["safety_correction"] == 0.0
    _, infos = _random_episode(env, 0, 5)
    for info in infos.values():
        assert isinstance(info["safety_active"], bool)
        assert isinstance(info["safety_correction"], float) and info["safety_correction"] >= 0
    plain = parallel_env(task="Star6-v2")
    _, infos = plain.reset(seed=0)
    assert "safety_active" not in infos["robot_0"]


def test_vector_and_gym_infos_carry_the_filter_per_robot():
    venv = FormationVectorEnv(num_envs=3, task="Star6-v2", safety_filter="barrier")
    venv.reset(seed=0)
    _, _, _, _, info = venv.step(np.zeros(venv.action_space.shape, dtype=np.float32))
    assert info["safety_active"].shape == (3, 6) and info["safety_active"].dtype == bool
    assert info["safety_correction"].shape == (3, 6)
    genv = gym.make("formation_env/Star6-v2", safety_filter="barrier")
    genv.reset(seed=0)
    _, _, _, _, info = genv.step(genv.action_space.sample())
    assert info["safety_active"].shape == (6,) and info["safety_correction"].shape == (6,)


@pytest.mark.parametrize("task", ["Star6-v2", "RandomShape-v2", "Switch-v2"])
def test_batched_equals_single_with_the_filter(task):
    steps, B = 60, 3
    venv = FormationVectorEnv(num_envs=B, task=task, n_robots=12, safety_filter="barrier")
    obs, _ = venv.reset(seed=7)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, *venv.action_space.shape)).astype(np.float32)
    batched = [obs]
    active = 0
    for t in range(steps):
        obs, _, _, _, info = venv.step(actions[t])
        batched.append(obs)
        active += int(info["safety_active"].sum())
    assert active > 0  # the filter did act
    batched = np.stack(batched)  # (T+1, B, N·D)
    for b in range(B):
        env = parallel_env(task=task, n_robots=12, safety_filter="barrier")
        obs, _ = env.reset(seed=7 + b)
        keys = env.possible_agents
        single = [np.concatenate([obs[a] for a in keys])]
        for t in range(steps):
            act = actions[t, b].reshape(len(keys), 2)
            obs, _, _, _, _ = env.step({a: act[i] for i, a in enumerate(keys)})
            single.append(np.concatenate([obs[a] for a in keys]))
        if task.startswith("RandomShape"):
            # swarms of different shapes take the numpy reference path, which agrees with
            # the single env to float32 round-off, filter or not (the filter itself is
            # bit-identical batched: tests/test_safety_filter.py)
            np.testing.assert_allclose(batched[:, b], np.stack(single), rtol=0, atol=1e-6)
        else:
            assert np.array_equal(batched[:, b], np.stack(single)), task


def test_the_same_seed_gives_the_same_filtered_episode():
    a, _ = _random_episode(parallel_env(task="Star24-v2", safety_filter="barrier"), 3, 80)
    b, _ = _random_episode(parallel_env(task="Star24-v2", safety_filter="barrier"), 3, 80)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("n_robots", [24, 48])
def test_random_actions_never_bring_a_pair_under_the_safety_distance(n_robots):
    kwargs = {"task": "Star6-v2", "n_robots": n_robots, "spawn_low": (-1.0, -1.0),
              "spawn_high": (1.0, 1.0), "max_cycles": 200}  # fmt: skip
    _, infos = _random_episode(parallel_env(**kwargs, safety_filter="barrier"), 0, 199)
    closest = infos["robot_0"]["min_pair_distance"]
    assert closest >= D - 1e-8
    # the same episode without the filter does come closer (the test can fail)
    _, infos = _random_episode(parallel_env(**kwargs), 0, 199)
    assert infos["robot_0"]["min_pair_distance"] < D


def test_the_reference_still_solves_its_task_with_the_filter():
    res = evaluate("reference", {"task": "Star6-v2", "safety_filter": "barrier"}, seeds=range(8))
    assert res.summary["success_rate"] == 1.0
    assert res.summary["min_pair_distance"] >= D - 1e-8
    s = res.summary
    assert 0.0 <= s["safety_intervention_rate"] < 0.2
    # its interval stays in [0, 1] (a t interval over few episodes would not)
    assert 0.0 <= s["safety_intervention_rate_ci_low"] <= s["safety_intervention_rate_ci_high"] <= 1
    assert s["safety_correction_ci_low"] >= 0.0


def test_evaluate_takes_the_filter_and_refuses_an_unknown_one_in_one_line(tmp_path, capsys):
    from formation_env.cli import main

    rc = main(["evaluate", "--safety-filter", "cbf", "--out", str(tmp_path / "a"), "--no-figures"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and "cbf" in err[0] and "Traceback" not in err[0]
    rc = main(["evaluate", "--policy", "reference", "--task", "Star6-v2", "--episodes", "2",
               "--max-cycles", "40", "--safety-filter", "barrier", "--out", str(tmp_path / "b"),
               "--no-figures"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0 and "filter active" in out and "safety_filter=barrier" in out

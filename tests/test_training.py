"""Tests of the PPO recipe: adapter, smoke training, determinism, resume, SuperSuit route."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from tiny_runs import tiny_args  # noqa: E402

from formation_env.training.ppo import train  # noqa: E402
from formation_env.training.vec_adapter import FormationSB3VecEnv  # noqa: E402

torch.set_num_threads(1)

_ROOT = Path(__file__).resolve().parents[1]


def _params(model: object) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


# ---------------------------------------------------------------------------- adapter
def test_adapter_slots_truncation_and_seeding() -> None:
    venv = FormationSB3VecEnv(num_swarms=3, seed=7, shape="ellipse", n_robots=4, max_cycles=5)
    assert venv.num_envs == 12
    obs = venv.reset()
    assert obs.shape == (12, 25) and obs.dtype == np.float32
    again = FormationSB3VecEnv(num_swarms=3, seed=7, shape="ellipse", n_robots=4, max_cycles=5)
    np.testing.assert_array_equal(obs, again.reset())
    # swarms differ (independent Generators)
    assert not np.allclose(obs[:4], obs[4:8])
    act = np.zeros((12, 2), dtype=np.float32)
    for _ in range(5):
        obs2, rew, dones, infos = venv.step(act)
        assert rew.shape == (12,) and dones.shape == (12,)
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (25,)
        assert set(info["formation"]) >= {"final_distance", "spring_error", "in_formation"}
        assert "distance" in info["reward_terms"]
    # reset in the same call: the new episode starts at t = 0
    assert (venv.core.t == 0).all()
    assert not np.allclose(obs2, infos[0]["terminal_observation"][None])


# ---------------------------------------------------------------------------- recipe
def test_smoke_train_save_reload_identical_actions(tmp_path: Path) -> None:
    from formation_env.baselines.specs import load_policy_spec
    from formation_env.baselines.tasks import make_env, resolve_task

    res = train(tiny_args(tmp_path, eval_freq=320, eval_episodes=2, checkpoint_freq=320))
    assert res.final_path.is_file() and res.best_path is not None
    assert (res.run_dir / "checkpoints" / "last.zip").is_file()
    assert res.num_timesteps >= 640
    env = make_env(resolve_task("ellipse5")[1])
    obs, _ = env.reset(seed=11)
    policy = load_policy_spec(f"ppo:{res.final_path}", env)
    policy.reset(seed=11)
    got = policy.act(obs)
    assert set(got) == set(env.possible_agents)
    # the in-memory model on VecNormalize-normalised observations gives the same actions
    from formation_env.training.policy import augment_obs

    stacked = np.stack([obs[a] for a in env.possible_agents])
    norm = res.model.get_env().normalize_obs(augment_obs(stacked))
    want, _ = res.model.policy.predict(norm, deterministic=True)
    np.testing.assert_allclose(
        np.stack([got[a] for a in env.possible_agents]), np.clip(want, -1, 1), rtol=1e-5, atol=1e-6
    )
    # and the batched form (B, N, D) agrees with the dict form
    batched = policy.act_batch(stacked[None])
    np.testing.assert_array_equal(batched[0], np.stack([got[a] for a in env.possible_agents]))


def test_same_seed_same_parameters(tmp_path: Path) -> None:
    a = train(tiny_args(tmp_path / "a"))
    b = train(tiny_args(tmp_path / "b"))
    pa, pb = _params(a.model), _params(b.model)
    assert pa.keys() == pb.keys()
    for k in pa:
        np.testing.assert_array_equal(pa[k], pb[k])
    c = train(tiny_args(tmp_path / "c", seed=4))
    assert any(not np.array_equal(pa[k], v) for k, v in _params(c.model).items())


def test_resume_continues_where_it_stopped(tmp_path: Path) -> None:
    from formation_env.training.policy import read_extras

    first = train(tiny_args(tmp_path, total_timesteps=320, checkpoint_freq=320))
    ckpt = first.run_dir / "checkpoints" / "last.zip"
    saved = read_extras(ckpt)
    assert saved["num_timesteps"] == 320
    before = _params(first.model)
    second = train(tiny_args(tmp_path, total_timesteps=640, checkpoint_freq=320, resume=str(ckpt)))
    assert second.run_dir == first.run_dir
    assert second.num_timesteps == 640
    after = _params(second.model)
    assert any(not np.array_equal(before[k], after[k]) for k in before)
    # VecNormalize statistics continued from the checkpoint's count
    count = second.model.get_env().obs_rms.count
    assert count > saved["vecnormalize"]["obs_rms"]["count"]


def test_cli_train(tmp_path: Path) -> None:
    from formation_env.cli import main

    rc = main(
        [
            "train",
            "--task",
            "ellipse5",
            "--timesteps",
            "320",
            "--seed",
            "1",
            "--out",
            str(tmp_path),
            "--run-name",
            "cli",
            "--num-swarms",
            "4",
            "--n-steps",
            "16",
            "--batch-size",
            "160",
            "--train-max-cycles",
            "24",
            "--eval-freq",
            "0",
            "--checkpoint-freq",
            "0",
            "--progress-bar",
            "false",
            "--tensorboard",
            "false",
            "--net-arch",
            "32",
            "32",
        ]
    )
    assert rc == 0
    assert (tmp_path / "cli" / "final.zip").is_file()


# ---------------------------------------------------------------------------- SuperSuit
def test_supersuit_route_trains_with_fixes() -> None:
    pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    import formation_env
    from formation_env.training.supersuit_compat import make_supersuit_vec_env

    env = formation_env.parallel_env(shape="ellipse", n_robots=3, max_cycles=10)
    env.reset(seed=0)  # a user's sanity check: every cloned copy now shares this Generator
    venv = make_supersuit_vec_env(env, num_copies=2)
    assert venv.num_envs == 6
    obs = venv.reset()
    assert not np.allclose(obs[:3], obs[3:])  # copies differ even without a seed
    dones = np.zeros(6, dtype=bool)
    for _ in range(10):
        obs, rew, dones, infos = venv.step(np.zeros((6, 2), dtype=np.float32))
    assert dones.all()
    assert all(i.get("TimeLimit.truncated") for i in infos)
    assert all("terminal_observation" in i for i in infos)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=16,
        batch_size=48,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [16]},
    )
    model.learn(96)  # PPO(seed=...) no longer crashes, and it trains
    assert model.num_timesteps >= 96
    s0 = make_supersuit_vec_env(formation_env.parallel_env(shape="ellipse", n_robots=3), 2, seed=5)
    s1 = make_supersuit_vec_env(formation_env.parallel_env(shape="ellipse", n_robots=3), 2, seed=5)
    np.testing.assert_array_equal(s0.reset(), s1.reset())


def test_proximity_term_of_a_close_pair() -> None:
    """Robots 0.04 apart each pay 1 − 0.04/0.06 (the env's ``proximity`` term, which the
    adapter passes through); robots far from everyone pay nothing."""
    kw = {
        "shape": "ellipse",
        "n_robots": 4,
        "max_cycles": 6,
        "spawn_positions": ((0.0, 0.0), (0.04, 0.0), (1.0, 1.0), (-1.0, -1.0)),
        "reward_weights": {"proximity": 1.0, "distance": 0.0, "spring": 0.0},
    }
    venv = FormationSB3VecEnv(num_swarms=1, seed=0, **kw)
    venv.reset()
    np.testing.assert_allclose(venv.core.terms["proximity"][0], [-1 / 3, -1 / 3, 0.0, 0.0])
    np.testing.assert_allclose(venv.core.reward[0], [-1 / 3, -1 / 3, 0.0, 0.0])
    with pytest.raises(TypeError):
        FormationSB3VecEnv(num_swarms=1, shaping={"proximity": 1.0}, **kw)


# ---------------------------------------------------------------------------- shipped
@pytest.mark.parametrize(
    ("name", "task"), [("ellipse5", "ellipse5"), ("star6", "star6"), ("random5", "ellipse5")]
)
def test_shipped_checkpoint_loads_and_acts(name: str, task: str) -> None:
    path = _ROOT / "training" / "checkpoints" / f"{name}.zip"
    if not path.is_file():
        pytest.skip(f"{path.name} not trained yet")
    from formation_env.baselines.specs import load_policy_spec
    from formation_env.baselines.tasks import make_env, resolve_task
    from formation_env.training.policy import read_extras

    assert path.stat().st_size < 600_000
    assert read_extras(path)["vecnormalize"]["norm_obs"] is True
    env = make_env(resolve_task(task)[1])
    obs, _ = env.reset(seed=0)
    policy = load_policy_spec(f"ppo:training/checkpoints/{name}.zip", env)
    act = policy.act(obs)
    assert all(np.all(np.abs(a) <= 1) for a in act.values())


def test_smoke_train_on_a_v1_formation_task(tmp_path: Path) -> None:
    """PPO trains on a v1 task (ring observations, the spacing reward, its success) and the
    checkpoint acts in the v1 env."""
    from formation_env.baselines.evaluate import evaluate

    args = tiny_args(tmp_path, task="Star6Chain-v1", batch_size=192, eval_freq=320, eval_episodes=2)
    res = train(args)
    assert res.final_path.is_file() and res.num_timesteps >= 640
    out = evaluate(f"ppo:{res.final_path}", "star6chain_v1", episodes=1, max_cycles=20)
    assert out.episodes[0]["spacing_error"] is None or out.episodes[0]["spacing_error"] >= 0
    assert out.episodes[0]["final_spacing_error"] >= 0.0

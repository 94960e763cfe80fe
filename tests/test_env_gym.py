"""The Gymnasium ids, the centralised env and the native vector env."""

from __future__ import annotations

import os
import pickle
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from formation_env.core import OBS_DIM
from formation_env.envs.gym_env import FormationEnv
from formation_env.envs.vector_env import FormationVectorEnv
from formation_env.registration import GYM_IDS, PRESETS, register_envs

register_envs()  # idempotent; ``import formation_env`` does the same


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_check_env_without_warnings(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        check_env(env.unwrapped)
        check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)
        env.close()
    assert [str(w.message) for w in caught if _OUT_OF_DATE not in str(w.message)] == []


#: Gymnasium's deprecation of an id with a newer version (the v0 and v1 tasks beside v2)
_OUT_OF_DATE = "is out of date. You should consider upgrading to version `v2`"


@pytest.mark.parametrize(
    "env_id", [i for i in GYM_IDS if i[-3:] in ("-v0", "-v1") and i[:-1] + "2" in GYM_IDS]
)
def test_older_ids_with_a_v2_warn_as_gymnasium_does(env_id):
    with pytest.warns(DeprecationWarning, match="upgrading to version `v2`"):
        gym.make(env_id)


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_stable_baselines3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(env_id), warn=True)
    assert [str(w.message) for w in caught if _OUT_OF_DATE not in str(w.message)] == []


def test_presets():
    single = gym.make("formation_env/SingleRobot-v0").unwrapped
    assert single.config.n_robots == 1 and single.config.dynamics == "unicycle"
    single.reset(seed=0)
    np.testing.assert_array_equal(single.core.pose[0, 0, :2], [2.5, -2.0])
    assert single.shape.n_harmonics == 7 and single.shape.degree == 14
    ell = gym.make("formation_env/Ellipse5-v0").unwrapped
    assert ell.config.n_robots == 5 and ell.shape.degree == 2
    star = gym.make("formation_env/Star6-v0").unwrapped
    assert star.config.n_robots == 6 and star.shape.degree == 14
    assert star.observation_space.shape == (6 * OBS_DIM,) and star.action_space.shape == (12,)
    # every keyword passes through
    e = gym.make("formation_env/Formation-v0", n_robots=3, dynamics="point", max_cycles=5).unwrapped
    assert e.config.n_robots == 3 and e.config.dynamics == "point"
    with pytest.raises(ValueError, match="valid arguments"):
        gym.make("formation_env/Formation-v0", bogus=1)


def test_types_mean_reward_and_truncation():
    env = gym.make("formation_env/Formation-v0", n_robots=4, max_cycles=3)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4 * OBS_DIM,)
    a = env.action_space.sample()
    obs, r, term, trunc, info = env.step(a)
    assert type(r) is float and type(term) is bool and type(trunc) is bool
    assert type(info["in_formation"]) is bool and type(info["distance_to_curve"]) is float
    core = env.unwrapped.core
    assert r == pytest.approx(float(core.reward.mean()))
    step = env.step(a)
    assert step[2] is False and step[3] is False  # never terminates
    assert env.step(a)[3] is True
    with pytest.raises(gym.error.ResetNeeded):
        env.step(a)  # until reset, as the multi-agent env


def test_gym_bad_actions_and_reset_needed():
    env = FormationEnv(n_robots=2)
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(4))
    env.reset(seed=0)
    for bad, match in [
        (np.zeros(3), r"shape \(4,\)"),
        (np.array([0, 0, np.nan, 0]), "NaN or inf"),
        (np.array([0, np.inf, 0, 0]), "NaN or inf"),
        (["a", 0, 0, 0], "not numeric"),
    ]:
        with pytest.raises(ValueError, match=match):
            env.step(bad)


def test_gym_env_is_the_multi_agent_env_concatenated():
    from formation_env.envs.pettingzoo_env import parallel_env

    g = FormationEnv(n_robots=5, max_cycles=20)
    p = parallel_env(n_robots=5, max_cycles=20)
    og, _ = g.reset(seed=4)
    op, _ = p.reset(seed=4)
    np.testing.assert_array_equal(og, np.concatenate([op[a] for a in p.possible_agents]))
    rng = np.random.default_rng(0)
    while p.agents:
        a = rng.uniform(-1, 1, (5, 2)).astype(np.float32)
        og, rg, _, tg, _ = g.step(a.reshape(-1))
        op, rp, _, tp, _ = p.step(dict(zip(p.possible_agents, a)))
        np.testing.assert_array_equal(og, np.concatenate([op[k] for k in p.possible_agents]))
        assert rg == pytest.approx(np.mean(list(rp.values())))
        assert tg == all(tp.values())


@pytest.mark.parametrize(
    "dumps, loads", [(pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)]
)
def test_gym_pickle_round_trip(dumps, loads):
    env = gym.make("formation_env/Star6-v0")
    env.reset(seed=1)
    env.step(env.action_space.sample())
    clone = loads(dumps(env))
    a = np.random.default_rng(0).uniform(-1, 1, (20, 12))
    for k in range(20):
        o1, r1, *_ = env.step(a[k])
        o2, r2, *_ = clone.step(a[k])
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


# ---------------------------------------------------------------- vector env
def test_make_vec_returns_the_native_vector_env():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        venv = gym.make_vec(
            "formation_env/Star6-v0", num_envs=3, vectorization_mode="vector_entry_point"
        )
    assert [str(w.message) for w in caught if _OUT_OF_DATE not in str(w.message)] == []
    assert isinstance(venv.unwrapped, FormationVectorEnv)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert venv.num_envs == 3 and venv.unwrapped.config.n_robots == 6
    assert venv.single_observation_space.shape == (6 * OBS_DIM,)
    assert venv.observation_space.shape == (3, 6 * OBS_DIM)
    assert venv.action_space.shape == (3, 12)
    obs, infos = venv.reset(seed=0)
    assert obs.shape == (3, 6 * OBS_DIM) and venv.observation_space.contains(obs)
    obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
    assert rew.shape == (3,) and rew.dtype == np.float64
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert infos["reward_terms"]["distance"].shape == (3,) and infos["_distance_to_curve"].all()
    venv2 = gym.make_vec(
        "formation_env/Formation-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        n_robots=2,
    )
    assert venv2.unwrapped.config.n_robots == 2


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_vector_equals_single_envs(dynamics):
    """The batched env equals B single envs with seeds seed+i and the same actions,
    across the autoreset (SAME_STEP)."""
    B, T = 4, 25
    kw = {"n_robots": 6, "dynamics": dynamics, "max_cycles": 10}
    venv = gym.make_vec(
        "formation_env/Formation-v0", num_envs=B, vectorization_mode="vector_entry_point", **kw
    )
    singles = [gym.make("formation_env/Formation-v0", **kw) for _ in range(B)]
    vobs, _ = venv.reset(seed=100)
    for i, s in enumerate(singles):
        o, _ = s.reset(seed=100 + i)
        np.testing.assert_array_equal(vobs[i], o)
    rng = np.random.default_rng(0)
    n_resets = 0
    for _ in range(T):
        a = rng.uniform(-1.2, 1.2, (B, 12))
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(a)
        for i, s in enumerate(singles):
            o, r, te, tr, info = s.step(a[i])
            assert vrew[i] == r and vterm[i] == te and vtrunc[i] == tr
            step_info = vinfo["final_info"] if tr else vinfo  # SAME_STEP: infos are post-reset
            assert step_info["spring_error"][i] == info["spring_error"]
            assert step_info["reward_terms"]["distance"][i] == info["reward_terms"]["distance"]
            if tr:
                np.testing.assert_array_equal(vinfo["final_obs"][i], o)
                assert vinfo["_final_obs"][i]
                o, _ = s.reset()
                n_resets += 1
            np.testing.assert_array_equal(vobs[i], o)
    assert n_resets == 2 * B


def test_vector_seeding_and_reset_mask():
    venv = FormationVectorEnv(num_envs=3, n_robots=4)
    o1, _ = venv.reset(seed=[5, 6, 7])
    o2, _ = FormationVectorEnv(num_envs=3, n_robots=4).reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o1[0], o1[1])
    venv.step(np.zeros((3, 8)))
    before = venv.core.pose.copy()
    venv.reset(options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(venv.core.pose[[0, 2]], before[[0, 2]])
    assert venv.core.t.tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0, 1])})
    with pytest.raises(ValueError, match="3 seeds"):
        venv.reset(seed=[1, 2])


def test_vector_bad_input():
    with pytest.raises(ValueError, match="num_envs"):
        FormationVectorEnv(num_envs=0)
    venv = FormationVectorEnv(num_envs=2, n_robots=3)
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((2, 6)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 6\)"):
        venv.step(np.zeros((2, 5)))
    bad = np.zeros((2, 6))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\].*NaN"):
        venv.step(bad)
    with pytest.raises(ValueError, match="render_mode"):
        FormationVectorEnv(num_envs=2, render_mode="human")


def test_vector_rgb_array():
    venv = FormationVectorEnv(num_envs=2, n_robots=3, render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.zeros((2, 6)))
    (frame,) = venv.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
    venv.close()


def test_registered_kwargs_are_the_tasks():
    """Each id is registered as its task by name, and builds the preset's config."""
    from formation_env.config import TaskConfig
    from formation_env.task.registry import TASKS

    by_id = {t.full_id: t for t in TASKS.values() if t.full_id}
    for env_id in GYM_IDS:
        spec = gym.spec(env_id)
        assert spec.kwargs == {"task": by_id[env_id].name}
        assert spec.vector_entry_point is not None
    for env_id in ("formation_env/Star6-v2", "formation_env/Switch-v1"):
        task = TaskConfig.from_kwargs(task=gym.spec(env_id).kwargs["task"])
        assert task == TaskConfig.from_kwargs(**PRESETS[env_id])

"""The PettingZoo ParallelEnv and its AEC version."""

from __future__ import annotations

import os
import pickle
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import cloudpickle
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec

import formation_env.formation_v0 as formation_v0
from formation_env.config import RewardWeights, TaskConfig
from formation_env.core import OBS_DIM
from formation_env.envs.pettingzoo_env import FormationParallelEnv, env, parallel_env
from formation_env.rewards import TERM_INFO_KEYS, TERM_NAMES, terms_from_info

GRID = [
    {"n_robots": 1, "dynamics": "unicycle", "shape": "star"},
    {"n_robots": 1, "dynamics": "point", "shape": "circle"},
    {"n_robots": 2, "dynamics": "point", "shape": "ellipse"},
    {"n_robots": 2, "dynamics": "unicycle", "shape": "heart"},
    {"n_robots": 6, "dynamics": "unicycle", "shape": "star"},
    {"n_robots": 6, "dynamics": "point", "shape": "quadrangle"},
    {"n_robots": 50, "dynamics": "unicycle", "shape": "blob", "spawn": ((-2, -2), (2, 2))},
    {"n_robots": 50, "dynamics": "point", "shape": "rounded_rectangle"},
    {"n_robots": 1, "dynamics": "unicycle", "shape": "star", "spacing": "even"},
    {"n_robots": 2, "dynamics": "point", "shape": "ellipse", "spacing": "fixed"},
    {"n_robots": 6, "dynamics": "unicycle", "shape": "star", "spacing": "even"},
    {"n_robots": 6, "dynamics": "point", "shape": "heart", "spacing": "fixed"},
    {"n_robots": 24, "dynamics": "unicycle", "shape": "star", "spacing": "even"},
    {"n_robots": 6, "dynamics": "unicycle", "shape": "star", "spacing": "even",
     "safety_filter": "barrier"},
    {"n_robots": 50, "dynamics": "point", "shape": "blob", "safety_filter": "barrier"},
]  # fmt: skip

#: the infos besides the reward terms
INFO_EXTRA = ("distance_to_curve", "spring_error", "in_formation", "formed", "formed_seconds",
              "success", "min_pair_distance")  # fmt: skip


def _ids(k: dict) -> str:
    safety = f"-{k['safety_filter']}" if "safety_filter" in k else ""
    return f"N{k['n_robots']}-{k['dynamics']}-{k['shape']}-{k.get('spacing', 'v0')}{safety}"


def _random_actions(env: FormationParallelEnv, rng: np.random.Generator) -> dict:
    return {a: rng.uniform(-1.5, 1.5, 2).astype(np.float32) for a in env.agents}


@pytest.mark.parametrize("kwargs", GRID, ids=_ids)
def test_parallel_api(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the checker resets with options={"options": 1} on purpose; the env warns of it
        warnings.filterwarnings("ignore", message=r"unknown reset option")
        parallel_api_test(parallel_env(**kwargs), num_cycles=40)


@pytest.mark.parametrize("kwargs", GRID, ids=_ids)
def test_aec_api(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the checker resets with options={"options": 1} on purpose; the env warns of it
        warnings.filterwarnings("ignore", message=r"unknown reset option")
        api_test(parallel_to_aec(parallel_env(**kwargs)), num_cycles=20)


def test_pettingzoo_seed_tests():
    parallel_seed_test(lambda: parallel_env(n_robots=6), num_cycles=30)
    seed_test(lambda: env(n_robots=3), num_cycles=30)


def test_module_conventions_and_registry():
    import pettingzoo

    from formation_env.registration import PETTINGZOO_ID, register_envs

    assert isinstance(formation_v0.parallel_env(), FormationParallelEnv)
    aec = formation_v0.env(n_robots=3)
    assert aec.possible_agents == ["robot_0", "robot_1", "robot_2"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # idempotent: no "overriding" warning
        register_envs()
        register_envs()
    par = pettingzoo.make("parallel", "formation_env/formation_v0", n_robots=4)
    assert isinstance(par, FormationParallelEnv) and par.max_num_agents == 4
    aec2 = pettingzoo.make("aec", PETTINGZOO_ID, n_robots=2)
    assert aec2.possible_agents == ["robot_0", "robot_1"]


def _rollout(e: FormationParallelEnv, seed: int, n_episodes: int, action_seed: int = 0):
    """Every return of ``n_episodes`` whole episodes."""
    rng = np.random.default_rng(action_seed)
    trace = []
    for ep in range(n_episodes):
        obs, infos = e.reset(seed=seed if ep == 0 else None)
        trace.append((obs, infos))
        while e.agents:
            out = e.step(_random_actions(e, rng))
            trace.append(out)
    return trace


def _assert_same(t1, t2):
    assert len(t1) == len(t2)
    for a, b in zip(t1, t2):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert x.keys() == y.keys()
            for k in x:
                if isinstance(x[k], np.ndarray):
                    np.testing.assert_array_equal(x[k], y[k])
                else:
                    assert x[k] == y[k]


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_whole_episode_determinism(dynamics):
    """Exact equality over whole episodes and across the reset (parallel_seed_test checks
    only one step, see its ``any(dict)`` bug)."""
    kw = {"n_robots": 6, "dynamics": dynamics, "max_cycles": 60}
    t1 = _rollout(parallel_env(**kw), seed=123, n_episodes=2)
    t2 = _rollout(parallel_env(**kw), seed=123, n_episodes=2)
    _assert_same(t1, t2)
    assert len(t1) == 2 * 61


def test_different_seeds_give_different_starts():
    e = parallel_env(n_robots=6)
    starts = []
    for seed in range(5):
        e.reset(seed=seed)
        starts.append(e.core.pose.copy())
    for i in range(5):
        for j in range(i):
            assert not np.array_equal(starts[i], starts[j])
    e.reset(seed=3)
    np.testing.assert_array_equal(e.core.pose, starts[3])


def test_returns_have_the_promised_types_and_fresh_arrays():
    e = parallel_env(n_robots=6, max_cycles=3)
    obs0, infos = e.reset(seed=0)
    keep = {a: o.copy() for a, o in obs0.items()}
    rng = np.random.default_rng(0)
    obs, rew, term, trunc, infos = e.step(_random_actions(e, rng))
    for a in e.possible_agents:
        assert obs[a].dtype == np.float32 and obs[a].shape == (OBS_DIM,)
        assert e.observation_space(a).contains(obs[a])
        assert type(rew[a]) is float
        assert type(term[a]) is bool and type(trunc[a]) is bool
        assert not np.shares_memory(obs[a], obs0[a])
        info = infos[a]
        assert set(info) == {*(f"reward_{k}" for k in TERM_NAMES), *INFO_EXTRA}
        assert all(type(info[f"reward_{k}"]) is float for k in TERM_NAMES)
        assert type(info["distance_to_curve"]) is float
        assert type(info["spring_error"]) is float
        assert type(info["in_formation"]) is bool
        w = e.config.rewards.as_dict()
        terms = terms_from_info(info)
        assert rew[a] == pytest.approx(sum(w[k] * terms[k] for k in TERM_NAMES))
    for a in e.possible_agents:  # the earlier observation was not modified in place
        np.testing.assert_array_equal(obs0[a], keep[a])
    e.step(_random_actions(e, rng))
    *_, trunc, _ = e.step(_random_actions(e, rng))
    assert all(trunc.values()) and e.agents == []


def test_infos_are_flat_numbers_one_key_per_reward_term():
    """Every info value is a plain number (TorchRL and BenchMARL refuse nested dicts)."""
    e = parallel_env(n_robots=3, max_cycles=4)
    _, reset_infos = e.reset(seed=1)
    *_, step_infos = e.step({a: np.array([0.5, -0.2]) for a in e.agents})
    assert TERM_INFO_KEYS == tuple(f"reward_{k}" for k in TERM_NAMES)
    for infos in (reset_infos, step_infos):
        for info in infos.values():
            assert all(type(v) in (float, bool) for v in info.values()), info
            assert list(terms_from_info(info)) == list(TERM_NAMES)
    core = e.core  # the flat values are the core's per-robot terms
    for i, a in enumerate(e.possible_agents):
        for k in TERM_NAMES:
            assert step_infos[a][f"reward_{k}"] == core.terms[k][0, i]


def test_public_spec_state_and_spaces():
    from formation_env.shapes import Shape

    e = parallel_env(n_robots=4, shape="ellipse")
    assert isinstance(e.config, TaskConfig) and e.config.n_robots == 4
    assert isinstance(e.shape, Shape) and e.shape.degree == 2  # a fixed shape is known at once
    e.reset(seed=0)
    assert isinstance(e.shape, Shape) and e.shape.degree == 2
    with pytest.raises(ResetNeeded):  # a sampled shape only exists after reset()
        _ = parallel_env(shape_sampler=lambda rng: e.shape).shape
    s = e.state()
    assert s.shape == e.state_space.shape == (4 * OBS_DIM + 1,)
    assert e.state_space.contains(s)
    assert e.observation_space("robot_0") is e.observation_space("robot_0")
    assert e.action_space("robot_1") is not e.action_space("robot_0")
    with pytest.raises(ValueError, match="unknown agent"):
        e.action_space("robot_9")
    e.max_cycles = 7
    assert e.config.max_cycles == 7


def test_shape_object_and_sampler():
    from formation_env.shapes import get_shape, random_shape

    circ = get_shape("circle")
    e = parallel_env(shape=circ, n_robots=3)
    e.reset(seed=0)
    assert e.shape is circ

    e2 = parallel_env(shape_sampler=lambda rng: random_shape(rng, n_harmonics=3), n_robots=3)
    e2.reset(seed=0)
    s0 = e2.shape
    e2.reset()
    assert e2.shape is not s0
    e3 = parallel_env(shape_sampler=lambda rng: random_shape(rng, n_harmonics=3), n_robots=3)
    e3.reset(seed=0)
    np.testing.assert_array_equal(e3.shape.coeffs, s0.coeffs)


def test_reward_weights_switch_terms():
    e = parallel_env(n_robots=3, reward_weights=RewardWeights(distance=0, spring=0, effort=1.0))
    e.reset(seed=0)
    _, rew, _, _, infos = e.step({a: np.array([1.0, 0.0]) for a in e.agents})
    for a in e.agents:
        assert rew[a] == pytest.approx(-0.5)
        assert infos[a]["reward_distance"] < 0  # still reported


# ---------------------------------------------------------------- bad input
def test_unknown_kwarg_and_render_mode():
    with pytest.raises(ValueError, match="valid arguments"):
        parallel_env(n_robot=3)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ansi")


def test_step_before_reset_and_after_end_raise():
    e = parallel_env(n_robots=2, max_cycles=1)
    with pytest.raises(ResetNeeded, match="reset"):
        e.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2)})
    e.reset(seed=0)
    e.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2)})
    with pytest.raises(ResetNeeded):
        e.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2)})


@pytest.mark.parametrize(
    "actions, match",
    [
        ({"robot_0": [np.nan, 0.0], "robot_1": [0, 0], "robot_2": [0, 0]}, r"robot_0.*NaN or inf"),
        ({"robot_0": [0, 0], "robot_1": [np.inf, 0], "robot_2": [0, 0]}, r"robot_1.*NaN or inf"),
        ({"robot_0": [0, 0], "robot_1": [0, 0], "robot_2": [0, -np.inf]}, r"robot_2.*NaN or inf"),
        ({"robot_0": [0, 0, 0], "robot_1": [0, 0], "robot_2": [0, 0]}, r"robot_0.*shape \(2,\)"),
        ({"robot_0": 0.5, "robot_1": [0, 0], "robot_2": [0, 0]}, r"robot_0.*shape"),
        ({"robot_0": [[0, 0]], "robot_1": [0, 0], "robot_2": [0, 0]}, r"robot_0.*shape"),
        ({"robot_0": ["a", "b"], "robot_1": [0, 0], "robot_2": [0, 0]}, r"robot_0.*not numeric"),
        ({"robot_0": [0, 0], "robot_1": [0, 0]}, r"missing.*robot_2"),
        (
            {"robot_0": [0, 0], "robot_1": [0, 0], "robot_2": [0, 0], "robot_7": [0, 0]},
            r"unknown.*robot_7",
        ),
        ([[0, 0], [0, 0], [0, 0]], r"dict"),
    ],
)
def test_bad_actions_raise_value_error(actions, match):
    e = parallel_env(n_robots=3)
    e.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        e.step(actions)


def test_out_of_range_actions_are_clipped():
    e1, e2 = parallel_env(n_robots=3), parallel_env(n_robots=3)
    e1.reset(seed=0)
    e2.reset(seed=0)
    o1, *_ = e1.step({a: np.array([7.0, -9.0]) for a in e1.agents})
    o2, *_ = e2.step({a: np.array([1.0, -1.0]) for a in e2.agents})
    for a in o1:
        np.testing.assert_array_equal(o1[a], o2[a])


# ---------------------------------------------------------------- pickling
@pytest.mark.parametrize(
    "dumps, loads", [(pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)]
)
def test_pickle_round_trip_replays_identically(dumps, loads):
    e = parallel_env(n_robots=5, max_cycles=40, shape_sampler=None)
    e.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(10):
        e.step(_random_actions(e, rng))
    clone = loads(dumps(e))
    rng_a = np.random.default_rng(99)
    rng_b = np.random.default_rng(99)
    t1 = [e.step(_random_actions(e, rng_a)) for _ in range(30)]
    t2 = [clone.step(_random_actions(clone, rng_b)) for _ in range(30)]
    _assert_same(t1, t2)
    _assert_same([e.reset()], [clone.reset()])  # the Generator travelled too


def test_cloudpickle_with_a_lambda_sampler():
    from formation_env.shapes import get_shape

    e = parallel_env(
        n_robots=2, shape_sampler=lambda rng: get_shape("circle", radius=float(rng.uniform(0.5, 1)))
    )
    e.reset(seed=0)
    clone = cloudpickle.loads(cloudpickle.dumps(e))
    _assert_same([e.reset()], [clone.reset()])


@pytest.mark.parametrize("kind", ["parallel", "aec"])
def test_the_registry_honours_a_callers_max_cycles(kind):
    """``pettingzoo.make(id, max_cycles=M)`` gives M-step episodes, and the preset's own
    length without it (the preset's length used to win silently over the caller's)."""
    from pettingzoo.env_registry.registration import make

    assert make(kind, "formation_env/Star6-v1", max_cycles=20).unwrapped.max_cycles == 20
    assert make(kind, "formation_env/Star6-v1").unwrapped.max_cycles == 1200
    env = make("parallel", "formation_env/Star6-v1", max_cycles=3)
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, trunc, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all(trunc.values())

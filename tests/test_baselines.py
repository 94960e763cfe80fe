"""The reference policies through the env API: analytic (paper / robust), random, zero."""

from __future__ import annotations

import numpy as np
import pytest

from formation_env import metrics
from formation_env.baselines import (
    AnalyticPolicy,
    Policy,
    RandomPolicy,
    ZeroPolicy,
    controller_params_for,
    decode_observations,
    load_policy_spec,
    make_env,
    resolve_task,
)
from formation_env.baselines.policies import BatchPolicy, policy_rng
from formation_env.baselines.specs import split_policy_specs
from formation_env.baselines.tasks import TASKS, get_task
from formation_env.config import TaskConfig
from formation_env.control import ControllerParams
from formation_env.neighbors import two_nearest
from formation_env.registration import PRESETS


def _env(task="ellipse5", **kw):
    return make_env(resolve_task(task, **kw)[1])


def _run(env, policy, seed, steps=None):
    """Roll one episode; returns final positions (N, 2)."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    t = 0
    while env.agents and (steps is None or t < steps):
        act = policy.act(obs)
        for a in act.values():
            assert a.shape == (2,) and a.dtype == np.float32
            assert np.all(np.abs(a) <= 1.0)
        obs, *_ = env.step(act)
        t += 1
    return env.core.pose[0, :, :2].copy()


def test_tasks_match_the_gymnasium_presets():
    assert dict(get_task("star6").env_kwargs) == PRESETS["formation_env/Star6-v0"]
    assert dict(get_task("ellipse5").env_kwargs) == PRESETS["formation_env/Ellipse5-v0"]
    assert get_task("single").env_kwargs["spawn_positions"] == ((2.5, -2.0),)
    assert get_task("star6_point").env_kwargs["dynamics"] == "point"
    for t in TASKS.values():
        TaskConfig.from_kwargs(**t.env_kwargs)  # every task is a valid env
    with pytest.raises(ValueError, match="unknown task 'nope'.*ellipse5.*star6"):
        get_task("nope")
    label, kw = resolve_task("single", n_robots=3, shape=None)
    assert (
        "spawn_positions" not in kw
        and kw["n_robots"] == 3
        and label == "SingleRobot-v0[n_robots=3]"
    )


def test_decode_observations_recovers_the_simulator_state():
    env = _env("star6")
    obs, _ = env.reset(seed=4)
    arr = np.stack([obs[a] for a in env.possible_agents])[None]
    own, rel, mask = decode_observations(arr, env.shape.center, "unicycle")
    pose = env.core.pose
    np.testing.assert_allclose(own[..., :2], pose[..., :2], atol=1e-6)
    np.testing.assert_allclose(np.cos(own[..., 2] - pose[..., 2]), 1.0, atol=1e-10)
    nb = two_nearest(pose[..., :2], env.config.sensing_radius)
    np.testing.assert_array_equal(mask, nb.mask)
    np.testing.assert_allclose(rel, nb.rel, atol=1e-6)


def test_params_are_derived_from_the_env_config():
    cfg = TaskConfig.from_kwargs(
        shape="ellipse", n_robots=4, d_des=0.2, sensing_radius=0.35, v_max=2.0
    )
    p = controller_params_for(cfg, "robust")
    assert p.phase1_law == "robust" and p.d_des == 0.2 and p.v_max == 2.0
    assert p.sensing_factor * p.d_des == pytest.approx(0.35)  # the cut-off fits the sensor
    assert p.ref_v_max == pytest.approx(ControllerParams().ref_v_max * 2.0)
    # defaults: identical to the controller's own defaults (what paper.py simulates)
    assert controller_params_for(TaskConfig()) == ControllerParams()
    with pytest.raises(ValueError, match="unknown mode"):
        controller_params_for(cfg, "magic")
    with pytest.raises(ValueError, match="unknown ControllerParams field"):
        controller_params_for(cfg, "paper", lam_typo=1.0)


@pytest.mark.parametrize("n", [1, 2])
def test_analytic_policy_small_swarms(n):
    """N = 1 has no neighbour, N = 2 one: the policy still acts and reaches the curve."""
    task = "single" if n == 1 else "ellipse5"
    env = _env(task, n_robots=n, max_cycles=300)
    pol = AnalyticPolicy(env, mode="paper")
    assert isinstance(pol, Policy) and isinstance(pol, BatchPolicy)
    obs, _ = env.reset(seed=1)
    start = metrics.distance_to_curve(env.shape, env.core.pose[..., :2]).max()
    final = metrics.distance_to_curve(env.shape, _run(env, pol, seed=1)[None]).max()
    assert final < 0.05 < start


@pytest.mark.parametrize("n", [1, 2])
def test_floor_policies_small_swarms(n):
    env = _env("single" if n == 1 else "ellipse5", n_robots=n, max_cycles=5)
    for pol in (RandomPolicy(env, seed=0), ZeroPolicy(env)):
        _run(env, pol, seed=0)
    obs, _ = env.reset(seed=0)
    z = ZeroPolicy(env).act(obs)
    assert set(z) == set(env.possible_agents) and all(np.all(a == 0) for a in z.values())


def test_state_resets_each_episode():
    env = _env("ellipse5", max_cycles=30)
    pol = AnalyticPolicy(env, mode="robust")
    _run(env, pol, seed=0)
    assert pol.state is not None and pol.state.step == 30
    obs, _ = env.reset(seed=1)
    pol.reset()
    assert pol.state is None
    pol.act(obs)
    st = pol.state
    assert st.step == 1 and not st.in_phase2.any()
    # the virtual particles start at the new robots (one step of motion at most)
    gap = np.linalg.norm(st.filt_pos - env.core.pose[..., :2], axis=-1)
    assert gap.max() < 1e-6


def test_same_policy_drives_the_centralised_gym_view():
    import gymnasium

    from formation_env.registration import register_envs

    register_envs()
    genv = gymnasium.make("formation_env/Ellipse5-v0", max_cycles=40)
    penv = _env("ellipse5", max_cycles=40)
    gpol, ppol = AnalyticPolicy(genv), AnalyticPolicy(penv)
    gobs, _ = genv.reset(seed=3)
    pobs, _ = penv.reset(seed=3)
    gpol.reset()
    ppol.reset()
    for _ in range(40):
        ga = gpol.act(gobs)
        pa = ppol.act(pobs)
        assert ga.shape == (10,)
        np.testing.assert_array_equal(ga, np.concatenate([pa[a] for a in penv.possible_agents]))
        gobs, *_ = genv.step(ga)
        pobs, *_ = penv.step(pa)
    genv.close()
    # the native vector env: (B, N·obs_dim) -> (B, 2N), sub-env 1 = a single env seeded 3 + 1
    venv = gymnasium.make_vec(
        "formation_env/Ellipse5-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        max_cycles=40,
    )
    vpol = AnalyticPolicy(venv)
    vobs, _ = venv.reset(seed=3)
    pobs, _ = penv.reset(seed=4)
    vpol.reset()
    ppol.reset()
    for _ in range(5):
        va = vpol.act(vobs)
        pa = ppol.act(pobs)
        assert va.shape == (2, 10)
        np.testing.assert_array_equal(va[1], np.concatenate([pa[a] for a in penv.possible_agents]))
        vobs, *_ = venv.step(va)
        pobs, *_ = penv.step(pa)
    venv.close()


def test_random_policy_is_seeded_and_independent_of_the_env_stream():
    env = _env("star6")
    obs, _ = env.reset(seed=7)
    a = RandomPolicy(env, seed=7).act(obs)
    b = RandomPolicy(env, seed=7).act(obs)
    c = RandomPolicy(env, seed=8).act(obs)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not all(np.array_equal(a[k], c[k]) for k in a)
    pol = RandomPolicy(env)
    pol.reset(seed=7)
    assert all(np.array_equal(a[k], v) for k, v in pol.act(obs).items())
    # not the numbers the env drew for the spawn from the same seed
    env_draw = np.random.default_rng(np.random.SeedSequence(7)).uniform(-1, 1, 12)
    pol_draw = policy_rng(7).uniform(-1, 1, 12)
    assert not np.allclose(env_draw, pol_draw)


def test_policy_specs():
    env = _env("ellipse5")
    assert isinstance(load_policy_spec("analytic", env), AnalyticPolicy)
    assert load_policy_spec("paper", env).params.phase1_law == "paper"
    assert load_policy_spec("robust", env).params.phase1_law == "robust"
    assert isinstance(load_policy_spec("random", env), RandomPolicy)
    with pytest.raises(ValueError, match="unknown policy 'greedy'.*reference.*paper.*random"):
        load_policy_spec("greedy", env)
    with pytest.raises(ValueError, match="checkpoint path"):
        load_policy_spec("ppo:", env)
    assert split_policy_specs(["analytic,robust", "random", "robust"]) == [
        "analytic",
        "robust",
        "random",
    ]
    assert split_policy_specs("ppo:a,b.zip,random") == ["ppo:a,b.zip", "random"]


def test_ppo_hook_explains_what_is_missing(monkeypatch):
    import sys

    env = _env("ellipse5")
    monkeypatch.setitem(sys.modules, "formation_env.training.policy", None)  # as if not installed
    with pytest.raises(ImportError, match="formation_env.training.policy.PPOPolicy.*pip install"):
        load_policy_spec("ppo:model.zip", env)


def test_bad_env_and_observations_are_rejected():
    with pytest.raises(ValueError, match="formation_env environment"):
        AnalyticPolicy(object())
    env = _env("ellipse5")
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(env)
    with pytest.raises(ValueError, match="missing agent"):
        pol.act({"robot_0": obs["robot_0"]})
    with pytest.raises(ValueError, match="shape"):
        pol.act(np.zeros(7, dtype=np.float32))

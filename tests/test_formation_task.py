"""The v1 formation task: arc length, the ring, the success criterion, the registry, the
reference policy solving each v1 task, and v0 left as it was."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import parallel_api_test
from reproducibility import (
    ANALYTIC_ATOL,
    ANALYTIC_RTOL,
    LEARNED_ATOL,
    LEARNED_RTOL,
    assert_records_close,
)
from scipy.special import ellipeinc

import formation_env
from formation_env.baselines import AnalyticPolicy
from formation_env.baselines.evaluate import evaluate
from formation_env.config import TaskConfig
from formation_env.core import FormationCore
from formation_env.core.layout import OBS_DIM, OBS_INDEX, obs_dim
from formation_env.rewards import terms_from_info
from formation_env.shapes import get_shape
from formation_env.task import registry
from formation_env.task.spacing import desired_gap, gap_error, ring
from formation_env.task.success import (
    episode_success,
    formed,
    success_criterion,
    trailing_run,
)
from tests.reference_core import make_core

V1_IDS = [t.full_id for t in registry.TASKS.values() if t.version == 1]


# ------------------------------------------------------------------ arc length
def test_arc_length_of_the_circle_is_radius_times_angle():
    c = get_shape("circle")
    theta = np.linspace(0.0, 2 * np.pi, 97, endpoint=False)
    r = c.perimeter / (2 * np.pi)
    np.testing.assert_allclose(c.arc_length(theta), r * theta, atol=1e-9 * c.perimeter)


def test_arc_length_of_the_ellipse_is_the_incomplete_elliptic_integral():
    e = get_shape("ellipse")  # x = a cos θ, y = b sin θ with a = 1, b = 0.6
    a, b = float(e.coeffs[0, 0]), float(e.coeffs[0, 3])
    assert e.coeffs[0, 1] == 0.0 and e.coeffs[0, 2] == 0.0
    theta = np.random.default_rng(0).uniform(0.0, 2 * np.pi, 200)
    # s(θ) = ∫ sqrt(a² sin² t + b² cos² t) dt = b·E(θ | 1 − a²/b²)
    exact = b * ellipeinc(theta, 1.0 - (a / b) ** 2)
    np.testing.assert_allclose(e.arc_length(theta), exact, atol=1e-9 * e.perimeter)
    np.testing.assert_allclose(e.perimeter, 4 * b * ellipeinc(np.pi / 2, 1 - (a / b) ** 2))


def test_arc_length_is_periodic_and_monotone():
    s = get_shape("star")
    theta = np.linspace(0.0, 2 * np.pi, 4001)
    arc = s.arc_length(theta[:-1])
    assert np.all(np.diff(arc) > 0) and 0.0 <= arc[0] < 1e-12
    np.testing.assert_allclose(s.arc_length(theta[:-1] + 2 * np.pi), arc, atol=1e-9)


# ------------------------------------------------------------------ ring
def test_ring_gaps_order_head_and_tail():
    arc = np.array([[3.0, 0.5, 9.0, 1.0]])  # perimeter 10: order 1, 3, 0, 2
    r = ring(arc, 10.0)
    np.testing.assert_array_equal(r.order, [[1, 3, 0, 2]])
    np.testing.assert_allclose(r.ahead, [[6.0, 0.5, 1.5, 2.0]])
    np.testing.assert_allclose(r.behind, [[2.0, 1.5, 6.0, 0.5]])
    np.testing.assert_allclose(r.ahead.sum(axis=1), 10.0)
    np.testing.assert_array_equal(r.head, [[True, False, False, False]])  # gap 6 ahead of 0
    np.testing.assert_array_equal(r.tail, [[False, False, True, False]])  # 2 comes after it


def test_ring_single_robot_and_ties():
    one = ring(np.array([[2.0]]), 5.0)
    assert one.ahead[0, 0] == one.behind[0, 0] == 5.0 and one.head[0, 0] and one.tail[0, 0]
    tie = ring(np.array([[1.0, 1.0, 6.0]]), 10.0)
    np.testing.assert_array_equal(tie.order, [[0, 1, 2]])  # stable: lower index first
    np.testing.assert_allclose(tie.ahead, [[0.0, 5.0, 5.0]])
    assert tie.head[0, 1]  # equal largest gaps: the first counter-clockwise


def test_gap_error_fixed_ignores_the_head_and_even_uses_every_gap():
    r = ring(np.array([[0.0, 0.1, 0.2, 0.4]]), 4.0)  # gaps 0.1, 0.1, 0.2, 3.6
    np.testing.assert_allclose(gap_error(r, "fixed", [0.1]), [[0.0, 0.0, 0.1, 0.0]])
    np.testing.assert_allclose(gap_error(r, "even", [1.0]), [[0.9, 0.9, 0.8, 2.6]])
    np.testing.assert_allclose(desired_gap("even", 0.1, [4.0], 4), [1.0])
    with pytest.raises(ValueError, match="spacing"):
        desired_gap("bogus", 0.1, [4.0], 4)


# ------------------------------------------------------------------ success criterion
def _on_curve(shape, arcs):
    """Positions on the curve at the given arc positions."""
    table = shape.arc_table
    theta = np.interp(
        np.mod(arcs, table.perimeter), table.s, np.linspace(0, 2 * np.pi, len(table.s))
    )
    return shape.efd(theta)


def _success_after_holding(shape_name, positions, spacing, dynamics="unicycle", moved=None):
    """Robots placed at ``positions`` and held still (zero actions) for the window.

    ``moved``: ``{robot: position}`` put in place after the reset, for placements that a
    spawn refuses (closer than the success minimum).
    """
    spawn = np.array(positions, dtype=float)
    for i in moved or {}:
        spawn[i] = spawn[i - 1] + [0.1, 0.0]  # a legal spawn, replaced below
    cfg = TaskConfig.from_kwargs(
        shape=shape_name, n_robots=len(positions), spacing=spacing, dynamics=dynamics,
        spawn_positions=tuple(map(tuple, spawn)), max_cycles=200,
    )  # fmt: skip
    core = FormationCore(cfg, 1)
    core.reset([np.random.default_rng(0)])
    for i, xy in (moved or {}).items():
        core.pose[0, i, :2] = xy
    for _ in range(core.criterion.window):
        core.step(np.zeros((1, cfg.n_robots, 2)))
    return bool(core.success()[0]), core


def test_an_evenly_spaced_swarm_succeeds_and_a_bunched_one_fails():
    star = get_shape("star")
    P = star.perimeter
    even = _on_curve(star, 0.3 + np.arange(6) * P / 6)
    ok, core = _success_after_holding("star", even, "even")
    assert ok and core.gap_error.max() < 1e-6 and core.formed_run[0] == core.criterion.window + 1
    bunched = _on_curve(star, 0.3 + np.arange(6) * 0.1)
    assert not _success_after_holding("star", bunched, "even")[0]
    # the same bunch is a perfect chain
    assert _success_after_holding("star", bunched, "fixed")[0]


def test_one_robot_out_of_place_fails():
    ell = get_shape("ellipse")
    pos = _on_curve(ell, np.arange(5) * ell.perimeter / 5)
    assert _success_after_holding("ellipse", pos, "even")[0]
    pos[2] += 0.06 * pos[2] / np.linalg.norm(pos[2])  # 0.06 off the curve (tolerance 0.05)
    assert not _success_after_holding("ellipse", pos, "even")[0]


def test_a_chain_with_one_gap_of_two_d_des_fails():
    ell = get_shape("ellipse")
    arcs = np.array([0.0, 0.1, 0.2, 0.4, 0.5])  # one link of 0.2 = 2·d_des
    assert not _success_after_holding("ellipse", _on_curve(ell, arcs), "fixed")[0]
    assert _success_after_holding("ellipse", _on_curve(ell, arcs - [0, 0, 0, 0.1, 0.1]), "fixed")[0]


def test_points_have_the_tighter_tolerances():
    ell = get_shape("ellipse")
    arcs = np.array([0.0, 0.1, 0.2, 0.33])  # a link 0.03 too long: unicycles pass, points fail
    pos = _on_curve(ell, arcs)
    assert _success_after_holding("ellipse", pos, "fixed", "unicycle")[0]
    assert not _success_after_holding("ellipse", pos, "fixed", "point")[0]


def test_criterion_table():
    uni = success_criterion(TaskConfig(spacing="even"))
    assert (uni.curve_tolerance, uni.gap_tolerance, uni.window, uni.min_pair) == (
        0.05, 0.1, 100, 0.03,
    )  # fmt: skip
    pt = success_criterion(TaskConfig(spacing="fixed", dynamics="point"))
    assert (pt.curve_tolerance, pt.gap_tolerance) == (0.02, 0.02)
    v0 = success_criterion(TaskConfig())
    assert (v0.spacing, v0.curve_tolerance, v0.window) == (None, 0.05, 1)
    np.testing.assert_allclose(uni.gap_limit([1.3]), [0.13])
    np.testing.assert_allclose(pt.gap_limit([5.0]), [0.02])


def test_trailing_run_and_episode_success():
    f = np.array([[1, 1, 0, 1, 1, 1], [0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1]], dtype=bool)
    np.testing.assert_array_equal(trailing_run(f), [3, 0, 6])
    crit = success_criterion(TaskConfig(spacing="even")).__class__(0.05, "even", 0.1, 3)
    np.testing.assert_array_equal(
        episode_success(crit, trailing_run(f), [0.1, 0.1, 0.02]), [True, False, False]
    )
    with pytest.raises(ValueError, match="gap_error"):
        formed(crit, np.zeros((1, 3)))


def test_a_close_approach_fails_for_good():
    star = get_shape("star")
    pos = _on_curve(star, 0.3 + np.arange(6) * star.perimeter / 6)
    ok, core = _success_after_holding("star", pos, "even", moved={1: pos[0] + [0.02, 0.0]})
    assert not ok and core.min_pair[0] < 0.03


# ------------------------------------------------------------------ registry and envs
def test_registry_names_and_ids():
    for name in ("Star6-v1", "formation_env/Star6-v1", "star6_v1", "STAR6V1"):
        assert registry.get_task(name).name == "star6_v1"
    assert registry.get_task("singlerobot").name == "single"
    assert registry.get_task("star6").gym_id == "Star6-v0"  # v0 short names keep working
    with pytest.raises(ValueError, match="known tasks"):
        registry.get_task("Star7-v1")
    assert set(V1_IDS) == {
        f"formation_env/{i}"
        for i in ("Formation-v1", "Ellipse5-v1", "Star6-v1", "Ellipse5Chain-v1",
                  "Star6Chain-v1", "RandomShape-v1", "Star24-v1", "Switch-v1", "Moving-v1",
                  "Breathing-v1")
    }  # fmt: skip
    assert registry.get_task("Star6Chain-v1").env_kwargs["spacing"] == "fixed"
    assert registry.get_task("Star6-v1").env_kwargs["spacing"] == "even"
    with pytest.raises(ValueError, match="spacing"):
        TaskConfig(spacing="uneven")


@pytest.mark.parametrize("env_id", V1_IDS)
def test_v1_ids_have_vector_and_pettingzoo_counterparts(env_id):
    spec = registry.get_task(env_id)
    e = gym.make(env_id)
    n = spec.env_kwargs.get("n_robots", 6)
    assert e.observation_space.shape == (n * obs_dim(e.unwrapped.config),)
    moves = spec.env_kwargs.get("schedule") is not None and spec.env_kwargs["schedule"].moves
    assert obs_dim(e.unwrapped.config) == OBS_DIM + 4 + (2 if moves else 0)
    v = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    obs, infos = v.reset(seed=0)
    assert obs.shape == (2, e.observation_space.shape[0]) and "success" in infos
    p = pettingzoo.make("parallel", env_id)
    assert p.config == e.unwrapped.config
    if spec.env_kwargs.get("n_robots", 6) <= 6:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # PettingZoo's checker resets with options={"options": 1}: a warning by design
            warnings.filterwarnings("ignore", message="unknown reset option")
            parallel_api_test(p, num_cycles=20)


def test_formation_v1_module_and_ring_observations():
    from formation_env import formation_v1

    env = formation_v1.parallel_env(n_robots=4, shape="circle")
    assert env.config.spacing == "even" and env.config.max_cycles == 1200
    assert env.config.rewards.spacing == 1.0 and env.config.rewards.spring == 0.0
    obs, infos = env.reset(seed=3)
    assert obs["robot_0"].shape == (obs_dim(env.config),) == (OBS_DIM + 4,)
    o = np.stack([obs[a] for a in env.agents])
    ahead = o[:, OBS_INDEX["ring_ahead_error"].start] + env.shape.perimeter / 4
    np.testing.assert_allclose(ahead.sum(), env.shape.perimeter, rtol=1e-6)
    assert o[:, OBS_INDEX["ring_head"].start].sum() == 1 == o[:, OBS_INDEX["ring_tail"].start].sum()
    _, rew, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    info = infos["robot_0"]
    assert {"formed", "success", "formed_seconds", "min_pair_distance", "gap_error"} <= set(info)
    assert info["reward_spacing"] == pytest.approx(-info["gap_error"])
    r = terms_from_info(info)
    assert rew["robot_0"] == pytest.approx(r["distance"] + r["spacing"])


def test_v0_observation_and_rewards_are_unchanged():
    env = formation_env.parallel_env()
    assert env.config.spacing is None and env.observation_space("robot_0").shape == (25,)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert "reward_spacing" not in infos["robot_0"]


# ------------------------------------------------------------------ the reference policy
@pytest.mark.parametrize("task", ["ellipse5_v1", "star6_v1", "ellipse5chain_v1", "star6chain_v1"])
def test_the_reference_policy_forms_each_v1_task(task):
    res = evaluate("robust", task, episodes=3, backend="batch")
    assert res.summary["success_rate"] == 1.0
    assert res.summary["final_spacing_error"] < 0.02
    assert res.summary["slot_error"] < 0.02


def test_the_reference_policy_forms_on_random_shapes_and_points():
    res = evaluate("robust", "randomshape_v1", episodes=2, backend="env")
    assert res.summary["success_rate"] == 1.0
    from formation_env.baselines.tasks import resolve_task

    _, kwargs = resolve_task("star6_v1", dynamics="point")
    assert evaluate("robust", kwargs, episodes=2).summary["success_rate"] == 1.0


def test_env_infos_and_harness_agree_on_success():
    seeds = [0, 1, 2]
    res = evaluate("robust", "ellipse5chain_v1", seeds, backend="env", max_cycles=500)
    env = formation_env.formation_v1.parallel_env(
        **{**registry.get_task("ellipse5chain_v1").env_kwargs, "max_cycles": 500}
    )
    for s, rec in zip(seeds, res.episodes):
        obs, _ = env.reset(seed=s)
        pol = AnalyticPolicy(env, "robust")
        pol.reset(seed=s)
        while env.agents:
            obs, _, _, _, infos = env.step(pol.act(obs))
        assert infos["robot_0"]["success"] == rec["success"]


def test_the_ring_law_is_what_makes_even_spacing():
    """Ablation: the same reference without the ring law (the v0 phase 2) fails even
    spacing on the star."""
    ring_law = evaluate("robust", "star6_v1", episodes=2, backend="batch")
    no_ring = evaluate(
        lambda env: AnalyticPolicy(env, "robust", phase2_coupling="parameter"),
        "star6_v1", episodes=2, backend="batch",
    )  # fmt: skip
    assert ring_law.summary["success_rate"] == 1.0 and no_ring.summary["success_rate"] == 0.0


# ------------------------------------------------------------------ v0 unchanged
_V0 = __import__("json").loads(
    (__import__("pathlib").Path(__file__).parent / "data" / "v0_results.json").read_text()
)
#: v0 record keys renamed since the snapshot (one name per metric)
_RENAMED = {"spring_error": "saturated_spring_error",
            "final_spring_error": "final_saturated_spring_error"}  # fmt: skip


@pytest.mark.parametrize(
    ("task", "policy"), [(t, p) for t, by in sorted(_V0.items()) for p in sorted(by)]
)
def test_v0_results_are_reproduced_to_round_off(task, policy):
    """The first episodes of the v0 results table (snapshot of docs/figures/eval_results.json
    before the v1 tasks), recomputed now, within the cross-machine tolerances of
    docs/determinism.md (the snapshot was made on another CPU)."""
    from pathlib import Path

    if policy.startswith("ppo:"):
        pytest.importorskip("stable_baselines3")
        ckpt = Path(__file__).resolve().parents[1] / "training" / "checkpoints"
        spec = f"ppo:{ckpt / (policy.split(':')[1] + '.zip')}"
    else:
        spec = policy
    want = _V0[task][policy]["episodes"]
    got = evaluate(spec, task, [e["seed"] for e in want], backend="batch").episodes
    # the snapshot was made on another CPU: the cross-machine half of the promise applies
    learned = policy.startswith("ppo:")
    rtol, atol = (LEARNED_RTOL, LEARNED_ATOL) if learned else (ANALYTIC_RTOL, ANALYTIC_ATOL)
    assert_records_close(want, got, rtol=rtol, atol=atol, renamed=_RENAMED)


@pytest.mark.parametrize("spacing", ["even", "fixed"])
def test_fused_and_reference_paths_agree_on_a_v1_task(spacing):
    """The ring pass runs after either per-robot path: both give the same ring fields,
    spacing term and success counters."""
    cfg = TaskConfig(spacing=spacing, n_robots=7, max_cycles=50)
    cores = [make_core(cfg, 3, f) for f in (True, False)]
    for c in cores:
        c.reset([np.random.default_rng(i) for i in range(3)])
    rng = np.random.default_rng(9)
    for _ in range(20):
        a = rng.uniform(-1, 1, (3, 7, 2))
        fast, ref = (c.step(a) for c in cores)
        np.testing.assert_allclose(fast.obs[..., OBS_DIM:], ref.obs[..., OBS_DIM:], atol=1e-6)
        np.testing.assert_allclose(fast.terms["spacing"], ref.terms["spacing"], atol=1e-9)
        np.testing.assert_allclose(fast.reward, ref.reward, atol=1e-9)
        np.testing.assert_array_equal(cores[0].formed_run, cores[1].formed_run)
        np.testing.assert_array_equal(cores[0].ring.order, cores[1].ring.order)


def test_ring_kernel_equals_a_sort_based_oracle():
    """The compiled ring against numpy's stable argsort, on random and tied positions."""
    rng = np.random.default_rng(4)
    arc = np.round(rng.uniform(0, 5.0, (40, 9)), 1)  # many ties
    r = ring(arc, 5.0)
    order = np.argsort(arc, axis=1, kind="stable")
    np.testing.assert_array_equal(r.order, order)
    s = np.take_along_axis(arc, order, axis=1)
    gaps = np.roll(s, -1, axis=1) - s
    gaps[:, -1] += 5.0
    np.testing.assert_allclose(np.take_along_axis(r.ahead, order, axis=1), gaps)
    np.testing.assert_allclose(np.take_along_axis(r.behind, order, axis=1), np.roll(gaps, 1, 1))
    widest = np.argmax(gaps, axis=1)
    rows = np.arange(40)
    assert r.head[rows, order[rows, widest]].all() and r.head.sum() == 40
    assert r.tail[rows, order[rows, (widest + 1) % 9]].all() and r.tail.sum() == 40

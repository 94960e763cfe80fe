"""The barrier safety filter: its guarantee at the edges, exactness, identity, determinism."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from scipy.optimize import minimize, nnls

from formation_env.config import TaskConfig
from formation_env.dynamics import point_step, unicycle_step
from formation_env.safety import barrier as barrier_module
from formation_env.safety import barrier_filter, barrier_params, interaction_radius
from formation_env.safety.barrier import (
    MAX_CONSTRAINED_NEIGHBOURS,
    ROUND_OFF_MARGIN,
    solve_halfplane_qp,
)
from formation_env.safety.barrier_params import BarrierParams

D = 0.05
DT = 0.05
V_MAX, W_MAX = 1.0, 3.0
HALF = 4.0


def _params(dynamics: str = "unicycle", **changes) -> BarrierParams:
    l = 0.025 if dynamics == "unicycle" else 0.0
    p = BarrierParams(
        safety_distance=D, gain=0.5, projection_distance=l, dt=DT, v_max=V_MAX, w_max=W_MAX,
        arena_half_size=HALF, unicycle=dynamics == "unicycle",
        reach=interaction_radius(D, l, DT, V_MAX, W_MAX),
    )  # fmt: skip
    return p._replace(**changes)


def _move(pose: np.ndarray, action: np.ndarray, params: BarrierParams) -> np.ndarray:
    """One step of the dynamics the environments run (without the arena clamp: the
    filter must keep robots inside by itself)."""
    if params.unicycle:
        return unicycle_step(pose, action * np.array([V_MAX, W_MAX]), DT, V_MAX, W_MAX)
    xy = point_step(pose[..., :2], np.clip(action, -1, 1) * V_MAX, DT, V_MAX)
    return np.concatenate([xy, pose[..., 2:]], axis=-1)


def _pair_distances(pose: np.ndarray) -> np.ndarray:
    xy = pose[..., :2]
    d = np.linalg.norm(xy[..., :, None, :] - xy[..., None, :, :], axis=-1)
    n = d.shape[-1]
    d[..., np.arange(n), np.arange(n)] = np.inf
    return d


def _run_and_check(pose, actions_of, params, steps):
    """Step with filtered actions; check the guarantee at every step: every pair keeps
    ‖z'‖ ≥ min(‖z‖, D) (to the round-off margin), and every robot stays in the arena."""
    worst = np.inf
    active = 0.0
    for k in range(steps):
        before = _pair_distances(pose)
        out = barrier_filter(pose, actions_of(k, pose), params)
        pose = _move(pose, out.action, params)
        after = _pair_distances(pose)
        floor = np.minimum(before, D) - 10 * ROUND_OFF_MARGIN
        assert np.all(after >= floor), float((after - floor).min())
        assert np.all(np.abs(pose[..., :2]) <= HALF), float(np.abs(pose[..., :2]).max())
        worst = min(worst, float(after.min()))
        active += float(out.active.mean())
    return pose, worst, active / steps


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_head_on_pairs_stop_at_the_safety_distance(dynamics):
    params = _params(dynamics)
    # three head-on pairs, aligned, offset and at full speed
    pose = np.array([[[0.0, 0.0, 0.0], [0.3, 0.0, math.pi]],
                     [[0.0, 1.0, 0.0], [0.3, 1.01, math.pi]],
                     [[-1.0, -1.0, math.pi / 4], [-0.8, -0.8, -3 * math.pi / 4]]])  # fmt: skip
    if dynamics == "unicycle":
        toward = np.tile([1.0, 0.0], (3, 2, 1))
    else:
        toward = np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)
    _, worst, active = _run_and_check(pose, lambda k, p: toward, params, 60)
    # they do get close, not closer (a unicycle's axle stays up to 2l behind its point ahead)
    assert D - 10 * ROUND_OFF_MARGIN <= worst < D + 2 * params.projection_distance + 0.03
    assert active > 0.3


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_a_dense_cluster_under_random_actions_keeps_every_pair_apart(dynamics):
    rng = np.random.default_rng(0)
    params = _params(dynamics)
    side = 6  # a 6 x 6 lattice at 1.2 D, the tightest start the guarantee covers
    g = (np.arange(side) - side / 2) * 1.2 * D
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(1, -1, 2)
    pose = np.concatenate([xy, rng.uniform(-math.pi, math.pi, (1, side * side, 1))], axis=-1)
    _, worst, active = _run_and_check(
        pose, lambda k, p: rng.uniform(-1, 1, (1, side * side, 2)), params, 100
    )
    assert worst >= D - 10 * ROUND_OFF_MARGIN
    assert active > 0.1


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_robots_pinned_at_the_arena_edge_stay_inside(dynamics):
    params = _params(dynamics)
    # robots against each wall and in a corner, driven outwards at full speed
    xy = np.array([[HALF - 0.01, 0.0], [-HALF + 0.001, 1.0], [0.5, HALF - 1e-6],
                   [0.0, -HALF], [HALF - 0.02, HALF - 0.02]])  # fmt: skip
    heading = np.array([0.0, math.pi, math.pi / 2, -math.pi / 2, math.pi / 4])
    pose = np.concatenate([xy, heading[:, None]], axis=-1)[None]
    out = np.stack([np.cos(heading), np.sin(heading)], axis=-1)[None]
    toward = np.tile([1.0, 0.0], (1, 5, 1)) if dynamics == "unicycle" else out
    end, _, _ = _run_and_check(pose, lambda k, p: toward, params, 40)
    # up to the wall less the margin; one that starts beyond it goes no farther out
    room = np.maximum(np.abs(pose[..., :2]), HALF - ROUND_OFF_MARGIN)
    assert np.all(np.abs(end[..., :2]) <= room + 1e-15)
    # the first did reach the wall (a unicycle's steering keeps its point ahead inside)
    reach = 2e-9 + 2 * params.projection_distance
    assert np.all(np.abs(end[0, 0, :2] - [HALF, 0.0]) < reach)


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_random_actions_at_n200_in_a_crowded_box(dynamics):
    rng = np.random.default_rng(1)
    params = _params(dynamics)
    # 200 robots, at least D apart, in a 1 m box: many within reach of each other
    pts: list[np.ndarray] = []
    while len(pts) < 200:
        p = rng.uniform(-0.5, 0.5, 2)
        if all(np.linalg.norm(p - q) >= D * 1.05 for q in pts):
            pts.append(p)
    pose = np.concatenate([np.array(pts), rng.uniform(-3, 3, (200, 1))], axis=-1)[None]
    _, worst, active = _run_and_check(
        pose, lambda k, p: rng.uniform(-1, 1, (1, 200, 2)), params, 60
    )
    assert worst >= D - 10 * ROUND_OFF_MARGIN
    assert 0.05 < active < 1.0


def test_a_pair_that_starts_too_close_never_gets_closer():
    params = _params()
    pose = np.array([[[0.0, 0.0, 0.0], [0.02, 0.0, math.pi]]])
    _run_and_check(pose, lambda k, p: np.ones((1, 2, 2)), params, 30)


def test_a_robot_with_too_many_neighbours_in_reach_stops():
    params = _params("point")
    n = MAX_CONSTRAINED_NEIGHBOURS + 2  # all within reach of robot 0, a ring around it
    ang = np.linspace(0, 2 * math.pi, n - 1, endpoint=False)
    r = 0.9 * params.reach
    xy = np.concatenate([[[0.0, 0.0]], r * np.stack([np.cos(ang), np.sin(ang)], -1)])
    pose = np.concatenate([xy, np.zeros((n, 1))], axis=-1)[None]
    out = barrier_filter(pose, np.tile([0.3, 0.0], (1, n, 1)), params)
    assert out.active[0, 0] and np.all(out.action[0, 0] == 0.0)


@pytest.mark.parametrize("dynamics", ["unicycle", "point"])
def test_the_filter_is_the_identity_where_no_constraint_binds(dynamics):
    rng = np.random.default_rng(2)
    params = _params(dynamics)
    pose = np.concatenate(
        [
            rng.uniform(-2, 2, (4, 8, 2)) * 0 + np.arange(8)[None, :, None] * 0.5 - 2,
            rng.uniform(-3, 3, (4, 8, 1)),
        ],
        axis=-1,
    )  # fmt: skip  (robots 0.5 m apart, far beyond one step's reach)
    action = rng.uniform(-1.5, 1.5, (4, 8, 2))
    out = barrier_filter(pose, action, params)
    assert not out.active.any()
    assert np.array_equal(out.action, action)  # bit for bit, the input's own values
    assert np.all(out.correction == 0.0)


def _qp_problem(rng, k):
    ang = rng.uniform(-math.pi, math.pi, k)
    rows = np.stack([np.cos(ang), np.sin(ang)], -1)
    rhs = -rng.uniform(0.0, 1.0, k)
    target = rng.uniform(-3, 3, 2)
    return rows, rhs, target


def test_the_steering_qp_is_solved_exactly():
    rng = np.random.default_rng(3)
    for _ in range(200):
        rows, rhs, target = _qp_problem(rng, int(rng.integers(1, 12)))
        x = np.array(solve_halfplane_qp(rows, rhs, len(rhs), *target))
        assert np.all(rows @ x >= rhs - 1e-9)  # feasible
        # KKT: x − target is a non-negative combination of the active rows
        act = rows @ x - rhs < 1e-9
        if act.any():
            lam, resid = nnls(rows[act].T, x - target)
            assert resid < 1e-8
        else:
            assert np.allclose(x, target)
        # and an independent solver finds nothing better
        ref = minimize(
            lambda u, t=target: float(np.sum((u - t) ** 2)), np.zeros(2), method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda u, a=rows, b=rhs: a @ u - b}], tol=1e-12,
        )  # fmt: skip
        assert np.sum((x - target) ** 2) <= ref.fun + 1e-7


def test_batched_equals_single_and_the_search_method_agrees(monkeypatch):
    rng = np.random.default_rng(4)
    params = _params()
    B, N = 3, 80  # N ≥ 64: the cell list
    pose = np.concatenate(
        [rng.uniform(-0.6, 0.6, (B, N, 2)), rng.uniform(-3, 3, (B, N, 1))], axis=-1
    )
    action = rng.uniform(-1, 1, (B, N, 2))
    batch = barrier_filter(pose, action, params)
    assert batch.active.any()
    for b in range(B):
        one = barrier_filter(pose[b : b + 1], action[b : b + 1], params)
        for x, y in zip(batch, one):
            assert np.array_equal(x[b : b + 1], y)
    monkeypatch.setattr(barrier_module, "CELL_LIST_MIN_N", 10**9)  # brute force
    brute = barrier_filter(pose, action, params)
    # the same neighbours in another order: the same QP optimum, to round-off (a swarm
    # size always takes one method, so batched = single holds bit for bit)
    assert np.array_equal(batch.active, brute.active)
    np.testing.assert_allclose(brute.action, batch.action, rtol=0, atol=1e-9)


def test_one_and_two_threads_give_the_same_bits():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here")
    rng = np.random.default_rng(5)
    params = _params()
    B, N = 512, 6  # 3072 robots: the threaded kernel
    pose = np.concatenate([rng.uniform(-0.2, 0.2, (B, N, 2)), rng.uniform(-3, 3, (B, N, 1))], -1)
    action = rng.uniform(-1, 1, (B, N, 2))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = barrier_filter(pose, action, params)
        numba.set_num_threads(2)
        two = barrier_filter(pose, action, params)
    finally:
        numba.set_num_threads(before)
    for x, y in zip(one, two):
        assert np.array_equal(x, y)


def test_bad_inputs_are_refused():
    params = _params()
    with pytest.raises(ValueError, match=r"pose must be \(B, N, 3\)"):
        barrier_filter(np.zeros((2, 3)), np.zeros((2, 2)), params)
    with pytest.raises(ValueError, match="action must be"):
        barrier_filter(np.zeros((1, 2, 3)), np.zeros((1, 3, 2)), params)
    with pytest.raises(ValueError, match="finite"):
        barrier_filter(np.zeros((1, 2, 3)), np.full((1, 2, 2), np.nan), params)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"safety_filter": "cbf"}, "safety_filter must be one of"),
        ({"safety_filter": "barrier", "sensing_radius": 0.16}, "interaction radius"),
        ({"safety_filter": "barrier", "safety_distance": 0.1}, "below d_des"),
        ({"safety_filter": "barrier", "safety_distance": -1.0}, "finite and > 0"),
        ({"safety_filter": "barrier", "safety_gain": 0.0}, r"\(0, 1\]"),
        ({"safety_filter": "barrier", "safety_gain": 1.5}, r"\(0, 1\]"),
        ({"safety_distance": 0.04}, "needs safety_filter"),
    ],
)
def test_bad_filter_settings_are_refused_by_the_config(changes, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig.from_kwargs(task="Star6-v2", **changes)


def test_the_config_gives_the_params():
    cfg = TaskConfig.from_kwargs(task="Star6-v2", safety_filter="barrier")
    p = barrier_params(cfg)
    assert p.safety_distance == 2 * cfg.limits.radius
    assert p.projection_distance == cfg.limits.radius and p.unicycle
    assert p.reach == pytest.approx(0.05 + 0.05 + 2 * 0.05 * (1 + 0.025 * 3))
    point = TaskConfig.from_kwargs(task="Star6-v2", dynamics="point", safety_filter="barrier")
    assert barrier_params(point).projection_distance == 0.0

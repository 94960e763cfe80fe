"""Task configuration, reward terms and formation metrics (pure functions)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numba
import numpy as np
import pytest

from formation_env import metrics, rewards
from formation_env.config import (
    ENV_KWARGS,
    RewardWeights,
    RobotLimits,
    SpawnRegion,
    TaskConfig,
    UnknownArgumentError,
)
from formation_env.core.robot import (
    REWARD_TERM_COUNT,
    AssemblyParams,
    NeighbourSlot,
    RobotView,
    reward_terms,
    store_terms,
    weighted_reward,
)
from formation_env.dynamics import DEFAULT_DT, DEFAULT_V_MAX, DEFAULT_W_MAX
from formation_env.neighbors import NO_NEIGHBOR_DISTANCE


def test_defaults_reproduce_the_paper():
    cfg = TaskConfig()
    assert cfg.shape == "star" and cfg.n_robots == 6 and cfg.dynamics == "unicycle"
    assert cfg.d_des == 0.1
    assert cfg.dt == DEFAULT_DT
    assert cfg.limits.v_max == DEFAULT_V_MAX and cfg.limits.w_max == DEFAULT_W_MAX
    assert cfg.rewards.distance > 0 and cfg.rewards.spring > 0
    assert cfg.rewards.collision == cfg.rewards.effort == cfg.rewards.tracking == 0.0
    assert cfg.agent_ids == tuple(f"robot_{i}" for i in range(6))
    assert cfg.spring_saturation == pytest.approx(cfg.sensing_radius - cfg.d_des)
    np.testing.assert_array_equal(cfg.action_scale, [DEFAULT_V_MAX, DEFAULT_W_MAX])
    assert TaskConfig(dynamics="point").action_scale.tolist() == [DEFAULT_V_MAX] * 2


def test_frozen():
    cfg = TaskConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_robots = 3  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.limits.v_max = 3.0  # type: ignore[misc]


def test_unknown_kwarg_lists_valid_ones():
    with pytest.raises(
        ValueError, match="unknown keyword argument.*n_robot.*valid arguments.*n_robots"
    ):
        TaskConfig.from_kwargs(n_robot=3)


def test_unknown_kwarg_is_both_a_type_error_and_a_value_error():
    """Python's convention (TypeError, with its wording) for callers probing arguments."""
    assert issubclass(UnknownArgumentError, TypeError)
    assert issubclass(UnknownArgumentError, ValueError)
    with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):
        TaskConfig.from_kwargs(frameskip=1)
    with pytest.raises(UnknownArgumentError):
        gym.make("formation_env/Ellipse5-v0", frameskip=1)


def test_from_kwargs_flat_and_grouped():
    cfg = TaskConfig.from_kwargs(
        n_robots=3,
        v_max=2.0,
        robot_radius=0.01,
        spawn=((-1, -1), (1, 1)),
        reward_weights={"effort": 0.5},
        control_period=0.1,
    )
    assert cfg.n_robots == 3 and cfg.dt == 0.1
    assert cfg.limits == RobotLimits(v_max=2.0, radius=0.01)
    assert cfg.spawn.low == (-1.0, -1.0) and cfg.spawn.high == (1.0, 1.0)
    assert cfg.rewards == RewardWeights(effort=0.5)
    cfg2 = TaskConfig.from_kwargs(config=cfg, spawn_positions=((0, 0), (1, 0), (0, 1)))
    assert cfg2.n_robots == 3 and cfg2.spawn.positions == ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))
    assert set(ENV_KWARGS) >= {"shape", "shape_sampler", "n_robots", "dynamics", "max_cycles"}


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_robots": 0}, "n_robots"),
        ({"n_robots": 2.5}, "n_robots"),
        ({"n_robots": True}, "n_robots"),
        ({"dynamics": "car"}, "dynamics"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"dt": -0.1}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"d_des": 0.0}, "d_des"),
        ({"sensing_radius": 0.05}, "sensing_radius"),
        ({"v_max": 0.0}, "v_max"),
        ({"w_max": float("inf")}, "w_max"),
        ({"robot_radius": 0.2}, "robot_radius"),
        ({"robot_radius": -1.0}, "robot_radius"),
        ({"reward_weights": {"distance": -1.0}}, "distance"),
        ({"reward_weights": {"bogus": 1.0}}, "bogus"),
        ({"spawn_low": (3, 3)}, "low < high"),
        ({"spawn": ((-9, -9), (9, 9))}, "arena"),
        ({"spawn_positions": ((0, 0),)}, "n_robots"),
        ({"shape": 3}, "shape"),
        ({"shape_sampler": 3}, "shape_sampler"),
        ({"config": {"n_robots": 3}}, "TaskConfig"),
        ({"dt": 0.1, "control_period": 0.1}, "only one"),
    ],
)
def test_bad_values_raise_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig.from_kwargs(**kwargs)


def test_spawn_region_validation():
    with pytest.raises(ValueError, match="spawn positions"):
        SpawnRegion(positions=((0, 0, 0),))
    with pytest.raises(ValueError, match="finite"):
        SpawnRegion(low=(float("nan"), 0))
    assert SpawnRegion().area == pytest.approx(25.0)


# ---------------------------------------------------------------- rewards
# The closed forms test the compiled per-robot terms, the code that runs on both step paths.


@numba.njit
def _compiled_terms(F, size, dist, sensed, exists, action, pos, target, d_des, sat, radius):
    # F (M,), dist/sensed/action/pos/target (M, 2), exists (2,) -> terms (K, M)
    params = AssemblyParams(0.0, 0.0, size, d_des, sat, radius)
    out = np.empty((REWARD_TERM_COUNT, F.shape[0]))
    for q in range(F.shape[0]):
        robot = RobotView(
            pos[q, 0], pos[q, 1], 1.0, 0.0, 0.0, 0.0, F[q], 1.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            0.0, target[q, 0], target[q, 1], True,
        )  # fmt: skip
        slot0 = NeighbourSlot(0.0, 0.0, dist[q, 0], sensed[q, 0], exists[0])
        slot1 = NeighbourSlot(0.0, 0.0, dist[q, 1], sensed[q, 1], exists[1])
        store_terms(out, q, reward_terms(robot, slot0, slot1, action[q, 0], action[q, 1], params))
    return out


def _terms(
    *,
    F: object = None,
    dist: object = None,
    sensed: object = None,
    n_robots: int = 3,
    action: object = None,
    pos: object = None,
    target: object = None,
    size: float = 1.0,
    d_des: float = 0.1,
    saturation: float = 0.4,
    radius: float = 0.025,
) -> dict[str, np.ndarray]:
    """The compiled terms of M robots, by name; inputs not given are zeros (no neighbour)."""
    given = [np.asarray(v) for v in (F, dist, sensed, action, pos, target) if v is not None]
    M = given[0].shape[0]
    zeros2 = np.zeros((M, 2))
    out = _compiled_terms(
        np.zeros(M) if F is None else np.asarray(F, dtype=np.float64),
        size,
        np.full((M, 2), NO_NEIGHBOR_DISTANCE) if dist is None else np.asarray(dist, float),
        np.zeros((M, 2), bool) if sensed is None else np.asarray(sensed, bool),
        metrics.neighbor_exists(n_robots),
        zeros2 if action is None else np.asarray(action, float),
        zeros2 if pos is None else np.asarray(pos, float),
        zeros2 if target is None else np.asarray(target, float),
        d_des,
        saturation,
        radius,
    )
    return dict(zip(rewards.TERM_NAMES, out, strict=True))


def test_distance_term_matches_algebraic_distance_near_curve_and_never_flat():
    r = _terms(F=[0.0, 1e-3, -1e-3, 1.0, 1e7])["distance"]
    assert r[0] == 0.0
    np.testing.assert_allclose(r[1:3], -1e-3, rtol=1e-3)
    assert np.all(np.diff(r[[0, 1, 3, 4]]) < 0)  # strictly decreasing in |F|
    assert r[4] > -20.0  # logarithmic, bounded far away


def test_spring_term_saturates_and_ignores_missing_slots():
    d_des, sat = 0.1, 0.4
    dist = np.array([[0.1, 0.1], [0.2, NO_NEIGHBOR_DISTANCE], [NO_NEIGHBOR_DISTANCE] * 2])
    r = _terms(dist=dist, n_robots=6, d_des=d_des, saturation=sat)["spring"]
    np.testing.assert_allclose(r, [0.0, -(0.1 + 0.4) / 2, -0.4])
    # N = 2: only slot 0 exists; N = 1: no spring at all
    r2 = _terms(dist=dist[:2], n_robots=2, d_des=d_des, saturation=sat)["spring"]
    np.testing.assert_allclose(r2, [0.0, -0.1])
    r1 = _terms(dist=dist[:1], n_robots=1, d_des=d_des, saturation=sat)["spring"]
    assert r1.tolist() == [0.0]


def test_collision_effort_and_tracking_terms():
    dist = np.array([[0.01, 0.3], [0.04, 0.06]])
    sensed = np.array([[True, True], [True, False]])
    r = _terms(dist=dist, sensed=sensed, radius=0.025)["collision"]
    np.testing.assert_array_equal(r, [-1.0, -1.0])
    a = np.array([[1.0, 0.0], [1.0, -1.0]])
    np.testing.assert_allclose(_terms(action=a)["effort"], [-0.5, -1.0])
    tgt = np.array([[3.0, 4.0], [0.0, 0.0]])
    np.testing.assert_allclose(_terms(pos=np.zeros((2, 2)), target=tgt)["tracking"], [-5.0, 0.0])
    assert rewards.TERM_NAMES + rewards.SPACING_TERMS == tuple(RewardWeights().as_dict())


def test_effort_of_the_evaluation_is_minus_the_compiled_effort_term():
    """``metrics.action_effort`` (the evaluation's effort) and the reward's compiled effort
    term are one formula, bit for bit."""
    a = np.random.default_rng(0).uniform(-1.0, 1.0, (64, 2))
    np.testing.assert_array_equal(_terms(action=a)["effort"], -metrics.action_effort(a))


@numba.njit
def _weighted(t, weights):
    return weighted_reward((t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7]), weights)


def test_weighted_reward_sums_the_weighted_terms_in_order():
    terms = np.array([1.0, 2.0, -1.0, 7.0, -0.25, -0.5, 0.75, -0.125])
    weights = np.array([0.5, 0.0, 2.0, 0.0, 1.0, 0.0, 3.0, 4.0])
    got = _weighted(terms, weights)
    assert got == 0.5 * 1.0 + 2.0 * -1.0 + 1.0 * -0.25 + 3.0 * 0.75 + 4.0 * -0.125
    assert _weighted(terms, np.zeros(8)) == 0.0


def test_proximity_term_closed_form():
    """−Σ max(0, 1 − d/0.06) over the sensed slots: a neighbour at 0.03 costs 0.5, one at
    0.09 or an unsensed one nothing."""
    got = _terms(dist=[[0.03, 0.09], [0.015, 0.045], [0.03, 0.03]],
                 sensed=[[True, True], [True, True], [False, True]])["proximity"]  # fmt: skip
    np.testing.assert_allclose(got, [-0.5, -(0.75 + 0.25), -0.5], rtol=1e-14)
    # on the curve (the helper's robots are): geometric 0, precision 1
    t = _terms(F=[0.0])
    assert t["geometric"][0] == 0.0 and t["precision"][0] == 1.0


# ---------------------------------------------------------------- metrics
def test_metrics_spring_error_and_in_formation():
    dist = np.array([[[0.12, 0.09], [0.1, NO_NEIGHBOR_DISTANCE], [NO_NEIGHBOR_DISTANCE] * 2]])
    mask = dist < 1.0
    se = metrics.spring_error(dist, mask, 0.1)
    np.testing.assert_allclose(se, [[0.015, 0.0, 0.0]], atol=1e-12)
    curve = np.array([[0.0, 0.0, 0.0]])
    inf = metrics.in_formation(curve, dist, 6, 0.1, 0.05, 0.05)
    assert inf.tolist() == [[True, False, False]]
    # with two robots the second slot does not exist
    inf2 = metrics.in_formation(curve[:, :2], dist[:, :2], 2, 0.1, 0.05, 0.05)
    assert inf2.tolist() == [[True, True]]
    assert metrics.in_formation(np.array([[0.1]]), dist[:, :1], 1, 0.1, 0.05, 0.05).tolist() == [
        [False]
    ]


def test_pair_metrics():
    pos = np.array([[[0, 0], [0.03, 0], [1, 1]], [[0, 0], [2, 0], [0, 2]]], dtype=float)
    np.testing.assert_allclose(metrics.min_pair_distance(pos), [0.03, 2.0])
    assert metrics.collision_count(pos, 0.025).tolist() == [1, 0]
    d = metrics.pairwise_distances(pos)
    assert d.shape == (2, 3, 3) and np.isinf(np.diagonal(d, axis1=1, axis2=2)).all()


def test_metrics_on_a_shape():
    from formation_env.shapes import get_shape

    shape = get_shape("circle")
    pos = np.array([[[1.0, 0.0], [0.0, 1.1], [0.0, 0.0]]])
    np.testing.assert_allclose(metrics.distance_to_curve(shape, pos), [[0.0, 0.1, 1.0]], atol=1e-5)
    sd = metrics.signed_distance_to_curve(shape, pos)
    assert sd[0, 2] < 0 < sd[0, 1]
    summ = metrics.swarm_summary(shape, pos, 0.1, 0.5, 0.025, 0.05, 0.05)
    assert set(summ) >= {
        "mean_distance",
        "fraction_in_formation",
        "min_pair_distance",
        "collisions",
    }
    assert all(v.shape == (1,) for v in summ.values())

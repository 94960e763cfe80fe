"""The batched core: observations, bounds, determinism, equivalence and the soak."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils import seeding
from numpy_oracle import oracle_observation, oracle_terms

from formation_env.config import TaskConfig
from formation_env.core import OBS_DIM, OBS_INDEX, FormationCore, obs_bounds, obs_table_markdown
from formation_env.dynamics import unicycle_step, wrap_angle
from tests.reference_core import reduced_means


def _rngs(seed: int, b: int) -> list[np.random.Generator]:
    return [seeding.np_random(seed + i)[0] for i in range(b)]


def _rot_back(obs: np.ndarray, name: str) -> np.ndarray:
    """A robot-frame vector block back to world frame, as a policy would do it."""
    c, s = obs[..., 0].astype(np.float64), obs[..., 1].astype(np.float64)
    v = obs[..., OBS_INDEX[name]].astype(np.float64)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def test_layout_is_documented_in_the_env_docstring():
    from pathlib import Path

    from formation_env.envs.pettingzoo_env import FormationParallelEnv

    doc = " ".join(FormationParallelEnv.__doc__.split())
    md_path = Path(__file__).resolve().parents[1] / "docs" / "environments.md"
    md = " ".join(md_path.read_text(encoding="utf-8").split())
    for line in obs_table_markdown().splitlines()[2:]:
        assert " ".join(line.split()) in doc, line
        assert " ".join(line.split()) in md, line
    assert OBS_DIM == 25 and OBS_INDEX["latched"] == slice(24, 25)


def test_observation_matches_the_simulator_state():
    cfg = TaskConfig(n_robots=6)
    core = FormationCore(cfg, 3)
    core.reset(_rngs(0, 3))
    rng = np.random.default_rng(1)
    for _ in range(5):
        core.step(rng.uniform(-1, 1, (3, 6, 2)))
    obs = core.obs.astype(np.float64)
    shape = core.shapes[0]
    pos = core.pose[..., :2]
    th = core.pose[..., 2]
    np.testing.assert_allclose(obs[..., 0], np.cos(th), atol=1e-6)
    np.testing.assert_allclose(obs[..., 1], np.sin(th), atol=1e-6)
    np.testing.assert_allclose(obs[..., OBS_INDEX["position"]], pos - shape.center, atol=1e-6)
    F, G = shape.ip_and_gradient(pos)
    np.testing.assert_allclose(obs[..., 6], np.tanh(F / shape.size), atol=1e-6)
    gdir = G / np.linalg.norm(G, axis=-1, keepdims=True)
    np.testing.assert_allclose(_rot_back(obs, "grad_dir"), gdir, atol=1e-5)
    theta, dist = shape.closest(pos)
    np.testing.assert_allclose(_rot_back(obs, "to_curve"), shape.efd(theta) - pos, atol=1e-5)
    np.testing.assert_allclose(np.abs(obs[..., 13]), dist, atol=1e-5)
    # neighbours: robot-frame relative positions rotate back to world differences
    nb = core.nb
    np.testing.assert_allclose(_rot_back(obs, "nb0_rel"), nb.rel[:, :, 0], atol=1e-5)
    np.testing.assert_allclose(_rot_back(obs, "nb1_rel"), nb.rel[:, :, 1], atol=1e-5)
    np.testing.assert_array_equal(obs[..., OBS_INDEX["nb_mask"]], nb.mask)
    # the last applied control, normalised
    np.testing.assert_array_equal(obs[..., OBS_INDEX["control"]], core.control.astype(np.float32))


def test_unicycle_step_is_the_dynamics_module():
    cfg = TaskConfig(n_robots=4)
    core = FormationCore(cfg, 2)
    core.reset(_rngs(3, 2))
    before = core.pose.copy()
    a = np.random.default_rng(0).uniform(-1, 1, (2, 4, 2))
    core.step(a)
    expect = unicycle_step(before, a * cfg.action_scale, cfg.dt, cfg.limits.v_max, cfg.limits.w_max)
    np.testing.assert_array_equal(core.pose, expect)


def test_point_robots_keep_heading_zero_and_saturate_speed():
    cfg = TaskConfig(n_robots=3, dynamics="point")
    core = FormationCore(cfg, 1)
    core.reset(_rngs(0, 1))
    p0 = core.pose[..., :2].copy()
    core.step(np.ones((1, 3, 2)))
    assert np.all(core.pose[..., 2] == 0.0)
    step = np.linalg.norm(core.pose[..., :2] - p0, axis=-1)
    np.testing.assert_allclose(step, cfg.limits.v_max * cfg.dt)
    np.testing.assert_allclose(np.linalg.norm(core.control, axis=-1), 1.0)


def test_single_robot_start_and_arena_wall():
    cfg = TaskConfig.from_kwargs(n_robots=1, spawn_positions=((2.5, -2.0),), arena_half_size=2.6)
    core = FormationCore(cfg, 1)
    core.reset(_rngs(0, 1))
    np.testing.assert_array_equal(core.pose[0, 0, :2], [2.5, -2.0])
    assert not core.nb.mask.any()
    for _ in range(60):  # drive into the wall: clamped, never outside the arena
        core.step(np.array([[[1.0, 0.0]]]))
    assert np.all(np.abs(core.pose[..., :2]) <= 2.6)


def test_spawn_respects_min_separation_and_region():
    cfg = TaskConfig.from_kwargs(n_robots=50, spawn=((-0.5, -0.5), (0.5, 0.5)))
    core = FormationCore(cfg, 4)
    core.reset(_rngs(0, 4))
    pos = core.pose[..., :2]
    assert np.all(pos >= -0.5) and np.all(pos <= 0.5)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) + np.eye(50) * 9
    assert d.min() >= cfg.min_separation
    with pytest.raises(ValueError, match="cannot place"):
        FormationCore(TaskConfig.from_kwargs(n_robots=50, spawn=((0, 0), (0.1, 0.1))), 1)


def test_tracking_target_latches_and_advances():
    cfg = TaskConfig.from_kwargs(
        shape="circle", n_robots=1, spawn_positions=((1.0, 0.0),), spawn_heading=np.pi / 2
    )
    core = FormationCore(cfg, 1)
    core.reset(_rngs(0, 1))
    assert core.latched[0, 0]
    phase0 = core.phase[0, 0]
    core.step(np.zeros((1, 1, 2)))
    advanced = np.angle(np.exp(1j * (core.phase[0, 0] - phase0)))  # modulo 2π
    assert advanced == pytest.approx(cfg.tracking_rate * cfg.dt)
    np.testing.assert_allclose(core.target[0, 0], core.shapes[0].efd(core.phase[0, 0]))
    assert core.obs[0, 0, 24] == 1.0


def test_reset_subset_leaves_other_swarms_alone():
    cfg = TaskConfig(n_robots=5)
    core = FormationCore(cfg, 3)
    rngs = _rngs(0, 3)
    core.reset(rngs)
    core.step(np.full((3, 5, 2), 0.3))
    pose = core.pose.copy()
    obs = core.obs.copy()
    core.reset(rngs, [1])
    np.testing.assert_array_equal(core.pose[[0, 2]], pose[[0, 2]])
    np.testing.assert_array_equal(core.obs[[0, 2]], obs[[0, 2]])
    assert core.t.tolist() == [1, 0, 1]


def test_batched_equals_single_swarms():
    """Swarm b of a batch equals a one-swarm core with swarm b's generator and actions."""
    cfg = TaskConfig(n_robots=6, max_cycles=30)
    B = 4
    batch = FormationCore(cfg, B)
    batch.reset(_rngs(10, B))
    singles = [FormationCore(cfg, 1) for _ in range(B)]
    for b, s in enumerate(singles):
        s.reset(_rngs(10 + b, 1))
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1.2, 1.2, (B, 6, 2))
        res = batch.step(a)
        for b, s in enumerate(singles):
            r1 = s.step(a[b : b + 1])
            np.testing.assert_array_equal(r1.obs[0], res.obs[b])
            np.testing.assert_array_equal(r1.reward[0], res.reward[b])
            for k in r1.terms:
                np.testing.assert_array_equal(r1.terms[k][0], res.terms[k][b])
    assert res.truncated.all()


def test_shape_sampler_gives_each_swarm_its_own_shape():
    from formation_env.shapes import get_shape

    names = ["circle", "ellipse", "star"]

    def sampler(rng: np.random.Generator):
        return get_shape(names[int(rng.integers(len(names)))])

    cfg = TaskConfig(n_robots=3, shape_sampler=sampler)
    core = FormationCore(cfg, 6)
    core.reset(_rngs(0, 6))
    assert len({s.name for s in core.shapes}) > 1
    core.step(np.zeros((6, 3, 2)))
    for b, s in enumerate(core.shapes):
        _, d = s.closest(core.pose[b, :, :2])
        np.testing.assert_allclose(core.curve_dist[b], d)
    with pytest.raises(ValueError, match="Shape"):
        bad = FormationCore(TaskConfig(n_robots=3, shape_sampler=lambda rng: "circle"), 1)
        bad.reset(_rngs(0, 1))


def test_step_before_reset_raises():
    core = FormationCore(TaskConfig(n_robots=2), 1)
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.zeros((1, 2, 2)))


SOAK_CONFIGS = [
    {"n_robots": 6, "shape": "star", "dynamics": "unicycle"},
    {"n_robots": 6, "shape": "star", "dynamics": "point"},
    {"n_robots": 5, "shape": "ellipse", "dynamics": "unicycle"},
    {"n_robots": 2, "shape": "heart", "dynamics": "point"},
    {"n_robots": 50, "shape": "spiky_star", "dynamics": "unicycle"},
    {"n_robots": 1, "shape": "lshape", "dynamics": "unicycle", "arena_half_size": 3.0},
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "kwargs", SOAK_CONFIGS, ids=lambda k: f"{k['shape']}-{k['dynamics']}-N{k['n_robots']}"
)
def test_soak_random_actions_stay_finite_and_bounded(kwargs):
    """≥ 1e5 robot-steps of random (and out-of-range) actions per configuration."""
    cfg = TaskConfig.from_kwargs(max_cycles=100_000, **kwargs)
    n = cfg.n_robots
    B = max(1, 256 // n)  # ~400 steps per swarm: robots reach the walls and the far field
    steps = int(np.ceil(1.0e5 / (B * n)))
    core = FormationCore(cfg, B)
    core.reset(_rngs(0, B))
    low, high = obs_bounds(cfg)
    rng = np.random.default_rng(0)
    hold = rng.uniform(-1, 1, (B, n, 2))
    for k in range(steps):
        if k % 10 == 0:  # persistent commands push robots to the walls and the far field
            hold = rng.uniform(-3, 3, (B, n, 2))
        res = core.step(hold + 0.3 * rng.standard_normal((B, n, 2)))
        assert res.obs.dtype == np.float32
        assert np.all(np.isfinite(res.obs)) and np.all(np.isfinite(res.reward))
        assert np.all(res.obs >= low) and np.all(res.obs <= high)
        assert np.all(res.reward <= 0.0)
    assert steps * B * n >= 1e5
    np.testing.assert_array_equal(core.pose[..., 2], wrap_angle(core.pose[..., 2]))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_robots": 6},
        {"n_robots": 2, "dynamics": "point"},
        {"n_robots": 1},
        {"n_robots": 50, "reward_weights": {"collision": 1.0, "effort": 0.5, "tracking": 2.0}},
        {
            "n_robots": 80,
            "reward_weights": {"geometric": 1.0, "precision": 1.0, "proximity": 3.0},
            "spawn": {"low": (-0.3, -0.3), "high": (0.3, 0.3), "min_separation": 0.0},
        },
    ],
    ids=["N6", "N2-point", "N1", "N50-all-terms", "N80-learning-terms"],
)
def test_fused_kernel_equals_numpy_reference(kwargs):
    cfg = TaskConfig.from_kwargs(**{"spawn": ((-1, -1), (1, 1)), **kwargs})
    core = FormationCore(cfg, 3)
    core.reset(_rngs(0, 3))
    rng = np.random.default_rng(0)
    for _ in range(40):
        core.step(rng.uniform(-1, 1, (3, cfg.n_robots, 2)))
    obs, reward = core.obs.copy(), core.reward.copy()
    terms = {k: v.copy() for k, v in core.terms.items()}
    want_terms, want_reward = oracle_terms(core)
    np.testing.assert_allclose(obs, oracle_observation(core), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(reward, want_reward, rtol=1e-12, atol=1e-12)
    for k in terms:
        np.testing.assert_allclose(terms[k], want_terms[k], rtol=1e-12, atol=1e-12)


def test_kernel_layout_matches_obs_index():
    """The kernel writes fixed indices; they must be the layout's."""
    expect = {
        "cos_heading": 0, "sin_heading": 1, "control": 2, "position": 4, "F": 6, "grad_dir": 7,
        "to_curve": 9, "tangent": 11, "signed_distance": 13, "nb0_rel": 14, "nb0_error": 16,
        "nb1_rel": 17, "nb1_error": 19, "nb_mask": 20, "to_target": 22, "latched": 24,
    }  # fmt: skip
    expect.update(ring_ahead_error=25, ring_behind_error=26, ring_head=27, ring_tail=28)
    expect.update(frame_velocity=29)
    assert {k: v.start for k, v in OBS_INDEX.items()} == expect


def test_swarm_means_equal_numpy_reductions():
    from formation_env.core.reductions import swarm_means

    rng = np.random.default_rng(5)
    B, N = 7, 13
    dist, se, reward = (rng.uniform(0, 2, (B, N)) for _ in range(3))
    inf = rng.uniform(size=(B, N)) < 0.7
    inf[2] = True
    terms = tuple(rng.normal(size=(B, N)) for _ in range(5))
    geo = rng.normal(size=(B, N, 4))  # a strided column, as the fused step's buffer gives
    means, all_in = swarm_means(geo[..., 1], se, inf, terms, reward)
    want = np.stack([*(t.mean(1) for t in terms), geo[..., 1].mean(1), se.mean(1),
                     inf.mean(1), reward.mean(1)], axis=1)  # fmt: skip
    np.testing.assert_allclose(means, want, rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(all_in, inf.all(1))
    with pytest.raises(ValueError, match="at least one robot"):
        empty = np.empty((2, 0))
        swarm_means(empty, empty, np.empty((2, 0), bool), (), empty)


@pytest.mark.parametrize("shape_bn", [(3, 6), (700, 5), (2, 70)])
def test_fused_step_means_equal_swarm_means(shape_bn):
    """The means the fused step computes in its own pass (serial and threaded) are those of
    the standalone reduction over the same step's arrays, bit for bit."""
    B, N = shape_bn
    core = FormationCore(TaskConfig(n_robots=N), num_swarms=B)
    core.reset([np.random.default_rng(s) for s in range(B)])
    rng = np.random.default_rng(1)
    for _ in range(3):
        core.step(rng.uniform(-1, 1, (B, N, 2)))
    got, got_all = core.swarm_means()
    assert core._means_cache is not None  # the fused step's own
    want, want_all = reduced_means(core)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_all, want_all)
    np.testing.assert_allclose(core.mean_reward(), core.reward.mean(axis=1), rtol=1e-13)
    # a partial reset computes the reset swarm's through the same kernel, and keeps the
    # others' rows
    core.reset([np.random.default_rng(9 + s) for s in range(B)], np.array([0]))
    again, again_all = core.swarm_means()
    np.testing.assert_array_equal(again[1:], got[1:])
    want, want_all = reduced_means(core)
    np.testing.assert_array_equal(again, want)
    np.testing.assert_array_equal(again_all, want_all)
    np.testing.assert_allclose(core.mean_reward(), core.reward.mean(axis=1), rtol=1e-13)


def test_advance_phase_latches_within_tolerance_and_then_advances_and_wraps() -> None:
    """The phase-2 latch of both step paths against its closed form."""
    from formation_env.core.assembly import advance_phases

    two_pi = 2.0 * np.pi
    latched = np.array([[True, True, False, False, False]])
    phase = np.array([[1.0, two_pi - 0.05, 0.0, 0.0, 0.0]])
    dist = np.array([[0.5, 0.5, 0.01, 0.02, 0.03]])  # tolerance 0.02 below
    theta = np.array([[9.0, 9.0, 2.5, 3.5, 4.5]])
    got_phase, got_latched = advance_phases(latched, phase, dist, theta, 0.1, 0.02)
    np.testing.assert_array_equal(got_latched, [[True, True, True, True, False]])
    np.testing.assert_allclose(got_phase, [[1.1, 0.05, 2.5, 3.5, 0.0]], atol=1e-12)

"""The fused numba step equals the numpy reference path of the core (a guard of the fast path).

The reference (``ReferenceCore(...)``) is the straightforward numpy step built
from :mod:`formation_env.dynamics`, :mod:`formation_env.neighbors` and ``Shape``'s methods.
Both cores are put into the same random states (positions inside and outside the arena,
random headings, random latches and phases) and stepped with the same random, partly
out-of-range actions; every float64 output must agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_env.config import TaskConfig
from formation_env.core.sim import FormationCore
from tests.reference_core import ReferenceCore

TOL = 1e-9


def _pair(kwargs: dict, B: int) -> tuple[FormationCore, FormationCore]:
    cfg = TaskConfig.from_kwargs(**kwargs)
    fast = FormationCore(cfg, B)
    ref = ReferenceCore(cfg, B)
    for core in (fast, ref):
        core.reset([np.random.default_rng(s) for s in range(B)])
    return fast, ref


def _randomise(rng: np.random.Generator, cores: tuple[FormationCore, ...]) -> None:
    B, N = cores[0].B, cores[0].N
    lim = cores[0].config.arena_half_size
    pose = np.concatenate(
        [rng.uniform(-1.1 * lim, 1.1 * lim, (B, N, 2)), rng.uniform(-np.pi, np.pi, (B, N, 1))],
        axis=-1,
    )
    if cores[0].config.dynamics == "point":
        pose[..., 2] = 0.0
    latched = rng.random((B, N)) < 0.3
    phase = rng.uniform(0, 2 * np.pi, (B, N))
    for core in cores:
        core.pose = pose.copy()
        core.latched = latched.copy()
        core.phase = phase.copy()


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL, err_msg=what)


@pytest.mark.parametrize(
    ("kwargs", "B"),
    [
        ({"n_robots": 6}, 4),
        ({"n_robots": 2, "dynamics": "point"}, 3),
        ({"n_robots": 1}, 2),
        ({"n_robots": 50, "reward_weights": {"collision": 1, "effort": 0.5, "tracking": 2}}, 2),
        ({"n_robots": 300, "robot_radius": 0.01, "sensing_radius": 0.3}, 1),  # cell list
        ({"n_robots": 120, "shape": "ellipse", "dynamics": "point"}, 2),  # cell list, B > 1
        ({"n_robots": 5}, 70),  # brute force in SIMD over swarms: two lane groups
        ({"n_robots": 80, "dynamics": "point"}, 16),  # batched brute force above N = 64
        ({"n_robots": 5}, 500),  # threaded: chunk edges cut swarms
    ],
    ids=[
        "N6",
        "N2-point",
        "N1",
        "N50-all-terms",
        "N300-cells",
        "N120-cells-B2",
        "N5-B70",
        "N80-B16-brute",
        "N5-B500-threads",
    ],
)
def test_fused_step_equals_reference(kwargs: dict, B: int) -> None:
    fast, ref = _pair(kwargs, B)
    rng = np.random.default_rng(7)
    for k in range(4):
        if k % 2 == 0:
            _randomise(rng, (fast, ref))
        action = rng.uniform(-1.5, 1.5, (B, fast.N, 2))
        rf = fast.step(action)
        rr = ref.step(action)
        for name in (
            "pose",
            "control",
            "F",
            "G",
            "curve_dist",
            "curve_point",
            "tangent",
            "target",
            "phase",
        ):
            _close(getattr(fast, name), getattr(ref, name), name)
        dth = np.angle(np.exp(1j * (fast.theta_c - ref.theta_c)))
        _close(dth, np.zeros_like(dth), "theta_c")
        np.testing.assert_array_equal(fast.latched, ref.latched)
        np.testing.assert_array_equal(fast.nb.mask, ref.nb.mask)
        np.testing.assert_array_equal(fast.nb.index, ref.nb.index)
        _close(fast.nb.rel, ref.nb.rel, "nb.rel")
        _close(fast.nb.dist, ref.nb.dist, "nb.dist")
        _close(rf.reward, rr.reward, "reward")
        for term in rr.terms:
            _close(rf.terms[term], rr.terms[term], term)
        np.testing.assert_allclose(rf.obs, rr.obs, rtol=1e-6, atol=1e-6)
        _close(fast.spring_error(), ref.spring_error(), "spring_error")
        np.testing.assert_array_equal(fast.in_formation(), ref.in_formation())
        np.testing.assert_array_equal(rf.truncated, rr.truncated)


def test_fast_step_returns_fresh_arrays() -> None:
    """No returned array may share memory with one returned earlier."""
    fast, _ = _pair({"n_robots": 6}, 2)
    a = np.zeros((2, 6, 2))
    r1 = fast.step(a)
    pose1 = fast.pose
    r2 = fast.step(a)
    assert not np.shares_memory(r1.obs, r2.obs)
    assert not np.shares_memory(r1.reward, r2.reward)
    assert not np.shares_memory(pose1, fast.pose)


def test_output_buffers_are_reused_only_when_unreferenced() -> None:
    """The fused step recycles an output set only once nothing refers to it: arrays (and
    views, and the vector env's info dicts) that a caller keeps never change."""
    from formation_env.envs.vector_env import FormationVectorEnv

    env = FormationVectorEnv(num_envs=3, n_robots=6, max_cycles=1000)
    env.reset(seed=0)
    rng = np.random.default_rng(1)

    def step():
        return env.step(rng.uniform(-1, 1, (3, 12)).astype(np.float32))

    kept_obs, _, _, _, kept_info = step()
    kept_view = env.core.curve_dist[1]  # a view into the geometry buffer
    snapshot = (kept_obs.copy(), kept_info["distance_to_curve"].copy(), kept_view.copy())
    addresses = set()
    for _ in range(6):
        obs = step()[0]
        addresses.add(obs.__array_interface__["data"][0])
        del obs
    np.testing.assert_array_equal(kept_obs, snapshot[0])
    np.testing.assert_array_equal(kept_info["distance_to_curve"], snapshot[1])
    np.testing.assert_array_equal(kept_view, snapshot[2])
    assert kept_obs.__array_interface__["data"][0] not in addresses
    # with nothing kept, the steps alternate between the pooled sets (no new memory)
    assert len(addresses) <= 2


@pytest.mark.parametrize("n", [30, 100], ids=["brute", "cells"])
def test_neighbour_ties_go_to_the_lower_index(n: int) -> None:
    """Robots on a square lattice: every robot has up to four neighbours at exactly the
    same distance, and both paths must pick the same two (the lowest indices)."""
    fast, ref = _pair({"n_robots": n, "dynamics": "point", "robot_radius": 0.01}, 2)
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.divmod(np.arange(n), side), axis=-1).astype(float)  # (n, 2)
    rng = np.random.default_rng(4)
    pose = np.zeros((2, n, 3))
    pose[0, :, :2] = 0.25 * ij - 1.0  # exact binary fractions: the ties are exact
    pose[1, :, :2] = 0.25 * ij[rng.permutation(n)] - 1.0  # the same lattice, indices shuffled
    for core in (fast, ref):
        core.pose = pose.copy()
    zero = np.zeros((2, n, 2))  # point robots that do not move keep the exact lattice
    fast.step(zero)
    ref.step(zero)
    np.testing.assert_array_equal(fast.pose, ref.pose)
    np.testing.assert_array_equal(fast.nb.index, ref.nb.index)
    np.testing.assert_array_equal(fast.nb.mask, ref.nb.mask)
    # and the reference really has ties to break: a robot with two neighbours at one distance
    d = ref.nb.dist
    assert np.any(d[..., 0] == d[..., 1])

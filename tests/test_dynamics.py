"""Tests of formation_env.dynamics (eq. (6), (16)) and formation_env.neighbors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env import dynamics as dyn
from formation_env.neighbors import NO_NEIGHBOR_DISTANCE, two_nearest

# ----------------------------------------------------------------------------- angles


def test_wrap_angle_interval() -> None:
    a = np.linspace(-20.0, 20.0, 4001)
    w = dyn.wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert dyn.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert dyn.wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert dyn.wrap_angle(3 * np.pi) == pytest.approx(np.pi)


# ----------------------------------------------------------------------------- point


def test_point_step_exact_and_saturated() -> None:
    pos = np.zeros((2, 3, 2))
    vel = np.zeros((2, 3, 2))
    vel[..., 0] = 0.5
    out = dyn.point_step(pos, vel, 0.1, v_max=1.0)
    assert np.allclose(out[..., 0], 0.05) and np.allclose(out[..., 1], 0.0)
    fast = np.array([3.0, 4.0])
    step = dyn.point_step(np.zeros(2), fast, 1.0, v_max=1.0)
    assert np.linalg.norm(step) == pytest.approx(1.0)
    assert np.allclose(step / np.linalg.norm(step), fast / 5.0)  # direction kept
    assert np.allclose(dyn.point_step(np.zeros(2), fast, 1.0, v_max=None), fast)
    assert np.allclose(dyn.point_step(np.zeros(2), fast, 1.0, v_max=math.inf), fast)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(pos=[np.nan, 0.0], vel=[0.0, 0.0], dt=0.1),
        dict(pos=[0.0, 0.0], vel=[np.inf, 0.0], dt=0.1),
        dict(pos=[0.0, 0.0, 0.0], vel=[0.0, 0.0], dt=0.1),
        dict(pos=[0.0, 0.0], vel=[0.0, 0.0], dt=0.0),
        dict(pos=[0.0, 0.0], vel=[0.0, 0.0], dt=-1.0),
        dict(pos=[0.0, 0.0], vel=[0.0, 0.0], dt=0.1, v_max=-1.0),
        dict(pos=np.zeros((3, 2)), vel=np.zeros((4, 2)), dt=0.1),
    ],
)
def test_point_step_bad_input(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        dyn.point_step(**kwargs)


# ----------------------------------------------------------------------------- unicycle


def test_unicycle_straight_line() -> None:
    pose = np.array([1.0, 2.0, 0.3])
    out = dyn.unicycle_step(pose, [0.5, 0.0], 0.2)
    assert np.allclose(out, [1.0 + 0.1 * np.cos(0.3), 2.0 + 0.1 * np.sin(0.3), 0.3])


def test_unicycle_circle_closed_form() -> None:
    """Constant (v, w): the robot runs on the circle of radius v/w, exactly."""
    v, w, dt = 0.8, 1.3, 0.05
    x0, y0, th0 = 0.2, -0.4, 0.7
    r = v / w
    cx, cy = x0 - r * np.sin(th0), y0 + r * np.cos(th0)
    pose = np.array([x0, y0, th0])
    for k in range(1, 301):
        pose = dyn.unicycle_step(pose, [v, w], dt, v_max=None, w_max=None)
        th = th0 + w * k * dt
        expect = [cx + r * np.sin(th), cy - r * np.cos(th)]
        assert np.allclose(pose[:2], expect, atol=1e-11)
        assert pose[2] == pytest.approx(float(dyn.wrap_angle(th)), abs=1e-11)


def test_unicycle_small_omega_limit_and_rk4() -> None:
    pose = np.array([[0.0, 0.0, 1.0]])
    straight = dyn.unicycle_step(pose, [[1.0, 0.0]], 0.05)
    tiny = dyn.unicycle_step(pose, [[1.0, 1e-12]], 0.05)
    assert np.allclose(straight, tiny, atol=1e-12)
    rng = np.random.default_rng(1)
    poses = rng.uniform(-1, 1, (50, 3))
    u = rng.uniform(-1, 1, (50, 2)) * [1.0, 3.0]
    exact = dyn.unicycle_step(poses, u, 0.05)
    rk4 = dyn.unicycle_rk4_step(poses, u, 0.05)
    assert np.allclose(exact, rk4, atol=1e-8)


def test_unicycle_saturation_and_wrap() -> None:
    u = dyn.saturate_unicycle([[5.0, -9.0], [-0.2, 0.1]], 1.0, 3.0)
    assert np.allclose(u, [[1.0, -3.0], [-0.2, 0.1]])
    pose = dyn.unicycle_step([0.0, 0.0, 3.1], [0.0, 3.0], 0.1, 1.0, 3.0)
    assert -np.pi < pose[2] <= np.pi
    assert pose[2] == pytest.approx(float(dyn.wrap_angle(3.4)))
    # the clipped input is what is integrated
    a = dyn.unicycle_step([0.0, 0.0, 0.0], [10.0, 0.0], 0.1, 1.0, 3.0)
    assert a[0] == pytest.approx(0.1)


def test_unicycle_batch_shapes_and_errors() -> None:
    pose = np.zeros((4, 5, 3))
    u = np.ones((4, 5, 2))
    assert dyn.unicycle_step(pose, u, 0.05).shape == (4, 5, 3)
    with pytest.raises(ValueError, match="pose"):
        dyn.unicycle_step(np.zeros((4, 5, 2)), u, 0.05)
    with pytest.raises(ValueError, match="NaN"):
        dyn.unicycle_step(pose, np.full((4, 5, 2), np.nan), 0.05)
    with pytest.raises(ValueError, match="w_max"):
        dyn.unicycle_step(pose, u, 0.05, 1.0, 0.0)


def test_defaults_are_sane() -> None:
    assert 0 < dyn.DEFAULT_DT <= 0.1
    assert dyn.DEFAULT_V_MAX > 0 and dyn.DEFAULT_W_MAX > 0


# ----------------------------------------------------------------------------- neighbors


def _reference_two_nearest(pos: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    n = pos.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return np.sort(d, axis=-1)[..., :2]


@pytest.mark.parametrize("n", [3, 6, 60, 250])
def test_two_nearest_brute_and_cells_agree(n: int) -> None:
    rng = np.random.default_rng(n)
    pos = rng.uniform(-2, 2, (3, n, 2))
    ref = _reference_two_nearest(pos)
    for method in ("brute", "cells", "auto"):
        nb = two_nearest(pos, method=method)
        assert nb.index.shape == (3, n, 2) and nb.index.dtype == np.int64
        assert np.allclose(nb.dist, ref)
        b = np.arange(3)[:, None, None]
        assert np.allclose(nb.rel, pos[b, nb.index] - pos[:, :, None, :])
        assert nb.mask.all()
        assert np.all(nb.index != np.arange(n)[None, :, None])


@pytest.mark.parametrize("n", [9, 30, 200])
def test_two_nearest_ties_go_to_the_lower_index(n: int) -> None:
    """On an exact lattice (binary fractions) interior robots have four neighbours at
    one distance; every method must return the two lowest indices, as a brute-force
    lexicographic (distance, index) order does. Coincident robots are ties too."""
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.divmod(np.arange(n), side), axis=-1).astype(float)
    rng = np.random.default_rng(n)
    pos = np.stack([0.25 * ij, 0.25 * ij[rng.permutation(n)]])  # (2, n, 2)
    pos[1, :4] = pos[1, 4]  # five coincident robots
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    d[:, np.arange(n), np.arange(n)] = np.inf
    want = np.stack([np.lexsort((np.arange(n), row))[:2] for sw in d for row in sw])
    for method in ("brute", "cells"):
        got = two_nearest(pos, method=method).index.reshape(-1, 2)
        np.testing.assert_array_equal(got, want, err_msg=method)


def test_two_nearest_small_swarms() -> None:
    one = two_nearest(np.zeros((2, 1, 2)))
    assert not one.mask.any()
    assert np.all(one.index == 0) and np.all(one.rel == 0)
    assert np.all(one.dist == NO_NEIGHBOR_DISTANCE)
    two = two_nearest(np.array([[[0.0, 0.0], [0.3, 0.4]]]))
    assert two.mask[0, :, 0].all() and not two.mask[0, :, 1].any()
    assert np.allclose(two.dist[0, :, 0], 0.5)
    assert np.allclose(two.rel[0, 0, 0], [0.3, 0.4]) and np.allclose(two.rel[0, 1, 0], [-0.3, -0.4])


def test_two_nearest_sensing_radius_and_coincidence() -> None:
    pos = np.array([[[0.0, 0.0], [0.1, 0.0], [1.0, 0.0]]])
    nb = two_nearest(pos, sensing_radius=0.5)
    assert nb.mask[0, 0].tolist() == [True, False]
    assert nb.dist[0, 0, 1] == NO_NEIGHBOR_DISTANCE and np.all(nb.rel[0, 0, 1] == 0)
    assert not nb.mask[0, 2].any()
    same = np.zeros((1, 5, 2))
    for method in ("brute", "cells"):
        nb = two_nearest(same, method=method)
        assert np.all(np.isfinite(nb.rel)) and np.all(nb.dist == 0) and nb.mask.all()
        assert np.all(nb.index != np.arange(5)[None, :, None])


@pytest.mark.parametrize(
    "pos", [np.zeros((5, 2)), np.zeros((1, 5, 3)), np.full((1, 3, 2), np.nan), np.zeros((1, 0, 2))]
)
def test_two_nearest_bad_input(pos: np.ndarray) -> None:
    with pytest.raises(ValueError):
        two_nearest(pos)


def test_two_nearest_bad_options() -> None:
    with pytest.raises(ValueError, match="method"):
        two_nearest(np.zeros((1, 3, 2)), method="octree")  # type: ignore[arg-type]
    with pytest.deprecated_call(match="cells"):
        old = two_nearest(np.eye(3, 2)[None], method="kdtree")
    np.testing.assert_array_equal(old.index, two_nearest(np.eye(3, 2)[None]).index)
    with pytest.raises(ValueError, match="sensing_radius"):
        two_nearest(np.zeros((1, 3, 2)), sensing_radius=-1.0)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    st.integers(min_value=1, max_value=12),
    st.integers(min_value=0, max_value=2**31 - 1),
    st.booleans(),
)
def test_two_nearest_property(n: int, seed: int, cluster: bool) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (2, n, 2))
    if cluster and n >= 2:
        pos[:, 1] = pos[:, 0]  # coinciding robots
    for method in ("brute", "cells"):
        nb = two_nearest(pos, method=method)
        assert np.all(np.isfinite(nb.rel)) and np.all(np.isfinite(nb.dist))
        assert np.all(nb.mask.sum(axis=-1) == min(n - 1, 2))
        assert np.all(nb.dist[..., 0] <= nb.dist[..., 1] + 1e-12)


def test_wrap_angle_rejects_non_finite() -> None:
    for bad in (np.nan, np.inf, [0.0, -np.inf]):
        with pytest.raises(ValueError, match="NaN or inf"):
            dyn.wrap_angle(bad)

"""The compiled robot dynamics (formation_env.dynamics) against the plain-numpy oracle.

Bit for bit: the compiled per-robot functions evaluate the same IEEE operations in the
same order as the numpy formulas (the sinc as ``np.sinc`` computes it, the wrap as
``np.mod``), and the fused step runs them too, so the two step paths agree exactly.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from numpy_oracle import (
    oracle_point_step,
    oracle_saturate_speed,
    oracle_saturate_unicycle,
    oracle_unicycle_step,
    oracle_wrap_angle,
)

from formation_env import dynamics as dyn

LIMITS = [(1.0, 3.0), (0.5, math.inf), (math.inf, math.inf)]


def _bits(a: np.ndarray) -> np.ndarray:
    """The float64 bit patterns (so that -0.0 and 0.0 differ)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _assert_bits(got: np.ndarray, want: np.ndarray) -> None:
    assert np.shape(got) == np.shape(want)
    np.testing.assert_array_equal(_bits(got), _bits(want))


def _unicycle_cases(rng: np.random.Generator, lead: tuple[int, ...]):
    n = int(np.prod(lead, dtype=np.int64))
    pose = rng.uniform(-3.0, 3.0, (n, 3))
    pose[:, 2] = rng.uniform(-math.pi, math.pi, n)
    u = rng.uniform(-4.0, 4.0, (n, 2))
    u[::3, 1] = 0.0  # straight lines: the sinc's 0/0
    u[1::5, 1] = -0.0
    # headings at and across the wrap
    edge = np.array([math.pi, -math.pi, np.nextafter(math.pi, 0.0), 3.1, -3.1, 0.0])
    pose[: min(n, 6), 2] = edge[: min(n, 6)]
    return pose.reshape(lead + (3,)), u.reshape(lead + (2,))


@pytest.mark.parametrize("lead", [(), (7,), (5, 9), (64, 6)])
@pytest.mark.parametrize("limits", LIMITS)
def test_unicycle_step_equals_the_oracle_bit_for_bit(lead: tuple, limits: tuple) -> None:
    rng = np.random.default_rng(len(lead))
    pose, u = _unicycle_cases(rng, lead)
    v_max, w_max = limits
    for dt in (0.05, 0.3):
        got = dyn.unicycle_step(pose, u, dt, v_max, w_max)
        _assert_bits(got, oracle_unicycle_step(pose, u, dt, v_max, w_max))
    # None is the same as inf
    none = dyn.unicycle_step(pose, u, 0.05, None, None)
    _assert_bits(none, oracle_unicycle_step(pose, u, 0.05, math.inf, math.inf))


def test_unicycle_step_wraps_at_pi() -> None:
    """Headings that end exactly on ±π or cross it land in (−π, π] as the oracle's."""
    th = np.array([math.pi, -math.pi, 3.1, -3.1, math.pi - 0.05, -math.pi + 0.05])
    pose = np.stack([np.zeros(6), np.zeros(6), th], axis=-1)
    u = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 3.0], [1.0, -3.0], [0.0, 1.0], [0.0, -1.0]])
    got = dyn.unicycle_step(pose, u, 0.05)
    _assert_bits(got, oracle_unicycle_step(pose, u, 0.05, 1.0, 3.0))
    assert np.all(got[:, 2] > -math.pi) and np.all(got[:, 2] <= math.pi)
    assert got[1, 2] == math.pi  # -π maps to π


def test_unicycle_step_broadcasts_pose_and_inputs() -> None:
    rng = np.random.default_rng(3)
    pose = rng.uniform(-1.0, 1.0, (6, 3))
    u = rng.uniform(-2.0, 2.0, (4, 6, 2))
    got = dyn.unicycle_step(pose, u, 0.05)
    assert got.shape == (4, 6, 3)
    _assert_bits(got, oracle_unicycle_step(pose, u, 0.05, 1.0, 3.0))
    one_u = dyn.unicycle_step(rng.uniform(-1, 1, (3, 6, 3)), [0.5, 0.2], 0.05)
    assert one_u.shape == (3, 6, 3)


@pytest.mark.parametrize("lead", [(), (7,), (5, 9)])
@pytest.mark.parametrize("v_max", [1.0, 0.3, math.inf])
def test_point_step_equals_the_oracle_bit_for_bit(lead: tuple, v_max: float) -> None:
    rng = np.random.default_rng(7)
    pos = rng.uniform(-3.0, 3.0, lead + (2,))
    vel = rng.uniform(-2.0, 2.0, lead + (2,))
    if lead:
        vel.reshape(-1, 2)[0] = 0.0  # zero speed: no 0/0
    _assert_bits(dyn.point_step(pos, vel, 0.05, v_max), oracle_point_step(pos, vel, 0.05, v_max))
    _assert_bits(dyn.saturate_speed(vel, v_max), oracle_saturate_speed(vel, v_max))
    # a velocity broadcast over more leading dimensions than the positions
    wide = rng.uniform(-2.0, 2.0, (3,) + lead + (2,))
    _assert_bits(dyn.point_step(pos, wide, 0.05, v_max), oracle_point_step(pos, wide, 0.05, v_max))


@pytest.mark.parametrize("limits", LIMITS)
def test_saturate_unicycle_equals_the_oracle(limits: tuple) -> None:
    u = np.random.default_rng(1).uniform(-5.0, 5.0, (3, 4, 2))
    u[0, 0] = [-0.0, 0.0]
    _assert_bits(dyn.saturate_unicycle(u, *limits), oracle_saturate_unicycle(u, *limits))


def test_wrap_angle_equals_the_oracle() -> None:
    rng = np.random.default_rng(2)
    a = np.concatenate(
        [[math.pi, -math.pi, 0.0, -0.0, 3 * math.pi, -3 * math.pi, 1e300, -1e300],
         rng.uniform(-50.0, 50.0, 10_000)]
    )  # fmt: skip
    _assert_bits(dyn.wrap_angle(a), oracle_wrap_angle(a))
    _assert_bits(dyn.wrap_angle(a.reshape(2, -1)), oracle_wrap_angle(a.reshape(2, -1)))
    scalar = dyn.wrap_angle(-math.pi)
    assert np.ndim(scalar) == 0 and scalar == math.pi


@numba.njit
def _updates(pose, u, dt):
    out = np.empty((pose.shape[0], 5))
    for q in range(pose.shape[0]):
        r = dyn.unicycle_update(pose[q, 0], pose[q, 1], pose[q, 2], u[q, 0], u[q, 1], dt)
        out[q, 0] = r.x
        out[q, 1] = r.y
        out[q, 2] = r.theta
        out[q, 3] = r.cos_theta
        out[q, 4] = r.sin_theta
    return out


def test_unicycle_update_heading_cos_sin() -> None:
    """The cosine and sine the fused step's observation uses: those of the new heading up
    to round-off. Why 1e-15 and not bits: they come by angle addition from
    ``mid + z``, which differs from the rounded (and wrapped) heading by a few ulp of π
    (4.4e-16 each), not from libm on the heading itself."""
    pose, u = _unicycle_cases(np.random.default_rng(5), (500,))
    u = dyn.saturate_unicycle(u, math.inf, 10.0)
    out = _updates(pose, u, 0.05)
    _assert_bits(out[:, :3], oracle_unicycle_step(pose, u, 0.05, math.inf, math.inf))
    np.testing.assert_allclose(out[:, 3], np.cos(out[:, 2]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(out[:, 4], np.sin(out[:, 2]), rtol=0, atol=1e-15)

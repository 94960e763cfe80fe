"""The fused step's scalar helpers against the functions they replace."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from numpy_oracle import oracle_brute_pairs

from formation_env.core.fast import _nb_brute, uses_cell_list
from formation_env.dynamics import _SMALL_ANGLE, _cos_small
from formation_env.shapes.kernels import mod_2pi


@numba.njit
def _apply(fn, x):
    """``fn`` (a jitted scalar function) on every element, compiled as the kernels call it."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = fn(x[i])
    return out


def test_mod_2pi_is_np_mod_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    two_pi = 2.0 * math.pi
    edges = np.array([
        0.0, -0.0, two_pi, 2.0 * two_pi, -two_pi, np.nextafter(two_pi, 0.0),
        np.nextafter(two_pi, 10.0), np.nextafter(2.0 * two_pi, 0.0), 5e-324, -5e-324,
        1e300, -1e300, math.pi, -math.pi,
    ])  # fmt: skip
    x = np.concatenate(
        [edges, rng.uniform(-30.0, 30.0, 100_000), rng.uniform(0.0, 4.0 * math.pi, 100_000)]
    )
    got = _apply(mod_2pi, x)
    want = np.mod(x, two_pi)
    # bit for bit, the sign of zero included
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_cos_small_matches_libm() -> None:
    y = np.concatenate([np.linspace(-_SMALL_ANGLE, _SMALL_ANGLE, 20_001), [0.0, 1.0, -3.0]])
    np.testing.assert_allclose(_apply(_cos_small, y), np.cos(y), rtol=2e-16, atol=0.0)


@pytest.mark.parametrize("N", [1, 2, 3, 5, 17, 64])
def test_swarm_simd_brute_force_equals_the_reference(N: int) -> None:
    """``_nb_brute`` against the reference's stable-sort brute force, on random swarms and
    on lattices (four-way ties that must go to the lower index), over 1 to 130 swarms (one
    to three lane groups) and ranges of robots that start and end inside a swarm."""
    rng = np.random.default_rng(N)
    side = int(np.ceil(np.sqrt(N)))
    lattice = np.stack(np.divmod(np.arange(N), side), axis=-1).astype(float) * 0.25
    for B in (1, 63, 130):
        pos = rng.uniform(-2.0, 2.0, (B, N, 2))
        pos[::3] = lattice + rng.integers(-3, 4, (len(pos[::3]), 1, 2))  # shifted lattices
        xy = np.ascontiguousarray(pos.reshape(B * N, 2))
        if N >= 3:
            want = oracle_brute_pairs(pos).reshape(B * N, 2)
        else:
            want = np.full((B * N, 2), -1)
            if N == 2:
                want[:, 0] = 1 - np.arange(B * N) % 2
        M = B * N
        for q0, q1 in ((0, M), (min(M - 1, N // 2 + 1), M), (M // 3, max(M // 3 + 1, M - 2))):
            got = np.full((q1 - q0, 2), -7)
            _nb_brute(xy, N, q0, q1, got)
            np.testing.assert_array_equal(got, want[q0:q1], err_msg=f"B={B} [{q0}, {q1})")


def test_cell_list_choice() -> None:
    """Small swarms always search by brute force; a single large swarm by cells; a large
    batch keeps the SIMD brute force up to the measured crossover."""
    assert not uses_cell_list(1, 63)
    assert uses_cell_list(1, 64)
    assert uses_cell_list(4, 128)
    assert not uses_cell_list(64, 128)
    assert uses_cell_list(64, 1000)

"""The fused step's scalar helpers against the functions they replace."""

from __future__ import annotations

import math

import numba
import numpy as np

from formation_env.core.fast import _SMALL_ANGLE, _cos_small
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
    x = np.concatenate([edges, rng.uniform(-30.0, 30.0, 100_000),
                        rng.uniform(0.0, 4.0 * math.pi, 100_000)])
    got = _apply(mod_2pi, x)
    want = np.mod(x, two_pi)
    # bit for bit, the sign of zero included
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_cos_small_matches_libm() -> None:
    y = np.concatenate([np.linspace(-_SMALL_ANGLE, _SMALL_ANGLE, 20_001), [0.0, 1.0, -3.0]])
    np.testing.assert_allclose(_apply(_cos_small, y), np.cos(y), rtol=2e-16, atol=0.0)

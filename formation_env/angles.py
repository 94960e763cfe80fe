"""Angle wrapping for the kernels: ``mod_2pi``, exact and cheap in the common case.

Why a module of its own: the heading wrap of the dynamics (:mod:`formation_env.dynamics`),
the phase and the closest θ of the curve (:mod:`formation_env.shapes.kernels`,
:mod:`formation_env.core.closest`) all wrap angles in compiled code, and the dynamics must
stay importable without the shapes package (a configuration imports it).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# the cache locator must be installed before a kernel is decorated (see _numba_cache)
from formation_env import _numba_cache  # noqa: F401

__all__ = ["mod_2pi"]

_TWO_PI = 2.0 * math.pi
_FOUR_PI = 4.0 * math.pi


@numba.njit(cache=True, inline="always")
def mod_2pi(x):
    """``np.mod(x, 2π)`` (and Python's ``x % 2π``) bit for bit, without the libm ``fmod``
    call where the answer is exact anyway. Why: the wraps of the heading, the phase and
    the closest θ cost ~15 ns each through ``fmod``, and their arguments almost always
    lie in [0, 4π) (an unlatched robot's phase stays 0). On (0, 2π) the floor-mod is x
    itself; ±0 give +0; on [2π, 4π) it is x − 2π, which is exact (Sterbenz:
    2π ≤ x ≤ 2·2π), as is ``fmod``'s result there. Negative and larger arguments take
    ``np.mod``."""
    if 0.0 < x < _TWO_PI:
        return x
    if x == 0.0:
        return 0.0
    if _TWO_PI <= x < _FOUR_PI:
        return x - _TWO_PI
    return np.mod(x, _TWO_PI)

"""Arc length along an EFD curve: ``s(θ) = ∫₀^θ ‖x'(t)‖ dt``, tabulated once per shape.

Why: spacing along the curve (the gaps between consecutive robots of a formation) is
measured in arc length, but the EFD parameter θ is arc length only for a circle. The
table holds ``s`` and the speed ``‖x'‖`` on a uniform θ grid; between nodes ``s`` is the
cubic Hermite interpolant of those values and slopes, so a lookup is O(1) and accurate to
O(h⁴) (below 1e-9 of the perimeter with the default grid, tested against the closed forms
of the circle and the ellipse).

The cumulative integral uses the end-corrected trapezoid rule (Euler-Maclaurin,
``h/2·(v_k + v_{k+1}) + h²/12·(v'_k − v'_{k+1})``, local error O(h⁵)), and the total is
the full-period trapezoid sum, which is spectrally accurate for the periodic speed and is
the value of :attr:`formation_env.shapes.Shape.perimeter`.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env._jit import lazy_njit
from formation_env.shapes.efd import efd_evaluate

__all__ = ["ArcTable", "ARC_TABLE_NODES", "arc_at", "arc_table", "arc_length"]

#: grid intervals of the arc-length table over one period of θ
ARC_TABLE_NODES: int = 4096
_TWO_PI = 2.0 * np.pi


class ArcTable(NamedTuple):
    """Arc length on a uniform θ grid.

    Attributes:
        step: grid spacing in θ, ``2π / K``.
        s: ``(K + 1,)`` arc length at the nodes, ``s[0] = 0``, ``s[K] = perimeter``.
        speed: ``(K + 1,)`` ``‖x'(θ)‖`` at the nodes (periodic: ``speed[K] = speed[0]``).
        perimeter: length of the closed curve.
    """

    step: float
    s: NDArray[np.float64]
    speed: NDArray[np.float64]
    perimeter: float


def arc_table(
    a0: float, c0: float, coeffs: NDArray[np.float64], nodes: int = ARC_TABLE_NODES
) -> ArcTable:
    """The arc-length table of the EFD curve ``(a0, c0, coeffs)`` with ``nodes`` intervals."""
    theta = np.linspace(0.0, _TWO_PI, nodes + 1)
    d1 = efd_evaluate(a0, c0, coeffs, theta, 1)  # (K+1, 2)
    d2 = efd_evaluate(a0, c0, coeffs, theta, 2)
    speed = np.sqrt(np.sum(d1 * d1, axis=-1))  # (K+1,)
    slope = np.sum(d1 * d2, axis=-1) / np.maximum(speed, 1e-300)  # d‖x'‖/dθ
    h = _TWO_PI / nodes
    piece = 0.5 * h * (speed[:-1] + speed[1:]) + h * h / 12.0 * (slope[:-1] - slope[1:])
    s = np.concatenate([[0.0], np.cumsum(piece)])
    perimeter = float(speed[:-1].mean() * _TWO_PI)
    s *= perimeter / s[-1]  # the corrected sum and the periodic trapezoid agree to ~1e-15
    speed[-1] = speed[0]
    return ArcTable(h, s, speed, perimeter)


def arc_length(table: ArcTable, theta: ArrayLike) -> NDArray[np.float64]:
    """``s(θ mod 2π)`` in ``[0, perimeter)``, any shape; cubic Hermite between nodes."""
    t = np.asarray(theta, dtype=np.float64)
    flat = np.ascontiguousarray(t).reshape(-1)
    out = np.empty(flat.shape[0])
    _hermite(flat, table.s, table.speed, table.step, table.perimeter, out)
    return out.reshape(t.shape)


@numba.njit(cache=True, inline="always")
def arc_at(theta, s, speed, h, perimeter):
    """``s(θ mod 2π)`` of one θ: the table's cubic Hermite interpolant (the one formula,
    also compiled into the fused step)."""
    t = theta % (2.0 * np.pi)
    u = t / h
    k = min(int(u), s.shape[0] - 2)
    r = u - k  # in [0, 1]
    r2 = r * r
    r3 = r2 * r
    v = ((2 * r3 - 3 * r2 + 1) * s[k] + (r3 - 2 * r2 + r) * h * speed[k]
         + (-2 * r3 + 3 * r2) * s[k + 1] + (r3 - r2) * h * speed[k + 1])  # fmt: skip
    return v - perimeter if v >= perimeter else v


@lazy_njit
def _hermite(theta, s, speed, h, perimeter, out):
    """Cubic Hermite interpolation of the table at every ``theta`` (compiled on first use)."""
    for q in range(theta.shape[0]):
        out[q] = arc_at(theta[q], s, speed, h, perimeter)

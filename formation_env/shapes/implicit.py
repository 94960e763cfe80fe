"""The exact implicit polynomial of an EFD curve, eq. (5).

Why not the paper's matrix annihilation in floating point: the monomial null-space
problem is numerically several-dimensional from degree ~10 on (see the project's notes),
so its smallest singular vector is not the curve's polynomial. We compute the *same*
polynomial exactly instead, by elimination:

With ``z = e^{iθ}``, ``p(z) = z^n (x(z) - X)`` and ``q(z) = z^n (y(z) - Y)`` are polynomials
of degree 2n in z. Their resultant ``Res_z(p, q)`` is a polynomial in (X, Y) that vanishes
exactly where some θ gives ``(x(θ), y(θ)) = (X, Y)``, i.e. on the curve. It is evaluated
as a Sylvester determinant, which is accurate to machine precision at any single point.

For speed we then represent it in a tensor Chebyshev basis over a box that fits the curve
tightly (interpolation at ``(D+1)²`` Chebyshev nodes, exact for a polynomial of degree D).
A tight box keeps the polynomial's dynamic range over the box small, which is what
float64 evaluation near the curve needs; outside the box the same polynomial is simply
extrapolated, where only its sign and rough size matter.

The minimal degree is read off the Chebyshev coefficients: terms above the true degree
(vanishing top harmonics, degenerate top-harmonic ellipses) come out at round-off level
and are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as cheb

__all__ = ["ImplicitPolynomial", "resultant_values", "build_implicit"]

#: relative size under which a Chebyshev coefficient is round-off
_DEGREE_TOL = 1e-11
#: margin of the interpolation box around the curve's bounding box
_BOX_MARGIN = 1.05


def _z_polynomial(mean: float, cos_coef: np.ndarray, sin_coef: np.ndarray) -> np.ndarray:
    """Ascending coefficients (powers 0..2n) of ``z^n · (mean + Σ a cos kθ + b sin kθ)``."""
    n = len(cos_coef)
    out = np.zeros(2 * n + 1, dtype=np.complex128)
    out[n] = mean
    out[n + 1 :] = 0.5 * (cos_coef - 1j * sin_coef)
    out[:n] = (0.5 * (cos_coef + 1j * sin_coef))[::-1]
    return out


def resultant_values(
    a0: float, c0: float, coeffs: np.ndarray, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """``Res_z(p, q)`` at points ``x, y`` (same shape), as complex numbers.

    The Sylvester matrix is ``4n × 4n``; rows are pre-scaled by a constant so that the
    determinant stays in floating-point range for every degree we support.
    """
    n = len(coeffs)
    m = 2 * n
    px = _z_polynomial(a0, coeffs[:, 0], coeffs[:, 1])[::-1]  # descending powers
    py = _z_polynomial(c0, coeffs[:, 2], coeffs[:, 3])[::-1]
    scale = 1.0 / max(np.abs(px).max(), np.abs(py).max())
    base = np.zeros((2 * m, 2 * m), dtype=np.complex128)
    for i in range(m):
        base[i, i : i + m + 1] = px * scale
        base[m + i, i : i + m + 1] = py * scale
    x = np.asarray(x, dtype=np.float64)
    mats = np.broadcast_to(base, x.shape + base.shape).copy()
    rows = np.arange(m)
    # X and Y enter only the coefficient of z^n, which sits at column i + n of row i
    mats[..., rows, rows + n] -= x[..., None] * scale
    mats[..., m + rows, rows + n] -= np.asarray(y, dtype=np.float64)[..., None] * scale
    return np.linalg.det(mats)


@dataclass(frozen=True)
class ImplicitPolynomial:
    """F in a tensor Chebyshev basis over the frame ``u = (xy - center) / scale``.

    Attributes:
        center: (2,) centre of the frame.
        scale: half-width of the interpolation box (the frame's unit).
        cheb_coeffs: (D+1, D+1) coefficients ``c_ij`` of ``T_i(u) T_j(v)``, zero for i+j > D.
        degree: total degree D.
    """

    center: np.ndarray
    scale: float
    cheb_coeffs: np.ndarray
    degree: int

    def __post_init__(self) -> None:
        # read-only copies: a library shape is cached and shared by every env
        for name in ("center", "cheb_coeffs"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def scaled(self, factor: float) -> ImplicitPolynomial:
        """The same zero set with F multiplied by ``factor``."""
        return ImplicitPolynomial(self.center, self.scale, self.cheb_coeffs * factor, self.degree)

    def monomial_coefficients(self) -> np.ndarray:
        """``a_ij`` of eq. (5), ``F = Σ a_ij u^i v^j``, in the frame ``u = (xy - center)/scale``.

        Returned as a (D+1, D+1) array indexed ``[i, j]``.
        """
        c = self.cheb_coeffs
        d = c.shape[0]
        # convert the first axis, then the second: cheb2poly is linear per axis
        tmp = np.zeros_like(c)
        for j in range(d):
            col = cheb.cheb2poly(c[:, j])
            tmp[: len(col), j] = col
        out = np.zeros_like(c)
        for i in range(d):
            row = cheb.cheb2poly(tmp[i, :])
            out[i, : len(row)] = row
        return out

    def hessian_reference(self, xy: np.ndarray) -> np.ndarray:
        """∇²F, ``(..., 2, 2)``, by numpy (used by the diagnostics, not in hot paths)."""
        xy = np.asarray(xy, dtype=np.float64)
        u = (xy[..., 0] - self.center[0]) / self.scale
        v = (xy[..., 1] - self.center[1]) / self.scale
        c = self.cheb_coeffs
        fuu = cheb.chebval2d(u, v, cheb.chebder(c, 2, axis=0))
        fvv = cheb.chebval2d(u, v, cheb.chebder(c, 2, axis=1))
        fuv = cheb.chebval2d(u, v, cheb.chebder(cheb.chebder(c, axis=0), axis=1))
        h = np.stack([np.stack([fuu, fuv], -1), np.stack([fuv, fvv], -1)], -2)
        return h / self.scale**2


def _minimal_degree(c: np.ndarray) -> int:
    d = c.shape[0] - 1
    i, j = np.indices(c.shape)
    total = i + j
    peak = np.abs(c).max()
    for deg in range(1, d + 1):
        tail = np.abs(c[total > deg])
        if tail.size == 0 or tail.max() <= _DEGREE_TOL * peak:
            return deg
    return d


def build_implicit(
    a0: float, c0: float, coeffs: np.ndarray, curve_points: np.ndarray
) -> ImplicitPolynomial:
    """Exact IP of the EFD curve (unnormalised, arbitrary sign).

    Args:
        a0, c0, coeffs: the EFD, ``coeffs: (n, 4)``, top harmonic non-zero.
        curve_points: (K, 2) dense samples of the curve, to place the Chebyshev box.
    """
    n = len(coeffs)
    d = 2 * n
    lo, hi = curve_points.min(axis=0), curve_points.max(axis=0)
    center = 0.5 * (lo + hi)
    scale = 0.5 * float(np.max(hi - lo)) * _BOX_MARGIN
    nodes = np.cos(np.pi * (np.arange(d + 1) + 0.5) / (d + 1))
    uu, vv = np.meshgrid(nodes, nodes, indexing="ij")
    vals = resultant_values(a0, c0, coeffs, center[0] + scale * uu, center[1] + scale * vv)
    phase = vals.flat[np.argmax(np.abs(vals))]
    vals = (vals * np.conj(phase) / abs(phase)).real
    vander = cheb.chebvander(nodes, d)  # (d+1, d+1)
    c = np.linalg.solve(vander, np.linalg.solve(vander, vals).T).T
    deg = _minimal_degree(c)
    i, j = np.indices(c.shape)
    c = np.where(i + j <= deg, c, 0.0)[: deg + 1, : deg + 1]
    c = c / np.abs(c).max()
    return ImplicitPolynomial(center=center, scale=scale, cheb_coeffs=c, degree=deg)

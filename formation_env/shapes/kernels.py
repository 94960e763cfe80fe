"""Fast evaluation of F and ∇F for the tensor-Chebyshev IP.

One pass shares the work between F and its gradient: per point we build ``T_k`` and
``T_k'`` by their three-term recurrences for both coordinates, contract the coefficient
matrix over v once (``g_i = Σ_j c_ij T_j(v)`` and ``g_i' = Σ_j c_ij T_j'(v)``), then over u.
That is about ``3 (D+1)²/2`` multiply-adds per point, laid out so that the innermost loop
runs over a block of points and vectorises (SIMD). Large inputs are split over threads.

``ip_and_gradient_numpy`` is the plain reference that the tests compare against.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["ip_and_gradient", "ip_and_gradient_numpy", "PARALLEL_THRESHOLD"]

_BLOCK = 64
#: below this many points the serial kernel is used (thread start-up would dominate)
PARALLEL_THRESHOLD = 8192


@numba.njit(cache=True, fastmath=True)
def _block(u, v, c, start, m, f_out, gu_out, gv_out, tu, dtu, tv, dtv, g, gd, f, fu, fv):
    # pragma: no cover - numba; scratch arrays are (D+1, _BLOCK) / (_BLOCK,), reused
    d = c.shape[0]
    for p in range(m):
        tu[0, p] = 1.0
        dtu[0, p] = 0.0
        tv[0, p] = 1.0
        dtv[0, p] = 0.0
        if d > 1:
            tu[1, p] = u[start + p]
            dtu[1, p] = 1.0
            tv[1, p] = v[start + p]
            dtv[1, p] = 1.0
    for k in range(2, d):
        for p in range(m):
            uu = tu[1, p]
            vv = tv[1, p]
            tu[k, p] = 2.0 * uu * tu[k - 1, p] - tu[k - 2, p]
            dtu[k, p] = 2.0 * tu[k - 1, p] + 2.0 * uu * dtu[k - 1, p] - dtu[k - 2, p]
            tv[k, p] = 2.0 * vv * tv[k - 1, p] - tv[k - 2, p]
            dtv[k, p] = 2.0 * tv[k - 1, p] + 2.0 * vv * dtv[k - 1, p] - dtv[k - 2, p]
    for p in range(m):
        f[p] = 0.0
        fu[p] = 0.0
        fv[p] = 0.0
    for i in range(d):
        for p in range(m):
            g[p] = 0.0
            gd[p] = 0.0
        for j in range(d - i):
            cij = c[i, j]
            for p in range(m):
                g[p] += cij * tv[j, p]
                gd[p] += cij * dtv[j, p]
        for p in range(m):
            f[p] += tu[i, p] * g[p]
            fu[p] += dtu[i, p] * g[p]
            fv[p] += tu[i, p] * gd[p]
    for p in range(m):
        f_out[start + p] = f[p]
        gu_out[start + p] = fu[p]
        gv_out[start + p] = fv[p]


@numba.njit(cache=True, fastmath=True)
def _chunk(u, v, c, s0, s1, f_out, gu_out, gv_out):  # pragma: no cover - numba
    d = c.shape[0]
    tu = np.empty((d, _BLOCK))
    dtu = np.empty((d, _BLOCK))
    tv = np.empty((d, _BLOCK))
    dtv = np.empty((d, _BLOCK))
    g = np.empty(_BLOCK)
    gd = np.empty(_BLOCK)
    f = np.empty(_BLOCK)
    fu = np.empty(_BLOCK)
    fv = np.empty(_BLOCK)
    for start in range(s0, s1, _BLOCK):
        m = min(_BLOCK, s1 - start)
        _block(u, v, c, start, m, f_out, gu_out, gv_out, tu, dtu, tv, dtv, g, gd, f, fu, fv)


@numba.njit(cache=True, fastmath=True)
def _serial(u, v, c, f, gu, gv):  # pragma: no cover - numba
    _chunk(u, v, c, 0, u.shape[0], f, gu, gv)


@numba.njit(cache=True, fastmath=True, parallel=True)
def _parallel(u, v, c, f, gu, gv, nchunks):  # pragma: no cover - numba
    n = u.shape[0]
    per = (n + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        s0 = ch * per
        s1 = min(n, s0 + per)
        if s0 < s1:
            _chunk(u, v, c, s0, s1, f, gu, gv)


def ip_and_gradient(
    xy: np.ndarray, center: np.ndarray, scale: float, cheb_coeffs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F ``(...,)`` and ∇F ``(..., 2)`` at ``xy: (..., 2)`` (world frame)."""
    xy = np.asarray(xy, dtype=np.float64)
    lead = xy.shape[:-1]
    flat = xy.reshape(-1, 2)
    inv = 1.0 / scale
    u = (flat[:, 0] - center[0]) * inv
    v = (flat[:, 1] - center[1]) * inv
    n = u.shape[0]
    f = np.empty(n)
    gu = np.empty(n)
    gv = np.empty(n)
    if n >= PARALLEL_THRESHOLD:
        _parallel(u, v, cheb_coeffs, f, gu, gv, numba.get_num_threads())
    else:
        _serial(u, v, cheb_coeffs, f, gu, gv)
    grad = np.empty((n, 2))
    grad[:, 0] = gu * inv
    grad[:, 1] = gv * inv
    return f.reshape(lead), grad.reshape(lead + (2,))


def ip_and_gradient_numpy(
    xy: np.ndarray, center: np.ndarray, scale: float, cheb_coeffs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Reference: ``numpy.polynomial.chebyshev`` evaluation of the same F and ∇F."""
    from numpy.polynomial import chebyshev as cheb

    xy = np.asarray(xy, dtype=np.float64)
    u = (xy[..., 0] - center[0]) / scale
    v = (xy[..., 1] - center[1]) / scale
    f = cheb.chebval2d(u, v, cheb_coeffs)
    fu = cheb.chebval2d(u, v, cheb.chebder(cheb_coeffs, axis=0))
    fv = cheb.chebval2d(u, v, cheb.chebder(cheb_coeffs, axis=1))
    return f, np.stack([fu, fv], axis=-1) / scale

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
def _block(xy, ox, oy, inv, c, start, m, f_out, g_out, tu, dtu, tv, dtv, g, gd, f, fu, fv):
    # pragma: no cover - numba; scratch arrays are (D+1, _BLOCK) / (_BLOCK,), reused
    d = c.shape[0]
    for p in range(m):
        tu[0, p] = 1.0
        dtu[0, p] = 0.0
        tv[0, p] = 1.0
        dtv[0, p] = 0.0
        if d > 1:
            tu[1, p] = (xy[start + p, 0] - ox) * inv
            dtu[1, p] = 1.0
            tv[1, p] = (xy[start + p, 1] - oy) * inv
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
        g_out[start + p, 0] = fu[p] * inv
        g_out[start + p, 1] = fv[p] * inv


@numba.njit(cache=True, fastmath=True)
def _chunk(xy, ox, oy, inv, c, s0, s1, f_out, g_out):  # pragma: no cover - numba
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
        _block(xy, ox, oy, inv, c, start, m, f_out, g_out, tu, dtu, tv, dtv, g, gd, f, fu, fv)


@numba.njit(cache=True, fastmath=True)
def _serial(xy, ox, oy, inv, c, f, g):  # pragma: no cover - numba
    _chunk(xy, ox, oy, inv, c, 0, xy.shape[0], f, g)


@numba.njit(cache=True, fastmath=True, parallel=True)
def _parallel(xy, ox, oy, inv, c, f, g, nchunks):  # pragma: no cover - numba
    n = xy.shape[0]
    per = (n + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        s0 = ch * per
        s1 = min(n, s0 + per)
        if s0 < s1:
            _chunk(xy, ox, oy, inv, c, s0, s1, f, g)


def ip_and_gradient(
    xy: np.ndarray, center: np.ndarray, scale: float, cheb_coeffs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F ``(...,)`` and ∇F ``(..., 2)`` at ``xy: (..., 2)`` (world frame)."""
    xy = np.asarray(xy, dtype=np.float64)
    lead = xy.shape[:-1]
    flat = np.ascontiguousarray(xy.reshape(-1, 2))
    n = flat.shape[0]
    f = np.empty(n)
    grad = np.empty((n, 2))
    ox, oy = float(center[0]), float(center[1])
    inv = 1.0 / float(scale)
    if n >= PARALLEL_THRESHOLD:
        _parallel(flat, ox, oy, inv, cheb_coeffs, f, grad, numba.get_num_threads())
    else:
        _serial(flat, ox, oy, inv, cheb_coeffs, f, grad)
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

"""Fast evaluation of F and ∇F for the tensor-Chebyshev IP.

One pass shares the work between F and its gradient: per point we build ``T_k`` and
``T_k'`` by their three-term recurrences for both coordinates, contract the coefficient
matrix over v once (``g_i = Σ_j c_ij T_j(v)`` and ``g_i' = Σ_j c_ij T_j'(v)``), then over u.
That is about ``3 (D+1)²/2`` multiply-adds per point, laid out so that the innermost loop
runs over a block of points and vectorises (SIMD). Large inputs are split over threads.

``ip_and_gradient_numpy`` is the plain reference that the tests compare against.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from formation_env._numba_cache import drop_stale_cache
from formation_env._parallel_guard import parallel_section
from formation_env.angles import mod_2pi
from formation_env.shapes._ip_unrolled import SIZE as UNROLLED_SIZE
from formation_env.shapes._ip_unrolled import ip_block_unrolled

__all__ = [
    "PARALLEL_THRESHOLD",
    "closest_on_curve",
    "ip_and_gradient",
    "ip_and_gradient_numpy",
    "mod_2pi",
]

_BLOCK = 64
_EPS = float(np.finfo(np.float64).eps)
#: below this many points the serial kernel is used: thread start-up would dominate
#: (the two-thread speed-ups are in docs/performance.md, "IP kernel threads")
PARALLEL_THRESHOLD = 8192


drop_stale_cache(__file__, "shapes/_ip_unrolled.py")


@numba.njit(cache=True, fastmath={"contract"})
def _block(xy, ox, oy, inv, c, start, m, f_out, g_out, tu, dtu, tv, dtv, g, gd, f, fu, fv):
    # Scratch arrays are (D+1, _BLOCK) / (_BLOCK,), reused.
    # Degree 14 takes the generated, unrolled kernel (bit-identical to the generic one)
    if c.shape[0] == UNROLLED_SIZE:
        for p in range(m):
            g[p] = (xy[start + p, 0] - ox) * inv
            gd[p] = (xy[start + p, 1] - oy) * inv
        ip_block_unrolled(g, gd, c, m, f, fu, fv)
        for p in range(m):
            f_out[start + p] = f[p]
            g_out[start + p, 0] = fu[p] * inv
            g_out[start + p, 1] = fv[p] * inv
    else:
        _block_generic(
            xy, ox, oy, inv, c, start, m, f_out, g_out, tu, dtu, tv, dtv, g, gd, f, fu, fv
        )


@numba.njit(cache=True, fastmath={"contract"})
def _block_generic(xy, ox, oy, inv, c, start, m, f_out, g_out, tu, dtu, tv, dtv, g, gd, f, fu, fv):
    # "contract" only fuses a multiply and an add into one FMA
    # (+10 % here), and every sum is written so that only one way to fuse exists
    # ((t + t) + 2u·t', not 2t + 2u·t'); nothing is reassociated, so the SIMD body and the
    # scalar tail compute a point alike and its result never depends on its position in
    # the batch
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
            u2 = 2.0 * tu[1, p]
            v2 = 2.0 * tv[1, p]
            tu[k, p] = u2 * tu[k - 1, p] - tu[k - 2, p]
            dtu[k, p] = (tu[k - 1, p] + tu[k - 1, p]) + u2 * dtu[k - 1, p] - dtu[k - 2, p]
            tv[k, p] = v2 * tv[k - 1, p] - tv[k - 2, p]
            dtv[k, p] = (tv[k - 1, p] + tv[k - 1, p]) + v2 * dtv[k - 1, p] - dtv[k - 2, p]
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


@numba.njit(cache=True, fastmath=False)
def _chunk(xy, ox, oy, inv, c, s0, s1, f_out, g_out):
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


@numba.njit(cache=True, fastmath=False)
def _serial(xy, ox, oy, inv, c, f, g):
    _chunk(xy, ox, oy, inv, c, 0, xy.shape[0], f, g)


@numba.njit(cache=True, fastmath=False, parallel=True)
def _parallel(xy, ox, oy, inv, c, f, g, nchunks):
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
        with parallel_section():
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


@numba.njit(cache=True, inline="always")
def _efd_point(a0, c0, coeffs, th):
    """x(θ), x'(θ), x''(θ) by one angle-addition recurrence over the harmonics."""
    c1 = math.cos(th)
    s1 = math.sin(th)
    ck = 1.0
    sk = 0.0
    x = a0
    y = c0
    dx = 0.0
    dy = 0.0
    ddx = 0.0
    ddy = 0.0
    for k in range(1, coeffs.shape[0] + 1):
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
        a = coeffs[k - 1, 0]
        b = coeffs[k - 1, 1]
        c = coeffs[k - 1, 2]
        d = coeffs[k - 1, 3]
        x += a * ck + b * sk
        y += c * ck + d * sk
        dx += k * (b * ck - a * sk)
        dy += k * (d * ck - c * sk)
        ddx -= k * k * (a * ck + b * sk)
        ddy -= k * k * (c * ck + d * sk)
    return x, y, dx, dy, ddx, ddy


@numba.njit(cache=True, inline="always")
def _newton_update(x, y, dx, dy, ddx, ddy, px, py, th, lo, hi):
    """One step of the safeguarded Newton of :func:`_refine`, given the curve at θ.

    Returns ``(done, θ_next, lo, hi, ‖r‖²)``; ``done`` means the evaluated θ is the answer.
    Shared by every refinement (the exact curve here, the fused step's Taylor table in
    :mod:`formation_env.core.closest`), so the stopping rules exist once.
    """
    rx = x - px
    ry = y - py
    r2 = rx * rx + ry * ry
    g = rx * dx + ry * dy
    h = dx * dx + dy * dy + rx * ddx + ry * ddy
    if g < 0.0:
        lo = th
    else:
        hi = th
    # ½‖r‖² can only drop by |g|·(hi − lo) more within the bracket: once that is below
    # one ulp of ‖r‖², the distance is exact even where it is so flat in θ (points near a
    # centre of curvature) that θ itself converges slowly. The bound is one ulp, not a
    # looser 1e-13: that let θ stop 2e-8 short of the root for points 7 sizes away
    # (|g|·bracket ≈ h·Δθ·bracket is small long before Δθ is)
    if abs(g) * (hi - lo) <= _EPS * r2 + 1e-30:
        return True, th, lo, hi, r2
    # Newton; where the distance is not convex in θ, Gauss-Newton (still descent)
    new = th - g / h if h > 0.0 else th - g / (dx * dx + dy * dy)
    # θ within ~1e-10 of the root: the distance is within ~h·Δθ² (far below round-off)
    # of the minimum, so the evaluated iterate is kept. This test comes before the
    # bracket safeguard: at the root, g is round-off and the step can round to θ itself,
    # which equals the bracket end just set, and bisecting from there would throw the
    # converged θ away (it cost up to 25 bisections and left θ 1e-9 off).
    if abs(new - th) < 1e-10:
        return True, th, lo, hi, r2
    if not (lo < new < hi):
        new = 0.5 * (lo + hi)
    return False, new, lo, hi, r2


@numba.njit(cache=True)
def _refine(a0, c0, coeffs, px, py, lo, hi, th, max_iter):
    """Safeguarded Newton (Newton inside a bisection bracket) on g(θ) = r·x'(θ), the
    derivative of ½‖x(θ) − p‖², whose root in [lo, hi] is the local closest point.

    Returns ``(θ, distance, x, y, x', y')`` at the returned θ. Both stopping rules return
    the iterate whose curve point was just evaluated, so no further evaluation of the
    curve is needed.
    """
    for _ in range(max_iter):
        x, y, dx, dy, ddx, ddy = _efd_point(a0, c0, coeffs, th)
        done, new, lo, hi, r2 = _newton_update(x, y, dx, dy, ddx, ddy, px, py, th, lo, hi)
        if done:
            return th, math.sqrt(r2), x, y, dx, dy
        th = new
    x, y, dx, dy, ddx, ddy = _efd_point(a0, c0, coeffs, th)
    return th, math.sqrt((x - px) ** 2 + (y - py) ** 2), x, y, dx, dy


@numba.njit(cache=True, inline="always")
def _parabola_start(th0, h, dm, dj, dp):
    """Newton's start for a coarse local minimum at θ0: the vertex of the parabola through
    the squared distances (dm, dj, dp) at θ0 − h, θ0, θ0 + h. Why: it is O(h²) closer to
    the root than θ0, which cut the refinement from 3.4 to 2.6 curve evaluations on
    average and its worst case from 30 to 10. The vertex lies within θ0 ± h/2 because
    dj ≤ dm, dp."""
    den = dm - 2.0 * dj + dp
    if den > 0.0:
        return th0 + 0.5 * h * (dm - dp) / den
    return th0


@numba.njit(cache=True, fastmath=True)
def _coarse_pass(coarse, px, py, d2):
    """Squared distances to the coarse samples and their minimum. fastmath only lets the
    min-reduction over j vectorise; the result depends on this point alone."""
    best = 1e300
    for j in range(coarse.shape[0]):
        dx = coarse[j, 0] - px
        dy = coarse[j, 1] - py
        d2[j] = dx * dx + dy * dy
        best = min(best, d2[j])
    return best


@numba.njit(cache=True)
def _closest_range(a0, c0, coeffs, coarse, p, q0, q1, out_theta, out_dist, d2):

    m = coarse.shape[0]
    h = 2.0 * math.pi / m
    spacing = 0.0
    for j in range(m):
        jn = (j + 1) % m
        spacing = max(
            spacing, (coarse[jn, 0] - coarse[j, 0]) ** 2 + (coarse[jn, 1] - coarse[j, 1]) ** 2
        )
    spacing = math.sqrt(spacing)
    for q in range(q0, q1):
        px = p[q, 0]
        py = p[q, 1]
        best = _coarse_pass(coarse, px, py, d2)
        # every coarse local minimum within half a sample spacing (in length) of the best
        # may hide the global minimum: refine each of them
        margin = math.sqrt(best) + spacing
        margin2 = margin * margin
        bt = 0.0
        bd = 1e300
        for j in range(m):
            if d2[j] > margin2:
                continue
            if d2[j] > d2[(j - 1) % m] or d2[j] > d2[(j + 1) % m]:
                continue
            th0 = j * h
            # the three squared distances again, without fastmath: the start must be the
            # fused step's bit for bit (core/fast.py computes them the same way)
            jm = j - 1 if j > 0 else m - 1
            jp = j + 1 if j < m - 1 else 0
            dx = coarse[jm, 0] - px
            dy = coarse[jm, 1] - py
            dm = dx * dx + dy * dy
            dx = coarse[j, 0] - px
            dy = coarse[j, 1] - py
            dj = dx * dx + dy * dy
            dx = coarse[jp, 0] - px
            dy = coarse[jp, 1] - py
            dp = dx * dx + dy * dy
            t0 = _parabola_start(th0, h, dm, dj, dp)
            th, dist, _, _, _, _ = _refine(a0, c0, coeffs, px, py, th0 - h, th0 + h, t0, 30)
            if dist < bd:
                bd = dist
                bt = th
        out_theta[q] = mod_2pi(bt)
        out_dist[q] = bd


@numba.njit(cache=True)
def _closest_serial(a0, c0, coeffs, coarse, p, out_theta, out_dist):
    d2 = np.empty(coarse.shape[0])
    _closest_range(a0, c0, coeffs, coarse, p, 0, p.shape[0], out_theta, out_dist, d2)


@numba.njit(cache=True, parallel=True)
def _closest_parallel(a0, c0, coeffs, coarse, p, out_theta, out_dist, nchunks):

    n = p.shape[0]
    per = (n + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        q0 = ch * per
        q1 = min(n, q0 + per)
        if q0 < q1:
            d2 = np.empty(coarse.shape[0])
            _closest_range(a0, c0, coeffs, coarse, p, q0, q1, out_theta, out_dist, d2)


def closest_on_curve(
    a0: float, c0: float, coeffs: np.ndarray, coarse: np.ndarray, xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest point of the EFD curve to each of ``xy: (n, 2)``: ``(theta, distance)``.

    A brute-force pass over ``coarse`` (K curve points at parameters ``2πj/K``) finds every
    coarse local minimum that could hold the global one (within one sample spacing of the
    best); safeguarded Newton refines each, and the nearest wins. Exact to round-off, and a
    point's answer never depends on the other points (batched equals single).
    """
    p = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    theta = np.empty(n)
    dist = np.empty(n)
    co = np.ascontiguousarray(coeffs, dtype=np.float64)
    if n >= PARALLEL_THRESHOLD // 8:
        with parallel_section():
            _closest_parallel(
                float(a0), float(c0), co, coarse, p, theta, dist, numba.get_num_threads()
            )
    else:
        _closest_serial(float(a0), float(c0), co, coarse, p, theta, dist)
    return theta, dist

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
from typing import NamedTuple

import numba
import numpy as np

from formation_env._jit import njit_variant
from formation_env._parallel_guard import parallel_section
from formation_env.angles import mod_2pi
from formation_env.shapes._ip_unrolled import SIZE as UNROLLED_SIZE
from formation_env.shapes._ip_unrolled import ip_block_unrolled

__all__ = [
    "IPScratch",
    "IPTables",
    "PARALLEL_THRESHOLD",
    "EFDCurve",
    "closest_on_curve",
    "ip_and_gradient",
    "ip_and_gradient_numpy",
    "ip_chunk",
    "ip_chunk_into",
    "new_ip_scratch",
    "ip_tables",
    "mod_2pi",
]

_BLOCK = 64
_EPS = float(np.finfo(np.float64).eps)
#: below this many points the serial kernel is used: thread start-up would dominate
#: (the two-thread speed-ups are in docs/performance.md, "IP kernel threads")
PARALLEL_THRESHOLD = 8192


class IPTables(NamedTuple):
    """The tensor-Chebyshev IP as the kernels read it: ``F(x, y) = Σ c_ij T_i(u) T_j(v)``
    with ``u = (x − origin_x)·inv_scale`` and ``v = (y − origin_y)·inv_scale``.

    Attributes:
        origin_x, origin_y: the normalisation centre; inv_scale: 1 / its scale.
        cheb: ``(D+1, D+1)`` Chebyshev coefficients (upper-left triangle used).
    """

    origin_x: float
    origin_y: float
    inv_scale: float
    cheb: np.ndarray


class IPScratch(NamedTuple):
    """Scratch of one block of points: the recurrences ``(D+1, _BLOCK)`` and the partial
    sums ``(_BLOCK,)``, allocated once per chunk and reused by every block."""

    cheb_u: np.ndarray
    dcheb_u: np.ndarray
    cheb_v: np.ndarray
    dcheb_v: np.ndarray
    g: np.ndarray
    gd: np.ndarray
    f: np.ndarray
    fu: np.ndarray
    fv: np.ndarray


def ip_tables(center: np.ndarray, scale: float, cheb_coeffs: np.ndarray) -> IPTables:
    """The :class:`IPTables` of an IP normalised by ``center`` and ``scale``."""
    return IPTables(
        float(center[0]),
        float(center[1]),
        1.0 / float(scale),
        np.ascontiguousarray(cheb_coeffs, dtype=np.float64),
    )


@numba.njit(cache=True, inline="always")
def _new_scratch(d):
    return IPScratch(
        np.empty((d, _BLOCK)),
        np.empty((d, _BLOCK)),
        np.empty((d, _BLOCK)),
        np.empty((d, _BLOCK)),
        np.empty(_BLOCK),
        np.empty(_BLOCK),
        np.empty(_BLOCK),
        np.empty(_BLOCK),
        np.empty(_BLOCK),
    )


@numba.njit(cache=True, fastmath={"contract"})
def _block(xy, ip, start, m, f_out, g_out, scratch):
    # F and ∇F of points xy[start : start + m] (m ≤ _BLOCK) into f_out / g_out.
    # Degree 14 takes the generated, unrolled kernel (bit-identical to the generic one)
    c = ip.cheb
    inv = ip.inv_scale
    if c.shape[0] == UNROLLED_SIZE:
        g = scratch.g
        gd = scratch.gd
        for p in range(m):
            g[p] = (xy[start + p, 0] - ip.origin_x) * inv
            gd[p] = (xy[start + p, 1] - ip.origin_y) * inv
        ip_block_unrolled(g, gd, c, m, scratch.f, scratch.fu, scratch.fv)
        for p in range(m):
            f_out[start + p] = scratch.f[p]
            g_out[start + p, 0] = scratch.fu[p] * inv
            g_out[start + p, 1] = scratch.fv[p] * inv
    else:
        _block_generic(xy, ip, start, m, f_out, g_out, scratch)


@numba.njit(cache=True, fastmath={"contract"})
def _block_generic(xy, ip, start, m, f_out, g_out, scratch):
    # "contract" only fuses a multiply and an add into one FMA
    # (+10 % here), and every sum is written so that only one way to fuse exists
    # ((t + t) + 2u·t', not 2t + 2u·t'); nothing is reassociated, so the SIMD body and the
    # scalar tail compute a point alike and its result never depends on its position in
    # the batch
    c = ip.cheb
    ox = ip.origin_x
    oy = ip.origin_y
    inv = ip.inv_scale
    cheb_u = scratch.cheb_u
    dcheb_u = scratch.dcheb_u
    cheb_v = scratch.cheb_v
    dcheb_v = scratch.dcheb_v
    g = scratch.g
    gd = scratch.gd
    f = scratch.f
    fu = scratch.fu
    fv = scratch.fv
    d = c.shape[0]
    for p in range(m):
        cheb_u[0, p] = 1.0
        dcheb_u[0, p] = 0.0
        cheb_v[0, p] = 1.0
        dcheb_v[0, p] = 0.0
        if d > 1:
            cheb_u[1, p] = (xy[start + p, 0] - ox) * inv
            dcheb_u[1, p] = 1.0
            cheb_v[1, p] = (xy[start + p, 1] - oy) * inv
            dcheb_v[1, p] = 1.0
    for k in range(2, d):
        for p in range(m):
            u2 = 2.0 * cheb_u[1, p]
            v2 = 2.0 * cheb_v[1, p]
            cheb_u[k, p] = u2 * cheb_u[k - 1, p] - cheb_u[k - 2, p]
            dcheb_u[k, p] = (
                (cheb_u[k - 1, p] + cheb_u[k - 1, p]) + u2 * dcheb_u[k - 1, p] - dcheb_u[k - 2, p]
            )
            cheb_v[k, p] = v2 * cheb_v[k - 1, p] - cheb_v[k - 2, p]
            dcheb_v[k, p] = (
                (cheb_v[k - 1, p] + cheb_v[k - 1, p]) + v2 * dcheb_v[k - 1, p] - dcheb_v[k - 2, p]
            )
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
                g[p] += cij * cheb_v[j, p]
                gd[p] += cij * dcheb_v[j, p]
        for p in range(m):
            f[p] += cheb_u[i, p] * g[p]
            fu[p] += dcheb_u[i, p] * g[p]
            fv[p] += cheb_u[i, p] * gd[p]
    for p in range(m):
        f_out[start + p] = f[p]
        g_out[start + p, 0] = fu[p] * inv
        g_out[start + p, 1] = fv[p] * inv


@numba.njit(cache=True, fastmath=False)
def ip_chunk_into(xy, ip, s0, s1, f_out, g_out, scratch):
    """F and ∇F at the points ``xy[s0:s1]`` into ``f_out[s0:s1]`` / ``g_out[s0:s1]``, in
    blocks of ``_BLOCK`` points, with ``scratch`` (:func:`new_ip_scratch` of the IP's
    ``cheb.shape[0]``; the fused step reuses it over the runs of swarms of one degree)."""
    for start in range(s0, s1, _BLOCK):
        m = min(_BLOCK, s1 - start)
        _block(xy, ip, start, m, f_out, g_out, scratch)


@numba.njit(cache=True)
def new_ip_scratch(size):
    """The scratch of :func:`ip_chunk_into` for an IP with ``cheb.shape[0] == size``."""
    return _new_scratch(size)


@numba.njit(cache=True, fastmath=False)
def ip_chunk(xy, ip, s0, s1, f_out, g_out):
    """:func:`ip_chunk_into` with its own scratch."""
    ip_chunk_into(xy, ip, s0, s1, f_out, g_out, _new_scratch(ip.cheb.shape[0]))


def _ip_range(xy, ip, f, g, nchunks):
    n = xy.shape[0]
    per = (n + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        s0 = ch * per
        s1 = min(n, s0 + per)
        if s0 < s1:
            ip_chunk(xy, ip, s0, s1, f, g)


_serial = njit_variant(_ip_range, parallel=False)
_parallel = njit_variant(_ip_range, parallel=True)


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
    ip = ip_tables(center, scale, cheb_coeffs)
    if n >= PARALLEL_THRESHOLD:
        with parallel_section():
            _parallel(flat, ip, f, grad, numba.get_num_threads())
    else:
        _serial(flat, ip, f, grad, 1)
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
def _newton_update(at, px, py, th, lo, hi):
    """One step of the safeguarded Newton of :func:`_refine` towards the closest point to
    ``(px, py)``, given ``at`` = (x, y, x', y', x'', y'') of the curve at θ ∈ [lo, hi].

    Returns ``(done, θ_next, lo, hi, ‖r‖²)``; ``done`` means the evaluated θ is the answer.
    Shared by every refinement (the exact curve here, the fused step's Taylor table in
    :mod:`formation_env.core.closest`), so the stopping rules exist once.
    """
    x, y, dx, dy, ddx, ddy = at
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
        at = _efd_point(a0, c0, coeffs, th)
        done, new, lo, hi, r2 = _newton_update(at, px, py, th, lo, hi)
        if done:
            return th, math.sqrt(r2), at[0], at[1], at[2], at[3]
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


class EFDCurve(NamedTuple):
    """An EFD curve as the closest-point search reads it: ``a0``, ``c0`` and ``coeffs``
    ``(H, 4)`` (exact evaluation), and ``coarse`` ``(K, 2)``, its points at ``2πj/K``."""

    a0: float
    c0: float
    coeffs: np.ndarray
    coarse: np.ndarray


@numba.njit(cache=True)
def _closest_range(curve, p, q0, q1, out_theta, out_dist):
    # points p[q0:q1]: see closest_on_curve
    a0 = curve.a0
    c0 = curve.c0
    coeffs = curve.coeffs
    coarse = curve.coarse
    m = coarse.shape[0]
    d2 = np.empty(m)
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


def _closest_ranges(curve, p, out_theta, out_dist, nchunks):
    n = p.shape[0]
    per = (n + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        q0 = ch * per
        q1 = min(n, q0 + per)
        if q0 < q1:
            _closest_range(curve, p, q0, q1, out_theta, out_dist)


_closest_serial = njit_variant(_closest_ranges, parallel=False)
_closest_parallel = njit_variant(_closest_ranges, parallel=True)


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
    curve = EFDCurve(float(a0), float(c0), np.ascontiguousarray(coeffs, dtype=np.float64), coarse)
    if n >= PARALLEL_THRESHOLD // 8:
        with parallel_section():
            _closest_parallel(curve, p, theta, dist, numba.get_num_threads())
    else:
        _closest_serial(curve, p, theta, dist, 1)
    return theta, dist

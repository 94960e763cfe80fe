"""The fused step's closest point on the curve: a Taylor table of the EFD curve and a grid
of candidate sample runs.

Why: the reference search (:func:`formation_env.shapes.kernels.closest_on_curve`) costs
~300 ns per robot, two thirds of it in safeguarded Newton, whose iterations depend on each
other, so it runs at the *latency* of one curve evaluation (a sincos plus the harmonic
recurrence, ~70 ns) rather than at its throughput. Two exact-to-round-off replacements:

* :class:`CurveTable`: the curve as K Taylor polynomials of degree :data:`TAYLOR_DEGREE`
  in θ, one per segment of width 2π/K, expanded about the segment centre. One evaluation
  of x, x', x'' is a Horner pass (~10 ns latency). K is the smallest power of two for
  which the Lagrange remainder bound of x and x' (from ``Σ_k k^(D+1)·|harmonic k|``) is at
  most :data:`TABLE_TOLERANCE` times the shape's size: the table *is* the curve to that
  certified bound, and the refined θ is the reference's to about the same.
* :class:`RunGrid`: per cell of a grid over the arena, the coarse samples that can be the
  best sample or a refined local minimum for any point of the cell (a superset, by the
  triangle inequality), stored as runs of consecutive sample indices. The query scans each
  run with a sliding window of three squared distances and applies the reference's tests
  to the same candidates, in the same arithmetic, so it refines the same local minima from
  the same start. Points outside the grid scan all samples as one run.
* Certified cells (:func:`_certify`): where a cell's candidates form one run and the
  squared distance is provably convex on its interval for every point of the cell, the
  answer is the root refined from the second-order Taylor expansion of the centre's θ in
  the point, and the scan is skipped (three quarters of the arena for the library star).

The refinements of a block of robots are queued and solved two at a time
(:func:`_solve_pair`), so that their dependent chains of evaluations overlap in the CPU:
two Newton steps and a checked evaluation from a parabola start. A certified task takes
one evaluation (:func:`_certified_one`): a Newton step whose error is bounded by the
cell's κ (accepted for 85 % of the benchmark's certified robots), with the point and
tangent extrapolated over the step; the rest go on from there, checked.
"""

from __future__ import annotations

import math
import weakref
from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from formation_env._fma import fma
from formation_env.shapes.efd import efd_evaluate
from formation_env.shapes.kernels import (
    _efd_point,
    _newton_update,
    _parabola_start,
    _refine,
    mod_2pi,
)

__all__ = [
    "CurveTable",
    "RunGrid",
    "TABLE_TOLERANCE",
    "TAYLOR_DEGREE",
    "curve_table",
    "run_grid",
    "table_point",
    "closest_block",
    "TASK_COLUMNS",
    "CERT_COLUMNS",
]

#: degree of each segment's Taylor polynomial
TAYLOR_DEGREE: int = 6
#: certified bound on |x − table| and |x' − table'|, relative to the shape's size
TABLE_TOLERANCE: float = 1e-13
#: cells per side of the closest-point grid over the arena
GRID_CELLS: int = 256
_MIN_SEGMENTS = 64
_INV_TWO_PI = 1.0 / (2.0 * math.pi)
#: curve samples on which the convexity certificate of a cell is checked
_CERT_SAMPLES = 8192
_MAX_SEGMENTS = 1 << 16


class CurveTable(NamedTuple):
    """The EFD curve as per-segment Taylor polynomials (see module doc)."""

    coef: NDArray[np.float64]  # (K, 2, D+1): x^(n)/n! and y^(n)/n! at the segment centres
    h: float  # segment width 2π/K
    bound: float  # certified max |error| of x, y, x', y' (absolute)


class RunGrid(NamedTuple):
    """Per-cell candidate coarse samples as runs of consecutive indices (see module doc)."""

    origin: float  # the grid covers [origin, origin + n·cell]² (both axes)
    cell: float
    n: int
    start: NDArray[np.int32]  # (n·n + 1,) CSR offsets into runs
    runs: NDArray[np.int32]  # (R, 2): first and last sample index of each run
    padded: NDArray[np.float64]  # (m + 2, 2): coarse samples with one wrapped on each side
    spacing: float  # the reference's largest coarse-sample spacing
    # (n·n, CERT_COLUMNS) per cell: [certified, lo, hi, θ at the centre, ∂θ/∂x, ∂θ/∂y,
    # ½∂²θ/∂x², ∂²θ/∂x∂y, ½∂²θ/∂y², κ, largest one-step δ] (see _certify,
    # _add_start_hessian and _certified_one)
    certified: NDArray[np.float64]


def _remainder_bound(coeffs: NDArray[np.float64], h: float, order: int, degree: int) -> float:
    """Lagrange bound of the degree-``degree`` Taylor remainder of the ``order``-th
    derivative over |s| ≤ h/2, for x and y: (h/2)^(D+1−o)/(D+1−o)!·max|x^(D+1)|."""
    k = np.arange(1, coeffs.shape[0] + 1, dtype=np.float64)
    p = degree + 1
    amp_x = np.hypot(coeffs[:, 0], coeffs[:, 1])
    amp_y = np.hypot(coeffs[:, 2], coeffs[:, 3])
    top = max(float(np.sum(k**p * amp_x)), float(np.sum(k**p * amp_y)))
    e = p - order
    return (0.5 * h) ** e / math.factorial(e) * top


_TABLES: weakref.WeakKeyDictionary[Any, CurveTable] = weakref.WeakKeyDictionary()


def curve_table(shape: Any) -> CurveTable:
    """The Taylor table of ``shape`` (cached per shape object; a few ms to build)."""
    if shape in _TABLES:
        return _TABLES[shape]
    coeffs = np.asarray(shape.coeffs, dtype=np.float64)
    deg = TAYLOR_DEGREE
    tol = TABLE_TOLERANCE * float(shape.size)
    k = _MIN_SEGMENTS
    while True:
        h = 2.0 * math.pi / k
        bound = max(_remainder_bound(coeffs, h, o, deg) for o in (0, 1))
        if bound <= tol:
            break
        if k >= _MAX_SEGMENTS:
            raise ValueError(
                f"the curve has too much high-harmonic content for a {deg}-degree table "
                f"of {k} segments (remainder bound {bound:.3g} > {tol:.3g})"
            )
        k *= 2
    centres = (np.arange(k) + 0.5) * h
    coef = np.empty((k, 2, deg + 1))
    for n in range(deg + 1):
        coef[:, :, n] = efd_evaluate(shape.a0, shape.c0, coeffs, centres, n) / math.factorial(n)
    table = CurveTable(coef, h, bound)
    _TABLES[shape] = table
    return table


@numba.njit(cache=True, inline="always")
def _segment(coef, h, th):
    """The table segment of θ and the offset from its centre: ``(k, s)``."""
    kk = math.floor(th * (coef.shape[0] * _INV_TWO_PI))
    s = th - (kk + 0.5) * h
    return int(kk) & (coef.shape[0] - 1), s  # K is a power of two; wraps negative k too


@numba.njit(cache=True, inline="always")
def table_point(coef, h, th):
    """x(θ), x'(θ), x''(θ) from the table: one Horner pass per coordinate."""
    k, s = _segment(coef, h, th)
    x = coef[k, 0, TAYLOR_DEGREE]
    y = coef[k, 1, TAYLOR_DEGREE]
    dx = 0.0
    dy = 0.0
    ddx = 0.0
    ddy = 0.0
    for n in range(TAYLOR_DEGREE - 1, -1, -1):  # a compile-time trip count: unrolled
        ddx = fma(ddx, s, dx + dx)
        ddy = fma(ddy, s, dy + dy)
        dx = fma(dx, s, x)
        dy = fma(dy, s, y)
        x = fma(x, s, coef[k, 0, n])
        y = fma(y, s, coef[k, 1, n])
    return x, y, dx, dy, ddx, ddy


@numba.njit(cache=True, inline="always")
def table_point3(coef, h, th):
    """:func:`table_point` plus the third derivatives: ``(x, y, x', y', x'', y'', x‴, y‴)``."""
    k, s = _segment(coef, h, th)
    x = coef[k, 0, TAYLOR_DEGREE]
    y = coef[k, 1, TAYLOR_DEGREE]
    dx = 0.0
    dy = 0.0
    ddx = 0.0
    ddy = 0.0
    d3x = 0.0
    d3y = 0.0
    for n in range(TAYLOR_DEGREE - 1, -1, -1):
        d3x = fma(d3x, s, ddx + ddx + ddx)
        d3y = fma(d3y, s, ddy + ddy + ddy)
        ddx = fma(ddx, s, dx + dx)
        ddy = fma(ddy, s, dy + dy)
        dx = fma(dx, s, x)
        dy = fma(dy, s, y)
        x = fma(x, s, coef[k, 0, n])
        y = fma(y, s, coef[k, 1, n])
    return x, y, dx, dy, ddx, ddy, d3x, d3y


@numba.njit(cache=True)
def _refine_table(coef, h, px, py, lo, hi, th, max_iter):
    """``shapes.kernels._refine`` (the same safeguarded Newton and stopping rules, through
    :func:`~formation_env.shapes.kernels._newton_update`) on the table's curve."""
    for _ in range(max_iter):
        at = table_point(coef, h, th)
        done, new, lo, hi, r2 = _newton_update(at, px, py, th, lo, hi)
        if done:
            return th, math.sqrt(r2), at[0], at[1], at[2], at[3]
        th = new
    x, y, dx, dy, _, _ = table_point(coef, h, th)
    return th, math.sqrt((x - px) ** 2 + (y - py) ** 2), x, y, dx, dy


@numba.njit(cache=True, inline="always")
def _sq(padded, i, px, py):
    dx = padded[i, 0] - px
    dy = padded[i, 1] - py
    return dx * dx + dy * dy


#: columns of :attr:`RunGrid.certified`
CERT_COLUMNS: int = 11

#: columns of the task buffer of :func:`closest_block`, one row per refinement: the robot,
#: its point, the bracket ``[lo, hi]`` and the start θ; a certified task adds its cell's κ
#: and largest step (:func:`_certified_one`)
_T_ROBOT, _T_PX, _T_PY, _T_LO, _T_HI, _T_START, _T_KAPPA, _T_MAX_STEP = 0, 1, 2, 3, 4, 5, 6, 7
#: … and a coarse local minimum before it is queued (:func:`_queue_minima`): its sample
#: index j and the squared distances at samples j − 1, j, j + 1
_T_SAMPLE, _T_D2_BEFORE, _T_D2, _T_D2_AFTER = 8, 9, 10, 11
TASK_COLUMNS: int = 12
#: the certified one-step answer is accepted when its bound on |θ − root| is at most this
CERTIFIED_THETA_TOLERANCE: float = 1e-11
#: … and its step δ so small that extrapolating the point and tangent over it leaves
#: M4·|δ|³/6 ≤ this times the shape's size (see :func:`_certified_one`)
_EXTRAPOLATION_TOLERANCE = 1e-13


@numba.njit(cache=True, inline="always")
def _samples_scanned(g_start, g_runs, cell, m):
    """How many coarse samples :func:`_queue_minima` scans for a point in grid cell
    ``cell`` (all ``m`` outside the grid): a bound on its local minima, so on its rows."""
    if cell < 0:
        return m
    count = 0
    for r in range(g_start[cell], g_start[cell + 1]):
        count += g_runs[r, 1] - g_runs[r, 0] + 1
    return count


@numba.njit(cache=True, inline="always")
def _queue_minima(padded, spacing, g_start, g_runs, cell, px, py, q, tasks, nt):
    """Append to ``tasks`` every coarse local minimum of (px, py) that the reference would
    refine (the tests of ``shapes.kernels._closest_range``, on the runs of grid cell
    ``cell``, or on every sample where ``cell`` is −1); returns the new task count."""
    m = padded.shape[0] - 2
    hc = 2.0 * math.pi / m
    inside = cell >= 0
    if inside:
        r0 = g_start[cell]
        r1 = g_start[cell + 1]
    else:  # outside the grid: every sample, as one run
        r0 = 0
        r1 = 1
    # one pass: the best sample, and every local minimum as a tentative row holding only
    # (j, three squared distances); local minima are few, so the test is rarely true
    best = 1e300
    n0 = nt
    for r in range(r0, r1):
        lo = g_runs[r, 0] if inside else 0
        hi = g_runs[r, 1] if inside else m - 1
        dm = _sq(padded, lo, px, py)
        dj = _sq(padded, lo + 1, px, py)
        for j in range(lo, hi + 1):
            dp = _sq(padded, j + 2, px, py)
            best = min(best, dj)
            if dj <= dm and dj <= dp:
                tasks[nt, _T_SAMPLE] = j
                tasks[nt, _T_D2_BEFORE] = dm
                tasks[nt, _T_D2] = dj
                tasks[nt, _T_D2_AFTER] = dp
                nt += 1
            dm = dj
            dj = dp
    # queue, in order, the minima within √best + spacing (the reference's margin); row
    # ``kept`` ≤ t is written only after row t is read
    margin = math.sqrt(best) + spacing
    margin2 = margin * margin
    kept = n0
    for t in range(n0, nt):
        dj = tasks[t, _T_D2]
        if dj <= margin2:
            th0 = int(tasks[t, _T_SAMPLE]) * hc
            start = _parabola_start(th0, hc, tasks[t, _T_D2_BEFORE], dj, tasks[t, _T_D2_AFTER])
            tasks[kept, _T_ROBOT] = q
            tasks[kept, _T_LO] = th0 - hc
            tasks[kept, _T_HI] = th0 + hc
            tasks[kept, _T_START] = start
            tasks[kept, _T_PX] = px
            tasks[kept, _T_PY] = py
            kept += 1
    return kept


@numba.njit(cache=True, inline="always")
def _newton_step(coef, h, th, lo, hi, px, py):
    """One step of :func:`~formation_env.shapes.kernels._newton_update`'s safeguarded
    Newton with selects instead of jumps: ``(θ_next, lo, hi)``."""
    x, y, dx, dy, ddx, ddy = table_point(coef, h, th)
    rx = x - px
    ry = y - py
    g = rx * dx + ry * dy
    hh = dx * dx + dy * dy + rx * ddx + ry * ddy
    neg = g < 0.0
    lo = th if neg else lo
    hi = hi if neg else th
    den = hh if hh > 0.0 else dx * dx + dy * dy
    new = th - g / den
    # converged (the step may round to θ, a bracket end): stay, as _newton_update does
    stay = abs(new - th) < 1e-10
    inside = lo < new < hi
    return (th if stay else (new if inside else 0.5 * (lo + hi))), lo, hi


@numba.njit(cache=True, inline="always")
def _finish(coef, h, tasks, t, th, lo, hi):
    """The evaluation at the last iterate, checked with the stopping rules of
    :func:`~formation_env.shapes.kernels._newton_update`; the rare task that fails them (a
    start far from the root, or a point near a centre of curvature, where θ converges
    slowly) goes on in the safeguarded loop from there, in its bracket."""
    px = tasks[t, _T_PX]
    py = tasks[t, _T_PY]
    at = table_point(coef, h, th)
    done, new, lo, hi, r2 = _newton_update(at, px, py, th, lo, hi)
    if done:
        return th, math.sqrt(r2), at[0], at[1], at[2], at[3]
    return _refine_table(coef, h, px, py, lo, hi, new, 30)


@numba.njit(cache=True, inline="always")
def _solve_pair(coef, h, tasks, a, b):
    """Two refinements, ``(θ, distance, x, y, x', y')`` each.

    Why two at once and no jumps: a refinement is a chain of dependent evaluations, so one
    alone runs at the latency of an evaluation. Two Newton steps from the parabola start
    (error O(h²)) run here for both tasks in the same straight-line code (the bracket and
    the Gauss-Newton switch are selects), so the CPU overlaps the two chains; the next
    evaluation is then checked (:func:`_finish`).
    """
    ta = tasks[a, _T_START]
    la = tasks[a, _T_LO]
    ha = tasks[a, _T_HI]
    tb = tasks[b, _T_START]
    lb = tasks[b, _T_LO]
    hb = tasks[b, _T_HI]
    pxa = tasks[a, _T_PX]
    pya = tasks[a, _T_PY]
    pxb = tasks[b, _T_PX]
    pyb = tasks[b, _T_PY]
    for _ in range(2):
        ta, la, ha = _newton_step(coef, h, ta, la, ha, pxa, pya)
        tb, lb, hb = _newton_step(coef, h, tb, lb, hb, pxb, pyb)
    return _finish(coef, h, tasks, a, ta, la, ha), _finish(coef, h, tasks, b, tb, lb, hb)


@numba.njit(cache=True, inline="always")
def _certified_one(coef, h, tasks, t):
    """A certified task in one curve evaluation: ``(ok, θ, distance, x, y, x', y')``.

    Why it is exact: in a certified cell g' ≥ m > 0 and |g''| ≤ M on the interval for
    every point of the cell, so from θ0 the Newton step δ = −g/g' gives θ1 = θ0 + δ with
    |θ0 − θ*| ≤ |δ|·g'(θ0)/m and |θ1 − θ*| ≤ M/(2 g'(θ0))·|θ0 − θ*|² ≤ κ·(δ·g'(θ0))²,
    κ = M/(2m³) (stored per cell). When that bound is at most
    :data:`CERTIFIED_THETA_TOLERANCE`, θ1 is kept, and the curve point and tangent at θ1
    come from the Taylor expansion at θ0 (x‴ is evaluated too; what is left is at most
    M4·|δ|³/6, and δ is bounded so that this is :data:`_EXTRAPOLATION_TOLERANCE` times the
    size). Otherwise (``ok`` false: a start far from the root) the caller refines."""
    th = tasks[t, _T_START]
    px = tasks[t, _T_PX]
    py = tasks[t, _T_PY]
    x, y, dx, dy, ddx, ddy, d3x, d3y = table_point3(coef, h, th)
    rx = x - px
    ry = y - py
    g = rx * dx + ry * dy
    gp = dx * dx + dy * dy + rx * ddx + ry * ddy
    d = -g / gp
    e = d * gp
    th1 = th + d
    ok = (
        (tasks[t, _T_KAPPA] * (e * e) <= CERTIFIED_THETA_TOLERANCE)
        & (abs(d) <= tasks[t, _T_MAX_STEP])
        & (gp > 0.0)
    )
    x1 = x + d * (dx + 0.5 * d * (ddx + d * d3x / 3.0))
    y1 = y + d * (dy + 0.5 * d * (ddy + d * d3y / 3.0))
    dx1 = dx + d * (ddx + 0.5 * d * d3x)
    dy1 = dy + d * (ddy + 0.5 * d * d3y)
    dist = math.sqrt((x1 - px) ** 2 + (y1 - py) ** 2)
    return ok, th1, dist, x1, y1, dx1, dy1


@numba.njit(cache=True, inline="always")
def _solve_certified(coef, h, tasks, t0, t1, out, q0):
    """Certified tasks ``[t0, t1)`` (one per robot; an even count), two at a time so that
    their evaluations overlap; a task whose one-step bound fails goes on from its Newton
    iterate in the safeguarded loop (usually one more, checked, evaluation)."""
    for t in range(t0, t1, 2):
        ra = _certified_one(coef, h, tasks, t)
        rb = _certified_one(coef, h, tasks, t + 1)
        for k in range(2):
            ok, th, dist, x, y, tx, ty = ra if k == 0 else rb
            tk = t + k
            if not ok:
                lo = tasks[tk, _T_LO]
                hi = tasks[tk, _T_HI]
                # from the iterate if it is in the interval (a NaN is not), else the start
                th = th if lo <= th <= hi else tasks[tk, _T_START]
                th, dist, x, y, tx, ty = _refine_table(
                    coef, h, tasks[tk, _T_PX], tasks[tk, _T_PY], lo, hi, th, 30
                )
            r = int(tasks[tk, _T_ROBOT]) - q0
            out[r, 0] = th
            out[r, 1] = dist
            out[r, 2] = x
            out[r, 3] = y
            out[r, 4] = tx
            out[r, 5] = ty


@numba.njit(cache=True, inline="always")
def _solve_rows(coef, h, tasks, t0, t1, out, q0):
    """Solve task rows ``[t0, t1)`` (an even count) in pairs; keep each robot's nearest."""
    for t in range(t0, t1, 2):
        res_a, res_b = _solve_pair(coef, h, tasks, t, t + 1)
        for k in range(2):
            th, dist, x, y, tx, ty = res_a if k == 0 else res_b
            r = int(tasks[t + k, _T_ROBOT]) - q0
            if dist < out[r, 1]:
                out[r, 0] = th
                out[r, 1] = dist
                out[r, 2] = x
                out[r, 3] = y
                out[r, 4] = tx
                out[r, 5] = ty


@numba.njit(cache=True)
def closest_block(table, grid, xy, q0, q1, out, tasks):
    """``out[q − q0] = (θ mod 2π, distance, x, y, x', y')``: the closest curve point of
    robots ``q0 ≤ q < q1`` of ``xy (M, 2)``, on the curve of ``table`` (a
    :class:`CurveTable`) with the candidates of ``grid`` (a :class:`RunGrid`).

    The candidates and tests are the reference's (``shapes.kernels._closest_range``): the
    best coarse sample, then every coarse local minimum within ``√best + spacing``, each
    refined in ``θ_j ± h`` from the vertex of its parabola; the nearest wins, ties to the
    lower sample. In a *certified* cell (``g_cert``, see :func:`_certify`) the answer is the
    unique minimum of one interval, refined directly without the scan. ``tasks (≥ m + 3,
    TASK_COLUMNS)`` is scratch (m coarse samples: a robot may need a row per sample); a
    few hundred rows let the solve loop run long.
    """
    coef = table.coef
    h = table.h
    padded = grid.padded
    spacing = grid.spacing
    g_origin = grid.origin
    g_cell = grid.cell
    g_n = grid.n
    g_start = grid.start
    g_runs = grid.runs
    g_cert = grid.certified
    m = padded.shape[0] - 2
    cap = tasks.shape[0]
    q = q0
    while q < q1:
        # queue the refinements of as many robots as fit, then solve them in one pass;
        # tasks of uncertified robots fill rows [0, nt), those of certified ones [ct, cap)
        nt = 0
        ct = cap
        qs = q
        while q < q1:
            px = xy[q, 0]
            py = xy[q, 1]
            fx = (px - g_origin) / g_cell
            fy = (py - g_origin) / g_cell
            cell = -1
            ix = 0
            iy = 0
            if 0.0 <= fx < g_n and 0.0 <= fy < g_n:
                ix = int(fx)
                iy = int(fy)
                cell = iy * g_n + ix
            cert = cell if cell >= 0 and g_cert[cell, 0] != 0.0 else -1
            # the rows robot q may take: one if certified, else one per sample it scans
            # (with ties, at the centre of a circle, most samples are local minima), and
            # the two that make both counts even
            need = 1 if cert >= 0 else _samples_scanned(g_start, g_runs, cell, m)
            if nt + need + 2 > ct:
                if nt == 0 and ct == cap:
                    raise ValueError("closest_block: the task buffer is too small")
                break
            out[q - q0, 1] = 1e300
            if cert >= 0:
                # one interval holds the global minimum and the distance is convex on it
                # for every point of the cell: one Newton step (_certified_one), started
                # from the centre's θ moved along its second-order Taylor expansion
                ux = px - (g_origin + (ix + 0.5) * g_cell)
                uy = py - (g_origin + (iy + 0.5) * g_cell)
                lo = g_cert[cert, 1]
                hi = g_cert[cert, 2]
                t0 = (
                    g_cert[cert, 3]
                    + ux * (g_cert[cert, 4] + ux * g_cert[cert, 6] + uy * g_cert[cert, 7])
                    + uy * (g_cert[cert, 5] + uy * g_cert[cert, 8])
                )
                ct -= 1
                tasks[ct, _T_ROBOT] = q
                tasks[ct, _T_LO] = lo
                tasks[ct, _T_HI] = hi
                tasks[ct, _T_START] = min(max(t0, lo), hi)
                tasks[ct, _T_PX] = px
                tasks[ct, _T_PY] = py
                tasks[ct, _T_KAPPA] = g_cert[cert, 9]
                tasks[ct, _T_MAX_STEP] = g_cert[cert, 10]
            else:
                nt = _queue_minima(padded, spacing, g_start, g_runs, cell, px, py, q, tasks, nt)
            q += 1
        # even counts: a copy of the last task, solved twice (the gap holds ≥ 2 rows)
        if nt % 2 == 1:
            for col in range(TASK_COLUMNS):
                tasks[nt, col] = tasks[nt - 1, col]
        if (cap - ct) % 2 == 1:
            ct -= 1
            for col in range(TASK_COLUMNS):
                tasks[ct, col] = tasks[ct + 1, col]
        # a robot's tasks are in sample order: ties go to the first
        _solve_rows(coef, h, tasks, 0, nt + nt % 2, out, q0)
        _solve_certified(coef, h, tasks, ct, cap, out, q0)
        for k in range(qs - q0, q - q0):
            if out[k, 1] == 1e300:  # the best sample always qualifies
                out[k, 0] = 0.0
                out[k, 2], out[k, 3], out[k, 4], out[k, 5], _, _ = table_point(coef, h, 0.0)
            out[k, 0] = mod_2pi(out[k, 0])


@numba.njit(cache=True)
def _spacing(coarse):
    m = coarse.shape[0]
    spacing = 0.0
    for j in range(m):
        jn = (j + 1) % m
        spacing = max(
            spacing, (coarse[jn, 0] - coarse[j, 0]) ** 2 + (coarse[jn, 1] - coarse[j, 1]) ** 2
        )
    return math.sqrt(spacing)


@numba.njit(cache=True)
def _build_runs(coarse, origin, cell, n, spacing):
    """Per cell: the samples within ``best + 2·half-diagonal + spacing`` of its centre, as
    runs of consecutive indices (two passes: count, then fill)."""
    m = coarse.shape[0]
    half_diag = 0.5 * cell * math.sqrt(2.0)
    counts = np.zeros(n * n + 1, dtype=np.int32)
    runs = np.empty((0, 2), dtype=np.int32)
    fill = np.empty(0, dtype=np.int32)
    dc = np.empty(m)
    for rep in range(2):
        if rep == 1:
            for c in range(n * n):
                counts[c + 1] += counts[c]
            runs = np.empty((counts[n * n], 2), dtype=np.int32)
            fill = counts[:-1].copy()
        for iy in range(n):
            cy = origin + (iy + 0.5) * cell
            for ix in range(n):
                cx = origin + (ix + 0.5) * cell
                best = 1e300
                for j in range(m):
                    d = math.sqrt((coarse[j, 0] - cx) ** 2 + (coarse[j, 1] - cy) ** 2)
                    dc[j] = d
                    best = min(best, d)
                bound = best + 2.0 * half_diag + spacing + 1e-9 * (1.0 + best)
                c = iy * n + ix
                j = 0
                while j < m:
                    if dc[j] > bound:
                        j += 1
                        continue
                    first = j
                    while j + 1 < m and dc[j + 1] <= bound:
                        j += 1
                    if rep == 0:
                        counts[c + 1] += 1
                    else:
                        runs[fill[c], 0] = first
                        runs[fill[c], 1] = j
                        fill[c] += 1
                    j += 1
    return counts, runs


class _DenseCurve(NamedTuple):
    """What the certificate reads of a curve: its EFD (``a0``, ``c0``, ``coeffs``, for
    exact evaluation), the curve and its first three derivatives at ``_CERT_SAMPLES`` even
    θ (``points``, ``d1``, ``d2``, ``d3``, each ``(S, 2)``), the bounds ``(M1, …, M4)`` on
    its derivatives and the shape's size."""

    a0: float
    c0: float
    coeffs: NDArray[np.float64]
    points: NDArray[np.float64]
    d1: NDArray[np.float64]
    d2: NDArray[np.float64]
    d3: NDArray[np.float64]
    bounds: NDArray[np.float64]
    size: float


@numba.njit(cache=True)
def _certify(curve, grid):
    """Per cell, whether one refinement suffices, with its interval and start.

    A cell qualifies when its candidate samples form one run [a, b] (not the whole curve):
    the global minimum of any point of the cell lies within half a sample of a candidate
    (see :func:`_build_runs`), so in ``[θ_a − h, θ_b + h]``. It is *certified* when the
    squared distance is strictly convex there for every point of the cell:
    ``g'(θ) = |x'|² + (x − p)·x'' > 0``. That is affine in p, so its minimum over the cell
    is at a corner; over θ it is checked on ``dense`` samples (spacing δ) with the
    Lipschitz margin ``L·δ/2``, ``L = 3·M1·M2 + (R + M1·δ)·M3`` (M_k bounds the k-th
    derivative of the curve from the harmonics, R the farthest corner-to-curve distance
    seen). Then g has a single root in the interval, and the safeguarded Newton finds it
    from any start in it. Also stored: θ of the cell centre's closest point and its
    gradient ∂θ/∂p = x'(θ)/g'(θ); :func:`_add_start_hessian` adds the second derivatives,
    and the query starts from that quadratic (error O(cell³)).

    ``curve`` is a :class:`_DenseCurve`; ``grid`` a :class:`RunGrid` whose ``certified``
    is not read (this builds it).
    """
    a0 = curve.a0
    c0 = curve.c0
    coeffs = curve.coeffs
    dense = curve.points
    d1 = curve.d1
    d2 = curve.d2
    d3 = curve.d3
    bounds = curve.bounds
    size = curve.size
    start = grid.start
    runs = grid.runs
    origin = grid.origin
    cell = grid.cell
    n = grid.n
    m = grid.padded.shape[0] - 2
    nd = dense.shape[0]
    delta = 2.0 * math.pi / nd
    hc = 2.0 * math.pi / m
    m1 = bounds[0]
    m2 = bounds[1]
    m3 = bounds[2]
    m4 = bounds[3]
    out = np.zeros((n * n, CERT_COLUMNS))
    for c in range(n * n):
        if start[c + 1] - start[c] != 1:
            continue
        a = runs[start[c], 0]
        b = runs[start[c], 1]
        if b - a + 1 >= m - 2:
            continue
        lo = a * hc - hc
        hi = b * hc + hc
        iy = c // n
        ix = c - iy * n
        x0 = origin + ix * cell
        y0 = origin + iy * cell
        k0 = int(math.floor(lo / delta))
        k1 = int(math.ceil(hi / delta))
        worst = 1e300
        reach = 0.0
        gpp = 0.0  # the largest |g''| seen (for κ below)
        for k in range(k0, k1 + 1):
            kk = k % nd
            third = 3.0 * (d1[kk, 0] * d2[kk, 0] + d1[kk, 1] * d2[kk, 1])
            for corner in range(4):
                px = x0 + (cell if corner & 1 else 0.0)
                py = y0 + (cell if corner & 2 else 0.0)
                rx = dense[kk, 0] - px
                ry = dense[kk, 1] - py
                gp = d1[kk, 0] ** 2 + d1[kk, 1] ** 2 + rx * d2[kk, 0] + ry * d2[kk, 1]
                worst = min(worst, gp)
                reach = max(reach, math.sqrt(rx * rx + ry * ry))
                gpp = max(gpp, abs(third + rx * d3[kk, 0] + ry * d3[kk, 1]))
        lip = 3.0 * m1 * m2 + (reach + m1 * delta) * m3
        if worst - 0.5 * lip * delta <= 1e-9 * m1 * m1:
            continue
        # the centre's closest point in the interval (unique by convexity), refined from
        # the nearest dense sample
        cx = x0 + 0.5 * cell
        cy = y0 + 0.5 * cell
        best = 1e300
        th0 = 0.5 * (lo + hi)
        for k in range(k0, k1 + 1):
            th = k * delta
            if th <= lo or th >= hi:
                continue
            kk = k % nd
            dd = (dense[kk, 0] - cx) ** 2 + (dense[kk, 1] - cy) ** 2
            if dd < best:
                best = dd
                th0 = th
        th, _, x, y, dx, dy = _refine(a0, c0, coeffs, cx, cy, lo, hi, th0, 60)
        _, _, _, _, ddx, ddy = _efd_point(a0, c0, coeffs, th)
        gp = dx * dx + dy * dy + (x - cx) * ddx + (y - cy) * ddy
        out[c, 0] = 1.0
        out[c, 1] = lo
        out[c, 2] = hi
        out[c, 3] = th
        out[c, 4] = dx / gp
        out[c, 5] = dy / gp
        # one Newton step from θ0 with step δ lands within κ·(δ·g'(θ0))² of the root, for
        # every point of the cell (see _certified_one): κ = M/(2m³), m bounds g' below
        # and M bounds |g''| above. g'' = 3x'·x'' + (x − p)·x‴ is affine in p too: its
        # largest size is at a corner, checked on the samples with the margin of its
        # Lipschitz bound 3·M2² + 4·M1·M3 + (R + M1·δ)·M4 (and never above lip)
        lip3 = 3.0 * m2 * m2 + 4.0 * m1 * m3 + (reach + m1 * delta) * m4
        big_m = min(gpp + 0.5 * lip3 * delta, lip)
        m_low = worst - 0.5 * lip * delta
        out[c, 9] = big_m / (2.0 * m_low * m_low * m_low)
        out[c, 10] = (6.0 * _EXTRAPOLATION_TOLERANCE * size / m4) ** (1.0 / 3.0)
    return out


def _add_start_hessian(
    shape: Any, cert: NDArray[np.float64], origin: float, cell: float, n: int
) -> None:
    """Fill the certified rows' second-order start terms in place.

    Why: the linear start leaves θ 5e-6 off (median; 3e-4 at the 99th percentile), so
    the refinement took two Newton steps before the checked one. With the Hessian the
    start is 4e-8 off (median) and one step suffices nearly everywhere. From the implicit
    function theorem on G(θ, p) = (x(θ) − p)·x'(θ) = 0, with g' = ∂G/∂θ and θ_j = x'_j/g':
    ``∂²θ/∂p_i∂p_j = (x''_i θ_j + x''_j θ_i)/g' − x'_i θ_j (3 x'·x'' + (x − p)·x‴)/g'²``.
    """
    rows = np.nonzero(cert[:, 0] > 0)[0]
    if rows.size == 0:
        return
    th = cert[rows, 3]
    iy, ix = np.divmod(rows, n)
    centre = origin + (np.stack([ix, iy], axis=-1) + 0.5) * cell  # (R, 2)
    coeffs = np.asarray(shape.coeffs, dtype=np.float64)
    x0, x1, x2, x3 = (efd_evaluate(shape.a0, shape.c0, coeffs, th, o) for o in range(4))
    r = x0 - centre
    gp = np.sum(x1 * x1, axis=-1) + np.sum(r * x2, axis=-1)  # (R,)
    gpt = 3.0 * np.sum(x1 * x2, axis=-1) + np.sum(r * x3, axis=-1)
    tj = x1 / gp[:, None]  # (R, 2)
    hess = (x2[:, :, None] * tj[:, None, :] + tj[:, :, None] * x2[:, None, :]) / gp[:, None, None]
    hess -= x1[:, :, None] * tj[:, None, :] * (gpt / gp**2)[:, None, None]  # (R, 2, 2)
    cert[rows, 6] = 0.5 * hess[:, 0, 0]
    cert[rows, 7] = 0.5 * (hess[:, 0, 1] + hess[:, 1, 0])
    cert[rows, 8] = 0.5 * hess[:, 1, 1]


def _derivative_bounds(coeffs: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(M1, …, M4)``: bounds on the curve's first four derivatives (harmonic sums)."""
    k = np.arange(1, coeffs.shape[0] + 1, dtype=np.float64)
    amp = np.sqrt((coeffs**2).sum(axis=1))
    return np.array([float(np.sum(k**p * amp)) for p in (1, 2, 3, 4)])


_GRIDS: weakref.WeakKeyDictionary[Any, dict[float, RunGrid]] = weakref.WeakKeyDictionary()


def run_grid(shape: Any, half_size: float, cells: int = GRID_CELLS) -> RunGrid:
    """The closest-point grid of ``shape`` over ``[−half_size, half_size]²`` with ``cells``
    cells a side (cached per shape object: 0.5-0.8 s to build with the certificate at the
    default 256, then every step reuses it)."""
    per = _GRIDS.setdefault(shape, {})
    key = (float(half_size), int(cells))
    if key not in per:
        coarse = np.ascontiguousarray(shape._coarse, dtype=np.float64)
        spacing = float(_spacing(coarse))
        n = int(cells)
        origin = -key[0] * (1.0 + 1e-9)
        cell = 2.0 * -origin / n
        start, runs = _build_runs(coarse, origin, cell, n, spacing)
        padded = np.concatenate([coarse[-1:], coarse, coarse[:1]])
        coeffs = np.ascontiguousarray(shape.coeffs, dtype=np.float64)
        theta = np.arange(_CERT_SAMPLES) * (2.0 * math.pi / _CERT_SAMPLES)
        dense, d1, d2, d3 = (
            np.ascontiguousarray(efd_evaluate(shape.a0, shape.c0, coeffs, theta, o))
            for o in (0, 1, 2, 3)
        )
        curve = _DenseCurve(
            float(shape.a0), float(shape.c0), coeffs, dense, d1, d2, d3,
            _derivative_bounds(coeffs), float(shape.size),
        )  # fmt: skip
        runs_only = RunGrid(
            origin, cell, n, start, runs, padded, spacing, np.empty((0, CERT_COLUMNS))
        )
        certified = _certify(curve, runs_only)
        _add_start_hessian(shape, certified, origin, cell, n)
        per[key] = RunGrid(origin, cell, n, start, runs, padded, spacing, certified)
    return per[key]

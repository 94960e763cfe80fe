"""Numerical health report of a shape's implicit polynomial.

Users of the potential-field law need to know where it can fail: where ``‖∇F‖`` nearly
vanishes on the curve (the min-norm law (25) divides by it), where F has critical points
off the curve (the flow stalls there), and whether F has real zeros away from the curve
(robots could "arrive" at a phantom curve).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from formation_env.shapes.kernels import PARALLEL_THRESHOLD

if TYPE_CHECKING:
    from formation_env.shapes.shape import Shape

__all__ = [
    "RESIDUAL_BAR",
    "SIGN_CHECK_ARENA",
    "SIGN_CHECK_GRID",
    "check_bars",
    "critical_points",
    "curve_residual",
    "diagnose",
    "grid_sign_errors",
]

#: largest on-curve residual ``|F|/‖∇F‖`` accepted, in units of the shape's size
RESIDUAL_BAR = 1e-6
#: grid points closer than this fraction of the size to the curve are not sign-checked
SIGN_MARGIN = 0.02
#: the square ``center ± arena·size`` and the grid of the sign check at construction: the
#: defaults of :func:`diagnose`, so that every constructed shape passes its health report
#: (121 and 81 point grids are subsets of this one)
SIGN_CHECK_ARENA = 3.0
SIGN_CHECK_GRID = 241
_RESIDUAL_SAMPLES = 8192


def curve_residual(shape: Shape) -> np.ndarray:
    """``|F|/‖∇F‖ / size`` at 8192 equally spaced curve parameters: the first-order
    distance from the curve to the IP's zero set, relative to the shape's size."""
    theta = np.linspace(0.0, 2.0 * np.pi, _RESIDUAL_SAMPLES, endpoint=False)
    f_c, g_c = _serial_ip(shape, shape.efd(theta))
    gn = np.linalg.norm(g_c, axis=-1)
    return np.abs(f_c) / np.maximum(gn, 1e-300) / shape.size


def _serial_ip(shape: Shape, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F and ∇F at ``pts (K, 2)`` in chunks below the parallel kernel's threshold.

    Why: these checks run at every shape construction; staying on the serial kernel (which
    construction compiles anyway) spares a cold start the parallel kernel's compilation.
    """
    step = PARALLEL_THRESHOLD - 1
    parts = [shape.ip_and_gradient(pts[i : i + step]) for i in range(0, len(pts), step)]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _grid_inside(curve: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Point in polygon for every ``(xs[i], ys[j])`` of a grid, ``(len(xs), len(ys))``.

    Even-odd crossing count along each grid row: O(rows · edges) instead of the
    O(points · edges) of a per-point test, so that a 241² grid against a 4096-gon takes
    milliseconds (this check runs at every shape construction).
    """
    p = curve
    q = np.roll(curve, -1, axis=0)
    py, qy = p[:, 1][None, :], q[:, 1][None, :]
    y = ys[:, None]
    crosses = (py > y) != (qy > y)  # (G, K): edge k straddles row j
    dy = np.where(crosses, qy - py, 1.0)
    xint = p[:, 0][None, :] + (y - py) * (q[:, 0] - p[:, 0])[None, :] / dy
    inside = np.zeros((len(xs), len(ys)), dtype=bool)
    for j in range(len(ys)):
        cx = np.sort(xint[j][crosses[j]])
        right = len(cx) - np.searchsorted(cx, xs, side="right")  # crossings right of x
        inside[:, j] = right % 2 == 1
    return inside


def grid_sign_errors(
    shape: Shape, arena: float = SIGN_CHECK_ARENA, grid: int = SIGN_CHECK_GRID
) -> int:
    """Grid points of ``center ± arena·size`` farther than ``0.02·size`` from the curve
    where the sign of F disagrees with the curve's inside (``F < 0`` inside)."""
    half = arena * shape.size
    xs = np.linspace(-half, half, grid) + shape.center[0]
    ys = np.linspace(-half, half, grid) + shape.center[1]
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx, gy], axis=-1)
    flat = pts.reshape(-1, 2)
    f = _serial_ip(shape, flat)[0].reshape(grid, grid)
    dist, _ = shape._tree.query(flat)
    far = dist.reshape(grid, grid) > SIGN_MARGIN * shape.size
    inside = _grid_inside(shape._curve, xs, ys)
    return int(np.sum(far & ((f < 0) != inside)))


def check_bars(shape: Shape) -> None:
    """Refuse an IP that does not represent its curve: the on-curve residual must be at
    most :data:`RESIDUAL_BAR` and F's sign must match the inside on the check grid.

    Why: a polynomial failing these bars gives robots on the curve a non-zero distance
    reward and sends the potential-field law elsewhere. This happens for elongated
    contours (aspect beyond ~5:1 with many harmonics): a degree-2n polynomial on a square
    frame then needs more than float64's dynamic range near the thin curve.

    Raises:
        ValueError: with the measured residual and the number of sign errors.
    """
    resid = float(curve_residual(shape).max())
    errors = grid_sign_errors(shape) if resid <= RESIDUAL_BAR else -1
    if resid <= RESIDUAL_BAR and errors == 0:
        return
    extent = np.ptp(shape._curve, axis=0)
    aspect = float(extent.max() / max(extent.min(), 1e-300))
    signs = (
        f"F has the wrong sign at {errors} of {SIGN_CHECK_GRID}² grid points"
        if errors > 0
        else "the sign of F was not checked"
    )
    raise ValueError(
        f"the implicit polynomial of shape {shape.name!r} (degree {shape.degree}, "
        f"bounding-box aspect {aspect:.3g}:1) misses its bars: on-curve residual "
        f"{resid:.3g}·size (bar {RESIDUAL_BAR:g}), {signs}; float64 cannot resolve this "
        "polynomial near the curve. Use fewer harmonics or a less elongated contour"
    )


def critical_points(shape: Shape, arena: float = 3.0, grid: int = 241) -> list[dict[str, Any]]:
    """Critical points of F (∇F = 0) in the square ``center ± arena·size``.

    Candidates are grid local minima of ``‖∇F‖``; Newton's method on ∇F with the analytic
    Hessian refines them. Each record gives the location, F, the kind (``min``, ``max``,
    ``saddle``), the distance to the curve and whether it is a *trap*: an extremum off the
    curve where the phase-1 flow of eq. (25) comes to rest (a maximum with ``F <= 0`` or a
    minimum with ``F >= 0``; interior minima repel the flow and are not traps).
    """
    half = arena * shape.size
    cx, cy = shape.center
    xs = np.linspace(cx - half, cx + half, grid)
    ys = np.linspace(cy - half, cy + half, grid)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx, gy], axis=-1)  # (G, G, 2)
    _, grad = shape.ip_and_gradient(pts)
    gn = np.linalg.norm(grad, axis=-1)
    inner = gn[1:-1, 1:-1]
    is_min = np.ones_like(inner, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min &= inner <= gn[1 + di : grid - 1 + di, 1 + dj : grid - 1 + dj]
    cand = pts[1:-1, 1:-1][is_min]  # (C, 2)
    if len(cand) == 0:
        return []
    x = cand.copy()
    for _ in range(30):
        _, g = shape.ip_and_gradient(x)
        h = shape.ip_hessian(x)
        det = h[:, 0, 0] * h[:, 1, 1] - h[:, 0, 1] * h[:, 1, 0]
        ok = np.abs(det) > 1e-300
        safe = np.where(ok, det, 1.0)
        dx = np.where(
            ok[:, None],
            np.stack(
                [
                    (h[:, 1, 1] * g[:, 0] - h[:, 0, 1] * g[:, 1]) / safe,
                    (-h[:, 1, 0] * g[:, 0] + h[:, 0, 0] * g[:, 1]) / safe,
                ],
                axis=-1,
            ),
            0.0,
        )
        step = np.linalg.norm(dx, axis=-1, keepdims=True)
        cap = 0.05 * shape.size
        x = x - dx * np.minimum(1.0, cap / np.maximum(step, 1e-300))
    f, g = shape.ip_and_gradient(x)
    h = shape.ip_hessian(x)
    hess_scale = np.abs(h).reshape(len(x), -1).max(axis=1)
    converged = np.linalg.norm(g, axis=-1) <= 1e-7 * np.maximum(1.0, hess_scale * shape.size)
    inside_box = np.all(np.abs(x - shape.center) <= half, axis=-1)
    keep = converged & inside_box
    x, f, h = x[keep], f[keep], h[keep]
    records: list[dict[str, Any]] = []
    tol = 1e-4 * shape.size
    for xi, fi, hi in zip(x, f, h, strict=True):
        if any(np.linalg.norm(xi - r["xy"]) < tol for r in records):
            continue
        eig = np.linalg.eigvalsh(hi)
        kind = "min" if eig[0] > 0 else "max" if eig[1] < 0 else "saddle"
        _, dist = shape.closest(xi)
        off_curve = float(dist) > 0.02 * shape.size
        records.append(
            {
                "xy": xi,
                "F": float(fi),
                "kind": kind,
                "distance_to_curve": float(dist),
                # inside (F < 0) the flow climbs F, outside it descends: a maximum with
                # F <= 0 or a minimum with F >= 0 attracts it (phantom zeros included)
                "trap": bool(
                    off_curve
                    and ((kind == "max" and fi <= 1e-9) or (kind == "min" and fi >= -1e-9))
                ),
            }
        )
    for r in records:
        r["xy"] = [float(v) for v in r["xy"]]
    return records


def diagnose(shape: Shape, arena: float = 3.0, grid: int = 241) -> dict[str, Any]:
    """Residuals, gradient range, critical points and phantom zeros of ``shape``'s IP.

    Returns a JSON-friendly dict:
        ``residual_max``/``residual_mean``: ``|F|/‖∇F‖`` on the curve, over ``size``;
        ``grad_min_over_mean``: smallest ``‖∇F‖`` on the curve relative to the mean (1);
        ``critical_points``: see :func:`critical_points`; ``n_traps``;
        ``extra_zero_set``: whether F changes sign, or has a near-zero critical value,
        farther than ``0.05·size`` from the curve (a real zero set beyond the curve);
        ``sign_errors``: arena grid points farther than ``0.02·size`` from the curve whose
        sign of F disagrees with the curve's inside (:func:`grid_sign_errors`);
        ``meets_bars``: residual at most :data:`RESIDUAL_BAR` and no sign error (what
        every constructed shape satisfies at the default ``arena`` and ``grid``).
    """
    theta = np.linspace(0.0, 2.0 * np.pi, _RESIDUAL_SAMPLES, endpoint=False)
    _, g_c = shape.ip_and_gradient(shape.efd(theta))
    gn = np.linalg.norm(g_c, axis=-1)
    resid = curve_residual(shape)
    half = arena * shape.size
    xs = np.linspace(-half, half, grid) + shape.center[0]
    ys = np.linspace(-half, half, grid) + shape.center[1]
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx, gy], axis=-1)
    f = shape.ip(pts)
    _, dist = shape.closest(pts)
    sign_errors = grid_sign_errors(shape, arena=arena, grid=grid)
    away = dist > 0.05 * shape.size
    flips_x = (np.sign(f[1:, :]) != np.sign(f[:-1, :])) & away[1:, :] & away[:-1, :]
    flips_y = (np.sign(f[:, 1:]) != np.sign(f[:, :-1])) & away[:, 1:] & away[:, :-1]
    crit = critical_points(shape, arena=arena, grid=min(grid, 161))
    phantom = [c for c in crit if c["distance_to_curve"] > 0.05 * shape.size and abs(c["F"]) < 1e-6]
    return {
        "name": shape.name,
        "n_harmonics": shape.n_harmonics,
        "degree": shape.degree,
        "size": shape.size,
        "residual_max": float(resid.max()),
        "residual_mean": float(resid.mean()),
        "grad_min_over_mean": float(gn.min() / gn.mean()),
        "critical_points": crit,
        "n_traps": int(sum(c["trap"] for c in crit)),
        "extra_zero_set": bool(flips_x.any() or flips_y.any() or phantom),
        "sign_errors": sign_errors,
        "meets_bars": bool(float(resid.max()) <= RESIDUAL_BAR and sign_errors == 0),
    }

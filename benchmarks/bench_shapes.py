"""F + ∇F evaluations per second at degree 14, and the fit time of a degree-14 shape.

Run: ``python -m benchmarks.bench_shapes``. Medians of repeated runs, with the plain numpy
Chebyshev evaluation and a naive numpy monomial sum measured side by side in the same run.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from formation_env.shapes import Shape, get_shape
from formation_env.shapes.kernels import ip_and_gradient_numpy

__all__ = ["run_benchmark", "main"]


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up (numba compilation, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _naive_monomial(shape: Shape, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The naive numpy monomial sum of eq. (5) and its derivatives."""
    center, scale = shape.ip_frame
    a = shape.ip_coefficients
    u = (xy[:, 0] - center[0]) / scale
    v = (xy[:, 1] - center[1]) / scale
    d = a.shape[0]
    up = u[None, :] ** np.arange(d)[:, None]
    vp = v[None, :] ** np.arange(d)[:, None]
    f = np.zeros_like(u)
    fu = np.zeros_like(u)
    fv = np.zeros_like(u)
    for i in range(d):
        for j in range(d - i):
            if a[i, j] == 0.0:
                continue
            f += a[i, j] * up[i] * vp[j]
            if i:
                fu += a[i, j] * i * up[i - 1] * vp[j]
            if j:
                fv += a[i, j] * j * up[i] * vp[j - 1]
    return f, np.stack([fu, fv], -1) / scale


def run_benchmark(sizes: tuple[int, ...] = (10**3, 10**4, 10**5, 10**6), repeats: int = 7) -> dict:
    """Measure and return the figures as a dict (also used by ``formation-env bench``)."""
    shape = get_shape("star")
    ip = shape.implicit
    rng = np.random.default_rng(0)
    rows = []
    for n in sizes:
        xy = shape.center + rng.uniform(-3, 3, size=(n, 2)) * shape.size
        reps = repeats if n <= 10**5 else max(3, repeats // 2)
        t_fast = _median_time(lambda xy=xy: shape.ip_and_gradient(xy), reps)
        t_np = _median_time(
            lambda xy=xy: ip_and_gradient_numpy(xy, ip.center, ip.scale, ip.cheb_coeffs), reps
        )
        t_naive = _median_time(lambda xy=xy: _naive_monomial(shape, xy), max(3, reps // 2))
        rows.append(
            {
                "points": n,
                "fast_per_s": n / t_fast,
                "numpy_cheb_per_s": n / t_np,
                "naive_monomial_per_s": n / t_naive,
            }
        )
    phi = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    r = 1 + 0.2 * np.cos(6 * phi)
    contour = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    fit = _median_time(lambda: Shape.from_points(contour, 7), 5)
    return {"degree": shape.degree, "rows": rows, "fit_seconds": fit}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    res = run_benchmark(repeats=args.repeats)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"IP kernel, degree {res['degree']} (F and ∇F together), median of runs")
    print(
        f"{'points':>9s} {'fast [M/s]':>11s} {'numpy cheb':>11s} {'naive mono':>11s} "
        f"{'fast/naive':>10s}"
    )
    for r in res["rows"]:
        print(
            f"{r['points']:9d} {r['fast_per_s'] / 1e6:11.2f} {r['numpy_cheb_per_s'] / 1e6:11.2f}"
            f" {r['naive_monomial_per_s'] / 1e6:11.2f}"
            f" {r['fast_per_s'] / r['naive_monomial_per_s']:9.1f}x"
        )
    print(f"fit of a degree-14 shape: {res['fit_seconds'] * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

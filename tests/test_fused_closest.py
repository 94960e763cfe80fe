"""The fused step's closest point (`formation_env.core.closest`) against independent
computations: the EFD itself for the Taylor table, and the reference search
(`Shape.closest`, all 256 samples, exact EFD) plus a dense brute force for the query."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from formation_env.core.closest import (
    TABLE_TOLERANCE,
    TASK_COLUMNS,
    closest_block,
    curve_table,
    run_grid,
    table_point,
)
from formation_env.shapes import get_shape, list_shapes, random_shape

LIBRARY = list_shapes()


@numba.njit
def _table_many(coef, h, theta, out):  # numba
    for i in range(theta.shape[0]):
        out[i] = table_point(coef, h, theta[i])


def _table_eval(shape, theta):
    table = curve_table(shape)
    out = np.empty((theta.shape[0], 6))
    _table_many(table.coef, table.h, theta, out)
    return table, out


def _query(shape, xy, half):
    table = curve_table(shape)
    g = run_grid(shape, half)
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    out = np.empty((xy.shape[0], 6))
    # a small task buffer, so that the queue is flushed many times
    tasks = np.empty((g.padded.shape[0] + 40, TASK_COLUMNS))
    closest_block(table, g, xy, 0, xy.shape[0], out, tasks)
    return out


@pytest.mark.parametrize("name", LIBRARY)
def test_table_is_the_curve_within_its_certified_bound(name: str) -> None:
    shape = get_shape(name)
    rng = np.random.default_rng(1)
    # angles beyond [0, 2π) too: the segment index must wrap both ways
    theta = np.concatenate([rng.uniform(-7.0, 14.0, 4000), np.arange(-4, 5) * np.pi])
    table, out = _table_eval(shape, theta)
    assert table.bound <= TABLE_TOLERANCE * shape.size
    assert table.coef.shape[0] & (table.coef.shape[0] - 1) == 0  # a power of two
    for order, cols in ((0, [0, 1]), (1, [2, 3])):
        exact = shape.efd(theta) if order == 0 else shape.efd_derivative(theta, 1)
        err = np.abs(out[:, cols] - exact).max()
        # the certified remainder plus round-off of the ~10-term Horner sum
        assert err <= table.bound + 1e-14 * shape.size, (order, err, table.bound)
    # x'' only steers Newton; it must still be close
    np.testing.assert_allclose(out[:, 4:6], shape.efd_derivative(theta, 2), atol=1e-8 * shape.size)


def test_table_segments_grow_with_harmonic_content() -> None:
    smooth = curve_table(get_shape("ellipse")).coef.shape[0]
    spiky = curve_table(get_shape("spiky_star")).coef.shape[0]
    assert smooth < spiky


@pytest.mark.parametrize("name", [*LIBRARY, "random"])
def test_fused_closest_equals_reference_search(name: str) -> None:
    rng = np.random.default_rng(7)
    shape = random_shape(rng) if name == "random" else get_shape(name)
    half = 4.0 * shape.size
    # inside the grid, on and near the curve, and outside the grid (full pass)
    xy = np.concatenate([
        rng.uniform(-half, half, (3000, 2)),
        shape.sample(500) + rng.normal(0.0, 0.01 * shape.size, (500, 2)),
        rng.uniform(-3.0 * half, 3.0 * half, (300, 2)),
    ])  # fmt: skip
    out = _query(shape, xy, half)
    theta, dist = shape.closest(xy)
    np.testing.assert_allclose(out[:, 1], dist, rtol=0, atol=1e-12 * shape.size)
    # θ: equal modulo 2π wherever it is well conditioned. Near a centre of curvature the
    # distance is flat in θ and both searches stop on the distance (|g|·bracket at
    # round-off), so θ itself is only determined to ~1e-13/curvature there
    dtheta = np.angle(np.exp(1j * (out[:, 0] - theta)))
    g2 = shape.efd_derivative(theta, 1)
    r = shape.efd(theta) - xy
    curv = np.einsum("ij,ij->i", g2, g2) + np.einsum("ij,ij->i", r, shape.efd_derivative(theta, 2))
    well = curv > 0.1 * np.einsum("ij,ij->i", g2, g2)
    assert np.abs(dtheta[well]).max() < 1e-9
    # point and tangent are the curve's at the returned θ
    np.testing.assert_allclose(out[:, 2:4], shape.efd(out[:, 0]), atol=1e-12 * shape.size)
    np.testing.assert_allclose(
        out[:, 4:6], shape.efd_derivative(out[:, 0], 1), atol=1e-11 * shape.size
    )


def test_fused_closest_against_dense_brute_force() -> None:
    shape = get_shape("star")
    rng = np.random.default_rng(3)
    xy = rng.uniform(-3.0, 3.0, (400, 2))
    dense = shape.efd(np.linspace(0.0, 2.0 * np.pi, 200_000, endpoint=False))
    brute = np.sqrt(((xy[:, None, :] - dense[None]) ** 2).sum(-1)).min(axis=1)
    out = _query(shape, xy, 4.0)
    # the dense polygon is within ~(2π·|x'|/2e5)²·|x''| of the curve
    assert np.all(out[:, 1] <= brute + 1e-12)
    assert np.abs(out[:, 1] - brute).max() < 1e-7


def test_runs_cover_the_reference_candidates() -> None:
    """Every cell's runs hold the best sample of each of its corners and centre."""
    shape = get_shape("heart")
    g = run_grid(shape, 4.0)
    rng = np.random.default_rng(0)
    cells = rng.integers(0, g.n * g.n, 500)
    coarse = g.padded[1:-1]
    for c in cells:
        iy, ix = divmod(int(c), g.n)
        members = set()
        for lo, hi in g.runs[g.start[c] : g.start[c + 1]]:
            assert 0 <= lo <= hi < coarse.shape[0]
            members.update(range(lo, hi + 1))
        for fx, fy in ((0, 0), (1, 0), (0, 1), (1, 1), (0.5, 0.5)):
            p = np.array([g.origin + (ix + fx) * g.cell, g.origin + (iy + fy) * g.cell])
            assert int(np.argmin(((coarse - p) ** 2).sum(-1))) in members


@pytest.mark.parametrize("name", ["star", "heart", "lshape"])
def test_certified_cells_hold_a_convex_interval_with_the_global_minimum(name: str) -> None:
    """The certificate, checked independently: for random points of certified cells the
    reference's global θ lies in the cell's interval and the squared distance is convex
    (g' > 0) on a dense grid of that interval."""
    shape = get_shape(name)
    g = run_grid(shape, 4.0)
    cert = g.certified
    ok = np.nonzero(cert[:, 0] > 0)[0]
    assert 0.3 < ok.size / cert.shape[0] < 1.0  # most cells, but not those near the evolute
    rng = np.random.default_rng(2)
    cells = rng.choice(ok, 300)
    iy, ix = np.divmod(cells, g.n)
    p = np.stack([g.origin + (ix + rng.uniform(size=300)) * g.cell,
                  g.origin + (iy + rng.uniform(size=300)) * g.cell], axis=1)  # fmt: skip
    theta, _ = shape.closest(p)
    lo, hi = cert[cells, 1], cert[cells, 2]
    # θ modulo 2π inside [lo, hi] (lo may be below 0)
    shifted = lo + np.mod(theta - lo, 2 * np.pi)
    assert np.all(shifted <= hi)
    s = np.linspace(0.0, 1.0, 64)
    th = lo[:, None] + (hi - lo)[:, None] * s[None, :]  # (300, 64)
    x, d1, d2 = (shape.efd(th) if o == 0 else shape.efd_derivative(th, o) for o in (0, 1, 2))
    r = x - p[:, None, :]
    gp = (d1**2).sum(-1) + (r * d2).sum(-1)
    assert gp.min() > 0.0
    # and the stored start is close to the answer (Newton's basin)
    centre = np.stack([g.origin + (ix + 0.5) * g.cell, g.origin + (iy + 0.5) * g.cell], axis=1)
    u = p - centre
    linear = cert[cells, 3] + (u * cert[cells, 4:6]).sum(-1)
    start = linear + (cert[cells, 6] * u[:, 0] ** 2 + cert[cells, 7] * u[:, 0] * u[:, 1]
                      + cert[cells, 8] * u[:, 1] ** 2)  # fmt: skip
    err_linear = np.abs(np.angle(np.exp(1j * (linear - theta))))
    err = np.abs(np.angle(np.exp(1j * (start - theta))))
    assert err.max() < 0.05
    # the second-order terms pay: the typical start is far closer than the linear one
    assert np.median(err) < 0.05 * np.median(err_linear)


@pytest.mark.parametrize("name", ["star", "heart"])
def test_certified_start_terms_are_the_derivatives_of_theta(name: str) -> None:
    """The stored gradient and Hessian of θ(p) at cell centres against central finite
    differences of the reference search (an independent computation)."""
    shape = get_shape(name)
    g = run_grid(shape, 4.0)
    cert = g.certified
    ok = np.nonzero(cert[:, 0] > 0)[0]
    cells = np.random.default_rng(5).choice(ok, 40, replace=False)
    iy, ix = np.divmod(cells, g.n)
    centre = np.stack([g.origin + (ix + 0.5) * g.cell, g.origin + (iy + 0.5) * g.cell], axis=1)
    # a step large enough that θ's round-off (1e-10) stays far below the differences
    step = 0.02 * g.cell
    ex = np.array([step, 0.0])
    ey = np.array([0.0, step])

    def theta(p):
        th, _ = shape.closest(p)
        return cert[cells, 3] + np.angle(np.exp(1j * (th - cert[cells, 3])))  # unwrapped

    def close(estimate, stored, rel):
        scale = np.abs(stored).max() + 1e-6
        assert np.abs(estimate - stored).max() <= rel * scale

    t0 = theta(centre)
    np.testing.assert_allclose(t0, cert[cells, 3], atol=1e-9)
    tx_p, tx_m = theta(centre + ex), theta(centre - ex)
    ty_p, ty_m = theta(centre + ey), theta(centre - ey)
    close((tx_p - tx_m) / (2 * step), cert[cells, 4], 1e-4)
    close((ty_p - ty_m) / (2 * step), cert[cells, 5], 1e-4)
    hxy = (theta(centre + ex + ey) - theta(centre + ex - ey) - theta(centre - ex + ey)
           + theta(centre - ex - ey)) / (4 * step**2)  # fmt: skip
    close(0.5 * (tx_p - 2 * t0 + tx_m) / step**2, cert[cells, 6], 1e-3)
    close(hxy, cert[cells, 7], 1e-3)
    close(0.5 * (ty_p - 2 * t0 + ty_m) / step**2, cert[cells, 8], 1e-3)


@pytest.mark.parametrize("name", ["star", "heart", "spiky_star"])
def test_certified_one_step_bound_holds(name: str) -> None:
    """The bound behind the certified one-evaluation answer, checked against the exact
    curve: from the stored start θ0, one Newton step lands within κ·(δ·g'(θ0))² of the
    root (found here to round-off by Newton on the EFD itself)."""
    shape = get_shape(name)
    g = run_grid(shape, 4.0)
    cert = g.certified
    ok = np.nonzero(cert[:, 0] > 0)[0]
    rng = np.random.default_rng(11)
    cells = rng.choice(ok, 2000)
    iy, ix = np.divmod(cells, g.n)
    p = np.stack([g.origin + (ix + rng.uniform(size=cells.size)) * g.cell,
                  g.origin + (iy + rng.uniform(size=cells.size)) * g.cell], axis=1)  # fmt: skip
    u = p - np.stack([g.origin + (ix + 0.5) * g.cell, g.origin + (iy + 0.5) * g.cell], axis=1)
    c = cert[cells]
    th0 = (
        c[:, 3]
        + u[:, 0] * (c[:, 4] + u[:, 0] * c[:, 6] + u[:, 1] * c[:, 7])
        + u[:, 1] * (c[:, 5] + u[:, 1] * c[:, 8])
    )
    th0 = np.clip(th0, c[:, 1], c[:, 2])

    def newton(th):
        x, d1, d2 = (shape.efd(th) if o == 0 else shape.efd_derivative(th, o) for o in (0, 1, 2))
        r = x - p
        gv = (r * d1).sum(-1)
        gp = (d1**2).sum(-1) + (r * d2).sum(-1)
        return th - gv / gp, gv, gp

    th1, _, gp0 = newton(th0)
    root = th1.copy()
    for _ in range(4):
        root, _, _ = newton(root)
    delta = th1 - th0
    bound = c[:, 9] * (delta * gp0) ** 2
    assert np.all(gp0 > 0.0)
    assert np.all(np.abs(th1 - root) <= bound + 1e-13)
    # the bound is not vacuous: most starts pass the acceptance test
    assert np.mean(bound <= 1e-11) > 0.5


def test_task_columns_each_hold_one_quantity() -> None:
    """Every named column of the task buffer is its own column inside ``TASK_COLUMNS``: a
    column shared by two quantities (κ stored where a squared distance is) is one edit away
    from a row whose reader gets the other one."""
    from formation_env.core import closest

    columns = {name: getattr(closest, name) for name in dir(closest) if name.startswith("_T_")}
    assert len(columns) >= 8
    assert sorted(columns.values()) == list(range(TASK_COLUMNS)), columns


def test_a_curve_with_more_samples_than_the_task_buffer_holds_is_refused() -> None:
    from formation_env.core.shape_bank import check_task_rows

    shape = get_shape("circle")
    grid = run_grid(shape, 2.6)
    big = grid._replace(padded=np.zeros((1030, 2)))
    with pytest.raises(ValueError, match="at most 1021 coarse samples per curve, got 1028"):
        check_task_rows(big)


def test_points_at_the_centre_of_a_circle_fit_the_task_buffer() -> None:
    """At the centre of a circle every coarse sample is about equally far, so most of the
    256 samples are local minima within the margin (194 here), not at most half of them.
    Such a robot's refinements must fit the task buffer whatever is queued before it:
    they once ran past its end, into whatever memory followed. The buffer here is a view
    of a larger array whose tail must stay untouched."""
    shape = get_shape("circle")
    table = curve_table(shape)
    grid = run_grid(shape, 2.6)
    centre = np.asarray(shape.center, dtype=np.float64)
    # 130 robots outside the grid (one refinement each) fill the queue, then three at the
    # centre, then points on and near the curve (certified cells among them)
    far = np.stack([5.0 + 0.01 * np.arange(130), np.full(130, 0.3)], axis=1)
    near = np.random.default_rng(0).uniform(-1.3, 1.3, (40, 2))
    xy = np.ascontiguousarray(np.concatenate([far, np.repeat(centre[None], 3, 0), near]))
    rows = grid.padded.shape[0] + 40
    buffer = np.full((rows + 256, TASK_COLUMNS), -7.0)
    out = np.empty((xy.shape[0], 6))
    closest_block(table, grid, xy, 0, xy.shape[0], out, buffer[:rows])
    assert np.all(buffer[rows:] == -7.0), "tasks were written past the end of the buffer"
    theta, dist = shape.closest(xy)
    np.testing.assert_allclose(out[:, 1], dist, rtol=0, atol=1e-9)

"""A constructed shape's IP meets its bars (or construction refuses), shapes are immutable,
and the contour checks scale to traced contours."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.shapes import Shape, get_shape, list_shapes
from formation_env.shapes.diagnostics import RESIDUAL_BAR, check_bars
from formation_env.shapes.validation import as_contour, polygon_self_intersects

_T = np.linspace(0.0, 2.0 * np.pi, 200, endpoint=False)


@settings(max_examples=12, deadline=None)
@given(aspect=st.floats(1.0, 100.0), n_harmonics=st.sampled_from([1, 3, 7]))
def test_elongated_contours_meet_the_bars_or_are_refused(aspect, n_harmonics) -> None:
    pts = np.c_[2.0 * np.cos(_T), 2.0 * np.sin(_T) / aspect]
    try:
        shape = Shape.from_points(pts, n_harmonics)
    except ValueError as exc:
        assert "misses its bars: on-curve residual" in str(exc)
        return
    d = shape.diagnostics()
    assert d["residual_max"] <= RESIDUAL_BAR
    assert d["sign_errors"] == 0
    assert d["meets_bars"]
    # robots exactly on the curve sit on F's zero set
    on = shape.sample(64)
    assert np.all(np.abs(shape.ip(on)) <= 10 * RESIDUAL_BAR * shape.size)


def test_the_reported_elongated_contour_is_refused_with_its_residual() -> None:
    with pytest.raises(ValueError, match=r"residual \d.*·size \(bar 1e-06\)"):
        Shape.from_points(np.c_[2 * np.cos(_T), 0.02 * np.sin(_T)], 7)
    # one harmonic represents the same ellipse exactly (degree 2)
    assert Shape.from_points(np.c_[2 * np.cos(_T), 0.02 * np.sin(_T)], 1).degree == 2


@pytest.mark.parametrize("name", list_shapes())
def test_library_shapes_meet_the_bars_in_their_health_report(name) -> None:
    shape = get_shape(name)
    check_bars(shape)
    assert shape.diagnostics(grid=121)["meets_bars"]


def test_library_shapes_are_immutable() -> None:
    star = get_shape("star")
    before = star.ip(np.array([[0.3, 0.2]]))
    for arr in (star.coeffs, star.center, star.implicit.cheb_coeffs, star.implicit.center,
                star.ip_coefficients):  # fmt: skip
        with pytest.raises(ValueError, match="read-only"):
            arr[...] = 0.0
    for attr in ("a0", "c0", "coeffs", "name", "_ip"):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(star, attr, 5.0)
    assert get_shape("star") is star
    np.testing.assert_array_equal(star.ip(np.array([[0.3, 0.2]])), before)


def _brute_self_intersects(p: np.ndarray) -> bool:
    q = np.roll(p, -1, axis=0)
    m = len(p)

    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    for i in range(m):
        for j in range(i + 2, m):
            if i == 0 and j == m - 1:
                continue
            a, b, c, d = p[i], q[i], p[j], q[j]
            o = (orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b))
            if o[0] * o[1] < 0 and o[2] * o[3] < 0:
                return True
            for ok, (s, e, x) in zip(o, ((a, b, c), (a, b, d), (c, d, a), (c, d, b))):
                lo, hi = np.minimum(s, e), np.maximum(s, e)
                if ok == 0 and np.all(lo <= x) and np.all(x <= hi):
                    return True
    return False


@settings(max_examples=150, deadline=None)
@given(
    m=st.integers(4, 40),
    seed=st.integers(0, 2**32 - 1),
    star=st.booleans(),
)
def test_grid_self_intersection_equals_the_all_pairs_test(m, seed, star) -> None:
    rng = np.random.default_rng(seed)
    if star:
        phi = np.sort(rng.uniform(0, 2 * np.pi, m))
        r = rng.uniform(0.2, 1.5, m)
        p = np.c_[r * np.cos(phi), r * np.sin(phi)]
    else:  # small integer coordinates: many touching and collinear edges
        p = rng.integers(0, 4, size=(m, 2)).astype(float)
        p = p[np.r_[True, np.any(np.diff(p, axis=0) != 0, axis=1)]]
        if len(p) > 1 and np.array_equal(p[0], p[-1]):
            p = p[:-1]
        if len(p) < 4:
            return
    assert polygon_self_intersects(p) == _brute_self_intersects(p)


def test_traced_contour_of_1e5_points_is_accepted() -> None:
    t = np.linspace(0.0, 2.0 * np.pi, 100_000, endpoint=False)
    r = 1.0 + 0.2 * np.cos(6 * t)
    pts = np.c_[r * np.cos(t), r * np.sin(t)]
    assert not polygon_self_intersects(pts)
    pts[50_000] = pts[0] + [0.05, 0.0]  # one vertex pulled across the curve
    assert polygon_self_intersects(pts)


def test_figure_eight_is_reported_as_self_intersecting() -> None:
    t = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    with pytest.raises(ValueError, match="intersects itself"):
        as_contour(np.c_[np.sin(t), np.sin(t) * np.cos(t)])
